//! The wall map: line segments from every keyframe merged into walls in the
//! map frame (docs/design.md §7.1).
//!
//! A new segment joins a wall when it faces the same way, lies on the wall's
//! line (angle and perpendicular distance) and overlaps it along the line (or
//! leaves a gap smaller than a tolerance). The wall is then refitted by total
//! least squares over all its segments, weighted by length (each segment
//! counts as a uniform distribution of points along it), and its extent is
//! the union of the projections. Wall ids are stable: a wall keeps its id as
//! it grows, and when a segment bridges two walls the younger one is folded
//! into the older one, whose id survives; [`WallMap::resolve`] maps a retired
//! id to the surviving one so downstream labels stay consistent.
//!
//! Ids are segmentation labels, 1..=[`MAX_WALL_ID`]. A long drive retires
//! many (fragments of a wall seen apart, then bridged): once every id has
//! been given out, a new wall gets the smallest id that no wall holds and
//! that was retired more than [`WallMapParams::alias_keyframes`] ago, so the
//! ids, and the record of retired ones, stay bounded however long the map
//! is kept.

use super::lines::LineSegment;
use super::normals::symmetric_eigen2;
use crate::geometry::{Se2, Segment2};
use nalgebra::{Matrix2, Point2, Vector2};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The largest wall id: ids are the walls' segmentation labels, and the
/// plan labels what lies beyond its walls 254 (`BEYOND_LABEL`), the unknown 255.
pub const MAX_WALL_ID: u32 = 253;

/// Merge tests of [`WallMap`].
#[derive(Debug, Clone, PartialEq)]
pub struct WallMapParams {
    /// Maximum angle between a segment and a wall (rad). Generous, because a
    /// short segment seen at a grazing angle has a poor direction; the
    /// endpoint distance test below is the tight one.
    pub angle_tolerance: f64,
    /// Maximum distance of the segment's endpoints from the wall's line (m).
    pub distance_tolerance: f64,
    /// Maximum gap along the line between the segment and the wall (m);
    /// smaller than a doorway so openings stay open.
    pub gap_tolerance: f64,
    /// Keyframes a retired id keeps resolving to the wall it was merged
    /// into (labels published before the merge stay readable); after that
    /// it may be given to a new wall once all ids are in use.
    pub alias_keyframes: usize,
}

impl Default for WallMapParams {
    fn default() -> Self {
        Self {
            angle_tolerance: 10f64.to_radians(),
            distance_tolerance: 0.08,
            gap_tolerance: 0.15,
            // A minute at the soak's 5 keyframes/s.
            alias_keyframes: 300,
        }
    }
}

/// A wall of the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Wall {
    /// Stable id (from 1).
    pub id: u32,
    /// Extent on the fitted line, map frame.
    pub segment: Segment2,
    /// Unit normal, pointing from the observed free space into the wall.
    pub normal: Vector2<f64>,
    /// `normal . x = offset` on the wall's line (m).
    pub offset: f64,
    /// Number of segments merged into it (a keyframe may contribute several
    /// pieces of one wall, e.g. split by clutter in front of it).
    pub support: u32,
    /// First keyframe that saw it.
    pub first_keyframe: usize,
    /// Last keyframe that saw it.
    pub last_keyframe: usize,
    weight: f64,
    sum: Vector2<f64>,
    second: Matrix2<f64>,
}

/// What a wall's line is fitted from: the length-weighted moments of every
/// segment merged into it. A saved map keeps them (docs/design.md §10.4) so
/// that a wall restored after a restart is refitted with what the next
/// session sees exactly as if the map had never been saved; a segment alone
/// would weigh a wall seen by a hundred keyframes like one seen once.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WallFit {
    /// The wall's id.
    pub id: u32,
    /// Metres of segment merged into it (the moments' total weight).
    pub weight: f64,
    /// Length-weighted mean point (m, map frame).
    pub mean: [f64; 2],
    /// Length-weighted covariance about `mean`: xx, xy, yy (m^2).
    pub cov: [f64; 3],
    /// Unit normal, from the observed free space into the wall.
    pub normal: [f64; 2],
    /// Segments merged into it.
    pub support: u32,
}

impl WallFit {
    /// The fit of a wall known only by its segment (a map saved before the
    /// fits were): one observation of its length, the normal on the right of
    /// `a -> b` (the side [`Wall`]'s refit puts it).
    pub fn of_segment(id: u32, s: &Segment2) -> WallFit {
        let len = s.length().max(1e-6);
        let m = (s.a.coords + s.b.coords) * 0.5;
        let d = s.b - s.a;
        let c = d * d.transpose() / 12.0;
        let u = d / len;
        WallFit {
            id,
            weight: len,
            mean: [m.x, m.y],
            cov: [c[(0, 0)], c[(0, 1)], c[(1, 1)]],
            normal: [u.y, -u.x],
            support: 1,
        }
    }

    /// All numbers finite, a positive weight and a unit normal.
    pub fn is_valid(&self) -> bool {
        let finite = self.weight.is_finite()
            && self
                .mean
                .iter()
                .chain(&self.cov)
                .chain(&self.normal)
                .all(|v| v.is_finite());
        let n = self.normal[0].hypot(self.normal[1]);
        finite && self.weight > 0.0 && (n - 1.0).abs() < 1e-3
    }
}

impl Wall {
    /// The moments this wall was fitted from.
    pub fn fit(&self) -> WallFit {
        let mean = self.sum / self.weight;
        let cov = self.second / self.weight - mean * mean.transpose();
        WallFit {
            id: self.id,
            weight: self.weight,
            mean: [mean.x, mean.y],
            cov: [cov[(0, 0)], cov[(0, 1)], cov[(1, 1)]],
            normal: [self.normal.x, self.normal.y],
            support: self.support,
        }
    }

    /// A wall as saved: its extent and the moments it was fitted from (the
    /// line is not refitted here, so a restored wall is the saved one until
    /// a segment joins it).
    fn restored(segment: Segment2, fit: &WallFit) -> Wall {
        let mean = Vector2::new(fit.mean[0], fit.mean[1]);
        let cov = Matrix2::new(fit.cov[0], fit.cov[1], fit.cov[1], fit.cov[2]);
        let normal = Vector2::new(fit.normal[0], fit.normal[1]).normalize();
        Wall {
            id: fit.id,
            segment,
            normal,
            offset: normal.dot(&segment.a.coords.lerp(&segment.b.coords, 0.5)),
            support: fit.support.max(1),
            first_keyframe: 0,
            last_keyframe: 0,
            weight: fit.weight,
            sum: mean * fit.weight,
            second: (cov + mean * mean.transpose()) * fit.weight,
        }
    }

    fn from_segment(id: u32, l: &LineSegment, keyframe: usize) -> Self {
        let mut w = Wall {
            id,
            segment: l.segment,
            normal: l.normal,
            offset: l.offset,
            support: 1,
            first_keyframe: keyframe,
            last_keyframe: keyframe,
            weight: 0.0,
            sum: Vector2::zeros(),
            second: Matrix2::zeros(),
        };
        w.accumulate(&l.segment);
        w
    }

    /// Adds a segment's length-weighted moments.
    fn accumulate(&mut self, s: &Segment2) {
        let len = s.length().max(1e-6);
        let m = (s.a.coords + s.b.coords) * 0.5;
        let d = s.b - s.a;
        self.weight += len;
        self.sum += m * len;
        self.second += (m * m.transpose() + d * d.transpose() / 12.0) * len;
    }

    /// Refits the line from the moments; the extent is the union of the
    /// projections of `endpoints`.
    fn refit(&mut self, endpoints: &[Point2<f64>]) {
        let mean = self.sum / self.weight;
        let cov = self.second / self.weight - mean * mean.transpose();
        let (_, _, mut n) = symmetric_eigen2(cov[(0, 0)], cov[(0, 1)], cov[(1, 1)]);
        if n.dot(&self.normal) < 0.0 {
            n = -n;
        }
        let dir = Vector2::new(-n.y, n.x);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in endpoints {
            let t = dir.dot(&(p.coords - mean));
            lo = lo.min(t);
            hi = hi.max(t);
        }
        self.normal = n;
        self.offset = n.dot(&mean);
        self.segment = Segment2::new(Point2::from(mean + dir * lo), Point2::from(mean + dir * hi));
    }

    /// The same wall with another extent (on or near its line): the floor
    /// plan trims the parts of a wall that turn out to be seen through.
    pub fn with_extent(&self, segment: Segment2) -> Wall {
        Wall {
            segment,
            ..self.clone()
        }
    }

    fn as_line(&self) -> LineSegment {
        LineSegment {
            segment: self.segment,
            normal: self.normal,
            offset: self.offset,
            points: 0,
            rms: 0.0,
        }
    }

    fn matches(&self, l: &LineSegment, p: &WallMapParams) -> bool {
        if self.normal.dot(&l.normal) < p.angle_tolerance.cos() {
            return false;
        }
        let off = |q: &Point2<f64>| (self.normal.dot(&q.coords) - self.offset).abs();
        if off(&l.segment.a) > p.distance_tolerance || off(&l.segment.b) > p.distance_tolerance {
            return false;
        }
        let dir = self.segment.direction();
        let (w0, w1) = (
            dir.dot(&self.segment.a.coords),
            dir.dot(&self.segment.b.coords),
        );
        let (s0, s1) = (dir.dot(&l.segment.a.coords), dir.dot(&l.segment.b.coords));
        let gap = s0.min(s1) - w0.max(w1);
        let gap = gap.max(w0.min(w1) - s0.max(s1));
        gap <= p.gap_tolerance
    }
}

/// Walls merged across keyframes.
#[derive(Debug, Clone, Default)]
pub struct WallMap {
    params: WallMapParams,
    walls: Vec<Wall>,
    next_id: u32,
    /// Retired id -> (surviving id, keyframe it was retired at). Always one
    /// step: a survivor that is itself merged later takes its aliases along.
    aliases: BTreeMap<u32, (u32, usize)>,
}

impl WallMap {
    /// An empty map.
    pub fn new(params: WallMapParams) -> Self {
        Self {
            params,
            walls: Vec::new(),
            next_id: 1,
            aliases: BTreeMap::new(),
        }
    }

    /// A map continued from saved walls (`walls`: id and extent) and the
    /// moments they were fitted from (`fits`, by id; a wall without one is
    /// taken as one observation of its segment, [`WallFit::of_segment`]).
    /// New walls get ids above the saved ones.
    pub fn restore(params: WallMapParams, walls: &[(u32, Segment2)], fits: &[WallFit]) -> Self {
        let by_id: BTreeMap<u32, &WallFit> = fits.iter().map(|f| (f.id, f)).collect();
        let mut restored: Vec<Wall> = walls
            .iter()
            .filter(|(_, s)| s.length() > f64::EPSILON)
            .map(|(id, s)| {
                let fit = by_id
                    .get(id)
                    .filter(|f| f.is_valid())
                    .map_or_else(|| WallFit::of_segment(*id, s), |f| **f);
                Wall::restored(*s, &WallFit { id: *id, ..fit })
            })
            .collect();
        restored.sort_by_key(|w| w.id);
        restored.dedup_by_key(|w| w.id);
        let next_id = restored.last().map_or(1, |w| w.id + 1);
        Self {
            params,
            walls: restored,
            next_id,
            aliases: BTreeMap::new(),
        }
    }

    /// Every wall's fit (what a saved map keeps beside the segments).
    pub fn fits(&self) -> Vec<WallFit> {
        self.walls.iter().map(Wall::fit).collect()
    }

    /// Retired ids still resolving to a surviving wall.
    pub fn retired_ids(&self) -> usize {
        self.aliases.len()
    }

    /// All walls, ordered by id.
    pub fn walls(&self) -> &[Wall] {
        &self.walls
    }

    /// Walls seen by at least `min_support` keyframes.
    pub fn confirmed(&self, min_support: u32) -> impl Iterator<Item = &Wall> {
        self.walls.iter().filter(move |w| w.support >= min_support)
    }

    /// The wall with this id, following merges.
    pub fn get(&self, id: u32) -> Option<&Wall> {
        let id = self.resolve(id)?;
        self.walls.iter().find(|w| w.id == id)
    }

    /// The surviving id of a (possibly merged) wall id.
    pub fn resolve(&self, id: u32) -> Option<u32> {
        let id = self.aliases.get(&id).map_or(id, |a| a.0);
        self.walls.iter().any(|w| w.id == id).then_some(id)
    }

    /// An id for a new wall: the next unused one while any is left, else the
    /// smallest one no wall holds whose retirement is older than
    /// `alias_keyframes` (its alias is dropped then). With every id held by
    /// a live wall or a recent alias, the oldest alias gives its id up; only
    /// a map of more than `MAX_WALL_ID` live walls goes beyond it.
    fn allocate_id(&mut self, keyframe: usize) -> u32 {
        if self.next_id <= MAX_WALL_ID {
            self.next_id += 1;
            return self.next_id - 1;
        }
        let keep = self.params.alias_keyframes;
        self.aliases
            .retain(|_, (_, at)| keyframe.saturating_sub(*at) <= keep);
        let live = |id: u32| self.walls.binary_search_by_key(&id, |w| w.id).is_ok();
        if let Some(id) = (1..=MAX_WALL_ID).find(|&id| !live(id) && !self.aliases.contains_key(&id))
        {
            return id;
        }
        let oldest = self
            .aliases
            .iter()
            .filter(|(id, _)| **id <= MAX_WALL_ID)
            .min_by_key(|(id, (_, at))| (*at, **id))
            .map(|(id, _)| *id);
        if let Some(id) = oldest {
            self.aliases.remove(&id);
            return id;
        }
        tracing::warn!(
            walls = self.walls.len(),
            "wall map: more walls than labels; wall ids beyond {MAX_WALL_ID}"
        );
        self.next_id += 1;
        self.next_id - 1
    }

    /// Folds wall `k` into wall `keep` (`keep < k`, so the older id
    /// survives); returns the absorbed wall's endpoints. Call `refit` after.
    fn absorb(&mut self, keep: usize, k: usize, keyframe: usize) -> [Point2<f64>; 2] {
        debug_assert!(keep < k);
        let other = self.walls.remove(k);
        let survivor = self.walls[keep].id;
        for a in self.aliases.values_mut() {
            if a.0 == other.id {
                a.0 = survivor;
            }
        }
        self.aliases.insert(other.id, (survivor, keyframe));
        let w = &mut self.walls[keep];
        w.weight += other.weight;
        w.sum += other.sum;
        w.second += other.second;
        w.support += other.support;
        w.first_keyframe = w.first_keyframe.min(other.first_keyframe);
        w.last_keyframe = w.last_keyframe.max(other.last_keyframe);
        [other.segment.a, other.segment.b]
    }

    /// Merges one keyframe's lines (in that keyframe's LiDAR frame) seen from
    /// `pose` (map frame). Returns the wall id each line went to.
    pub fn insert(&mut self, pose: &Se2, lines: &[LineSegment], keyframe: usize) -> Vec<u32> {
        let mut ids = Vec::with_capacity(lines.len());
        for line in lines {
            let l = line.transformed(pose);
            let hits: Vec<usize> = (0..self.walls.len())
                .filter(|&k| self.walls[k].matches(&l, &self.params))
                .collect();
            let Some(&first) = hits.first() else {
                let id = self.allocate_id(keyframe);
                // Ordered by id (a recycled id is not the largest).
                let at = self.walls.partition_point(|w| w.id < id);
                self.walls.insert(at, Wall::from_segment(id, &l, keyframe));
                ids.push(id);
                continue;
            };
            // `walls` is ordered by id, so `first` has the smallest id (the
            // oldest until ids are recycled): it survives.
            let mut endpoints = vec![
                self.walls[first].segment.a,
                self.walls[first].segment.b,
                l.segment.a,
                l.segment.b,
            ];
            for &k in hits.iter().skip(1).rev() {
                endpoints.extend(self.absorb(first, k, keyframe));
            }
            let w = &mut self.walls[first];
            w.accumulate(&l.segment);
            w.support += 1;
            w.last_keyframe = w.last_keyframe.max(keyframe);
            w.refit(&endpoints);
            let mut id = w.id;
            // The refitted wall may now reach walls that no segment bridged
            // yet (two pieces of one wall first seen apart): fold them in.
            let mut keep = first;
            loop {
                let me = self.walls[keep].as_line();
                let Some(other) = (0..self.walls.len())
                    .find(|&k| k != keep && self.walls[k].matches(&me, &self.params))
                else {
                    break;
                };
                let (older, younger) = if other < keep {
                    (other, keep)
                } else {
                    (keep, other)
                };
                let mut pts = vec![self.walls[older].segment.a, self.walls[older].segment.b];
                pts.extend(self.absorb(older, younger, keyframe));
                self.walls[older].refit(&pts);
                keep = older;
                id = self.walls[older].id;
            }
            ids.push(id);
        }
        ids
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(a: (f64, f64), b: (f64, f64), normal: (f64, f64)) -> LineSegment {
        let n = Vector2::new(normal.0, normal.1).normalize();
        let s = Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1));
        LineSegment {
            segment: s,
            normal: n,
            offset: n.dot(&s.a.coords),
            points: 20,
            rms: 0.005,
        }
    }

    #[test]
    fn ids_stay_labels_however_many_walls_are_retired() {
        // A wall grown piece by piece: each keyframe sees a new piece
        // beyond its end (a new wall), then a segment bridging the two (the
        // new wall is folded in and its id retired). 2000 retirements.
        let mut m = WallMap::new(WallMapParams::default());
        let n = (0.0, 1.0);
        m.insert(&Se2::identity(), &[line((0.0, 2.0), (1.0, 2.0), n)], 0);
        let mut end = 1.0;
        let mut recent = Vec::new();
        for k in 1..=2000usize {
            let piece = m.insert(
                &Se2::identity(),
                &[line((end + 0.5, 2.0), (end + 1.0, 2.0), n)],
                k,
            );
            let bridge = m.insert(
                &Se2::identity(),
                &[line((end - 0.1, 2.0), (end + 0.6, 2.0), n)],
                k,
            );
            assert_eq!(bridge, vec![1], "keyframe {k}");
            assert!(piece[0] >= 2 && piece[0] <= MAX_WALL_ID, "{piece:?}");
            recent.push((k, piece[0]));
            end += 1.0;
            assert_eq!(m.walls().len(), 1);
        }
        assert!(
            m.retired_ids() <= MAX_WALL_ID as usize,
            "{}",
            m.retired_ids()
        );
        // Ids retired within `alias_keyframes` still resolve to the wall.
        let keep = WallMapParams::default().alias_keyframes;
        for (k, id) in recent.iter().rev().take_while(|(k, _)| 2000 - k < keep / 2) {
            assert_eq!(m.resolve(*id), Some(1), "id {id} of keyframe {k}");
        }
        assert!((m.walls()[0].segment.length() - 2001.0).abs() < 0.1);
    }

    #[test]
    fn a_restored_wall_is_refitted_as_if_never_saved() {
        // One wall seen slightly differently by 30 keyframes, then by 30
        // more from another side: the map saved after the first 30 and
        // restored must end as the map that ran through.
        let n = (0.0, 1.0);
        let seen = |k: usize| {
            let tilt = 0.01 * ((k % 7) as f64 - 3.0);
            let x0 = if k < 30 { 0.0 } else { 3.0 };
            line((x0, 2.0 - tilt), (x0 + 3.0, 2.0 + tilt), n)
        };
        let mut whole = WallMap::new(WallMapParams::default());
        for k in 0..60 {
            whole.insert(&Se2::identity(), &[seen(k)], k);
        }
        let mut first = WallMap::new(WallMapParams::default());
        for k in 0..30 {
            first.insert(&Se2::identity(), &[seen(k)], k);
        }
        let segments: Vec<(u32, Segment2)> =
            first.walls().iter().map(|w| (w.id, w.segment)).collect();
        let mut restored = WallMap::restore(WallMapParams::default(), &segments, &first.fits());
        assert_eq!(restored.walls()[0].segment, first.walls()[0].segment);
        for k in 30..60 {
            restored.insert(&Se2::identity(), &[seen(k)], k);
        }
        let (a, b) = (&whole.walls()[0], &restored.walls()[0]);
        assert_eq!(restored.walls().len(), 1);
        assert_eq!((a.id, a.support), (b.id, b.support));
        assert!((a.segment.a - b.segment.a).norm() < 1e-9, "{a:?} {b:?}");
        assert!((a.segment.b - b.segment.b).norm() < 1e-9, "{a:?} {b:?}");
        // Without the fit the saved wall counts as one observation: the
        // new ones outweigh it.
        let legacy = WallMap::restore(WallMapParams::default(), &segments, &[]);
        assert_eq!(legacy.walls()[0].support, 1);
        assert!(
            legacy.walls()[0].normal.y > 0.999,
            "{:?}",
            legacy.walls()[0]
        );
        // A new wall's id is above the restored ones.
        let mut more = restored.clone();
        let id = more.insert(&Se2::identity(), &[line((0.0, 5.0), (2.0, 5.0), n)], 60);
        assert_eq!(id, vec![2]);
    }

    #[test]
    fn overlapping_collinear_segments_merge_and_keep_the_old_id() {
        let mut m = WallMap::new(WallMapParams::default());
        let a = m.insert(
            &Se2::identity(),
            &[line((0.0, 2.0), (2.0, 2.0), (0.0, 1.0))],
            0,
        );
        let b = m.insert(
            &Se2::identity(),
            &[line((1.5, 2.02), (4.0, 2.02), (0.0, 1.0))],
            1,
        );
        assert_eq!(a, b);
        let w = &m.walls()[0];
        assert_eq!(w.support, 2);
        assert!((w.segment.length() - 4.0).abs() < 0.01, "{:?}", w.segment);
        assert!((w.offset - 2.0).abs() < 0.02);
        // Opposite face (other side of a thin wall) and a far collinear piece stay apart.
        m.insert(
            &Se2::identity(),
            &[line((0.0, 2.1), (2.0, 2.1), (0.0, -1.0))],
            2,
        );
        let far = m.insert(
            &Se2::identity(),
            &[line((5.0, 2.0), (6.0, 2.0), (0.0, 1.0))],
            3,
        );
        assert_eq!(m.walls().len(), 3);
        // A bridging segment folds the younger wall into the older one.
        let bridge = m.insert(
            &Se2::identity(),
            &[line((3.8, 2.0), (5.2, 2.0), (0.0, 1.0))],
            4,
        );
        assert_eq!(bridge, a);
        assert_eq!(m.resolve(far[0]), Some(a[0]));
        assert_eq!(m.walls().len(), 2);
        assert!((m.get(far[0]).expect("merged").segment.length() - 6.0).abs() < 0.02);
    }
}
