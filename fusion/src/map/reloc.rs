//! Global relocalisation in a saved map: where is the robot, from one scan
//! (or a few keyframes' scans put together by the odometry), and is that
//! answer unique?
//!
//! A multi-resolution correlative scan-to-map search (branch and bound over
//! a pyramid of max-pooled likelihood fields, after Olson's correlative
//! scan matching and the precomputation grids of Hess et al., "Real-time
//! loop closure in 2D LIDAR SLAM", ICRA 2016):
//!
//! 1. The map's walls become a likelihood field on a fine grid
//!    (`resolution`): a cell's value is `exp(-d^2 / (2 sigma^2))`, `d` its
//!    distance to the nearest wall. A pose's score is the mean value under
//!    the scan's points, in `[0, 1]`.
//! 2. Level `h` of the pyramid holds, per cell, the maximum of the field
//!    over the `2^h x 2^h` cells from it: the score of a translation on
//!    level `h` bounds the score of every fine translation in its block.
//!    The search starts from coarse blocks at every heading (steps of
//!    `angle_step`), descends into the best first and prunes a block whose
//!    bound cannot beat the best found (exact: the result is the best fine
//!    grid pose).
//! 3. **Uniqueness.** A second search, excluding poses within
//!    `distinct_distance` / `distinct_angle` of the best, looks for a
//!    distinct pose scoring at least `ambiguity_ratio` of it. If one exists
//!    the answer is [`RelocOutcome::Ambiguous`]: a symmetric room (a
//!    rectangle seen from near its centre) must never give a confident
//!    guess.
//! 4. The best grid pose is refined by Gauss-Newton point-to-wall
//!    least squares (sub-cell, sub-step accuracy) and accepted only if most
//!    points then lie on walls.
//!
//! Localisation from a given pose ([`Relocaliser::localise_near`]) is the
//! same search restricted to a window around it.
//!
//! Pure: no I/O, no clock; the same inputs give the same answer.

use crate::geometry::{wrap_angle, Se2, Segment2};
use nalgebra::{Matrix3, Point2, Vector3};
use std::f64::consts::PI;

/// Tuning of the relocalisation.
#[derive(Debug, Clone, PartialEq)]
pub struct RelocParams {
    /// Fine grid cell, metres.
    pub resolution: f64,
    /// Standard deviation of the likelihood field around a wall, metres
    /// (wide enough that a pose one heading step off still scores).
    pub sigma: f64,
    /// Pyramid levels above the fine grid (coarsest block: `2^levels`
    /// cells).
    pub levels: usize,
    /// Heading step of the search, radians.
    pub angle_step: f64,
    /// Points kept from the scan for the search (spread evenly over space).
    pub max_points: usize,
    /// Spacing of the spatial subsampling of the scan, metres.
    pub subsample: f64,
    /// Lowest mean likelihood a pose must reach to be an answer.
    pub min_score: f64,
    /// A distinct pose scoring at least this share of the best makes the
    /// answer ambiguous.
    pub ambiguity_ratio: f64,
    /// Poses farther apart than this (metres) ...
    pub distinct_distance: f64,
    /// ... or turned more than this (radians) are distinct.
    pub distinct_angle: f64,
    /// Refinement: points farther than this from every wall are outliers, m.
    pub inlier_distance: f64,
    /// Share of the (subsampled) points that must lie on walls after the
    /// refinement.
    pub min_inliers: f64,
    /// How far outside the map's walls a pose is searched, metres.
    pub margin: f64,
}

impl Default for RelocParams {
    fn default() -> Self {
        Self {
            resolution: 0.05,
            sigma: 0.08,
            levels: 6,
            angle_step: 0.75f64.to_radians(),
            max_points: 240,
            subsample: 0.1,
            min_score: 0.45,
            ambiguity_ratio: 0.85,
            distinct_distance: 0.4,
            distinct_angle: 10f64.to_radians(),
            inlier_distance: 0.1,
            min_inliers: 0.6,
            margin: 0.5,
        }
    }
}

/// The answer of one relocalisation attempt.
#[derive(Debug, Clone, PartialEq)]
pub enum RelocOutcome {
    /// A unique pose: the LiDAR pose in the map.
    Localized(RelocMatch),
    /// At least two distinct poses explain the scan about as well: no
    /// answer is given (the two are reported for diagnosis).
    Ambiguous {
        /// The best pose.
        best: RelocMatch,
        /// The best distinct pose and its score.
        second: RelocMatch,
    },
    /// Nothing in the map explains the scan well enough.
    NotFound {
        /// The best score found (below `min_score`, or the refinement
        /// failed), `0` for a scan with no usable points.
        best_score: f64,
    },
}

impl RelocOutcome {
    /// The pose, when localised.
    pub fn pose(&self) -> Option<Se2> {
        match self {
            RelocOutcome::Localized(m) => Some(m.pose),
            _ => None,
        }
    }
}

/// A pose the search found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelocMatch {
    /// LiDAR pose in the map frame.
    pub pose: Se2,
    /// Mean likelihood of the scan at the grid pose, `[0, 1]`.
    pub score: f64,
    /// Share of the points on a wall after the refinement (`0` before).
    pub inliers: f64,
}

/// Cells per pyramid level at most (see [`Pyramid::build`]).
const MAX_CELLS: usize = 4 << 20;

/// The map's walls as a pyramid of likelihood fields (see the module docs).
#[derive(Debug, Clone)]
struct Pyramid {
    /// World position of cell (0, 0)'s lower corner.
    origin: Point2<f64>,
    res: f64,
    w: usize,
    h: usize,
    /// Level 0 = the field; level `k`: max over `2^k x 2^k` blocks.
    levels: Vec<Vec<f32>>,
}

impl Pyramid {
    fn build(walls: &[Segment2], p: &RelocParams) -> Option<Self> {
        let (mut lo, mut hi) = (
            Point2::new(f64::INFINITY, f64::INFINITY),
            Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        );
        for s in walls {
            for q in [s.a, s.b] {
                lo = Point2::new(lo.x.min(q.x), lo.y.min(q.y));
                hi = Point2::new(hi.x.max(q.x), hi.y.max(q.y));
            }
        }
        if !(lo.x.is_finite() && hi.x.is_finite() && lo.y.is_finite() && hi.y.is_finite()) {
            return None;
        }
        let pad = p.margin + 4.0 * p.sigma;
        let origin = Point2::new(lo.x - pad, lo.y - pad);
        let (ex, ey) = ((hi.x - lo.x) + 2.0 * pad, (hi.y - lo.y) + 2.0 * pad);
        // At most MAX_CELLS per level (7 levels of f32: 112 MB): a map
        // larger than 100 x 100 m at 5 cm gets coarser cells (the
        // refinement, on the walls themselves, keeps the accuracy).
        let res = p
            .resolution
            .max((ex * ey / MAX_CELLS as f64).sqrt())
            .max(1e-3);
        let w = (ex / res).ceil() as usize + 1;
        let h = (ey / res).ceil() as usize + 1;
        if w.checked_mul(h).is_none_or(|n| n > 2 * MAX_CELLS) {
            return None;
        }
        let mut field = vec![0f32; w * h];
        let sigma = p.sigma.max(res);
        let reach = 3.0 * sigma;
        let k = -1.0 / (2.0 * sigma * sigma);
        for s in walls {
            let x0 = (((s.a.x.min(s.b.x) - reach - origin.x) / res)
                .floor()
                .max(0.0)) as usize;
            let x1 = ((((s.a.x.max(s.b.x) + reach - origin.x) / res).ceil()) as usize).min(w - 1);
            let y0 = (((s.a.y.min(s.b.y) - reach - origin.y) / res)
                .floor()
                .max(0.0)) as usize;
            let y1 = ((((s.a.y.max(s.b.y) + reach - origin.y) / res).ceil()) as usize).min(h - 1);
            for iy in y0..=y1 {
                for ix in x0..=x1 {
                    let c = Point2::new(
                        origin.x + (ix as f64 + 0.5) * res,
                        origin.y + (iy as f64 + 0.5) * res,
                    );
                    let d = s.distance_to(c);
                    if d <= reach {
                        let v = (k * d * d).exp() as f32;
                        let cell = &mut field[iy * w + ix];
                        *cell = cell.max(v);
                    }
                }
            }
        }
        let mut levels = vec![field];
        for l in 1..=p.levels {
            let prev = &levels[l - 1];
            let half = 1usize << (l - 1);
            let mut next = vec![0f32; w * h];
            for iy in 0..h {
                for ix in 0..w {
                    let mut m = prev[iy * w + ix];
                    if ix + half < w {
                        m = m.max(prev[iy * w + ix + half]);
                    }
                    if iy + half < h {
                        m = m.max(prev[(iy + half) * w + ix]);
                        if ix + half < w {
                            m = m.max(prev[(iy + half) * w + ix + half]);
                        }
                    }
                    next[iy * w + ix] = m;
                }
            }
            levels.push(next);
        }
        Some(Self {
            origin,
            res,
            w,
            h,
            levels,
        })
    }

    /// Sum of level `l` under the offsets shifted by cell `(cx, cy)`.
    #[inline]
    fn score(&self, l: usize, offsets: &[(i32, i32)], cx: i32, cy: i32) -> f32 {
        let g = &self.levels[l];
        let (w, h) = (self.w as i32, self.h as i32);
        // A block starting left of (below) the grid still reaches into it:
        // cell 0 of this level bounds the part inside.
        let block = 1i32 << l;
        let clamp = |v: i32| if v < 0 && v > -block { 0 } else { v };
        let mut s = 0f32;
        for &(ox, oy) in offsets {
            let (x, y) = (clamp(ox.saturating_add(cx)), clamp(oy.saturating_add(cy)));
            if x >= 0 && y >= 0 && x < w && y < h {
                s += g[(y * w + x) as usize];
            }
        }
        s
    }
}

/// A node of the branch and bound: a block of `2^level` cells square at
/// one heading.
#[derive(Debug, Clone, Copy)]
struct Node {
    angle: usize,
    cx: i32,
    cy: i32,
    level: usize,
    bound: f32,
}

/// Where the search looks: every heading and the map's extent, or a window
/// around a given pose.
#[derive(Debug, Clone, Copy)]
struct Window {
    /// Cell range (inclusive) of the translation.
    x: (i32, i32),
    y: (i32, i32),
    /// Heading range: centre and half width (radians); `None`: all.
    heading: Option<(f64, f64)>,
}

/// Relocalises scans in one map (built once, queried many times).
#[derive(Debug, Clone)]
pub struct Relocaliser {
    params: RelocParams,
    walls: Vec<Segment2>,
    pyramid: Option<Pyramid>,
}

impl Relocaliser {
    /// Builds the likelihood pyramid of `walls` (the map frame's wall
    /// segments). A map without walls (or absurd ones) relocalises nothing.
    pub fn new(walls: &[Segment2], params: RelocParams) -> Self {
        let walls: Vec<Segment2> = walls
            .iter()
            .copied()
            .filter(|s| {
                [s.a.x, s.a.y, s.b.x, s.b.y].iter().all(|v| v.is_finite()) && s.length() > 0.0
            })
            .collect();
        let pyramid = Pyramid::build(&walls, &params);
        Self {
            params,
            walls,
            pyramid,
        }
    }

    /// The tuning.
    pub fn params(&self) -> &RelocParams {
        &self.params
    }

    /// Whether there is a map to relocalise in.
    pub fn has_map(&self) -> bool {
        self.pyramid.is_some()
    }

    /// Global relocalisation: the LiDAR pose in the map of a scan's
    /// `points` (LiDAR frame), from anywhere in the map, at any heading.
    pub fn localise(&self, points: &[Point2<f64>]) -> RelocOutcome {
        let Some(py) = &self.pyramid else {
            return RelocOutcome::NotFound { best_score: 0.0 };
        };
        let m = (self.params.margin / py.res).ceil() as i32;
        let pad = ((self.params.margin + 4.0 * self.params.sigma) / py.res) as i32;
        let window = Window {
            x: (pad - m, py.w as i32 - 1 - pad + m),
            y: (pad - m, py.h as i32 - 1 - pad + m),
            heading: None,
        };
        self.search(py, points, window)
    }

    /// Localisation from a given pose: the same search within `radius`
    /// metres and `angle` radians of `guess` (a user's "I am about here").
    pub fn localise_near(
        &self,
        points: &[Point2<f64>],
        guess: &Se2,
        radius: f64,
        angle: f64,
    ) -> RelocOutcome {
        let Some(py) = &self.pyramid else {
            return RelocOutcome::NotFound { best_score: 0.0 };
        };
        let cx = ((guess.x - py.origin.x) / py.res).floor() as i32;
        let cy = ((guess.y - py.origin.y) / py.res).floor() as i32;
        let r = (radius.max(py.res) / py.res).ceil() as i32;
        let window = Window {
            x: (cx - r, cx + r),
            y: (cy - r, cy + r),
            heading: Some((guess.theta, angle.clamp(0.0, PI))),
        };
        self.search(py, points, window)
    }

    /// The scan's points, spread evenly: one per `subsample` cell (the
    /// first), then every k-th to at most `max_points`.
    fn sample(&self, points: &[Point2<f64>]) -> Vec<Point2<f64>> {
        let s = self.params.subsample.max(1e-3);
        let mut seen = std::collections::HashSet::new();
        let mut kept: Vec<Point2<f64>> = points
            .iter()
            .filter(|p| p.x.is_finite() && p.y.is_finite())
            .filter(|p| seen.insert(((p.x / s).floor() as i64, (p.y / s).floor() as i64)))
            .copied()
            .collect();
        let max = self.params.max_points.max(1);
        if kept.len() > max {
            let step = kept.len() as f64 / max as f64;
            kept = (0..max)
                .map(|i| kept[((i as f64 * step) as usize).min(kept.len() - 1)])
                .collect();
        }
        kept
    }

    fn search(&self, py: &Pyramid, points: &[Point2<f64>], win: Window) -> RelocOutcome {
        let pts = self.sample(points);
        if pts.len() < 10 {
            return RelocOutcome::NotFound { best_score: 0.0 };
        }
        let n = pts.len() as f32;
        let step = self.params.angle_step.max(1e-3);
        let headings: Vec<f64> = match win.heading {
            None => {
                let k = (2.0 * PI / step).round() as usize;
                (0..k)
                    .map(|i| -PI + i as f64 * 2.0 * PI / k as f64)
                    .collect()
            }
            Some((c, half)) => {
                let k = (half / step).ceil() as i64;
                (-k..=k).map(|i| wrap_angle(c + i as f64 * step)).collect()
            }
        };
        // Per heading: the points' cell offsets relative to the pose's cell
        // (the pose at the lower corner of its cell, so that translating by
        // whole cells moves every point by whole cells).
        let inv = 1.0 / py.res;
        let offsets: Vec<Vec<(i32, i32)>> = headings
            .iter()
            .map(|&th| {
                let (s, c) = th.sin_cos();
                pts.iter()
                    .map(|p| {
                        let x = c * p.x - s * p.y;
                        let y = s * p.x + c * p.y;
                        ((x * inv).floor() as i32, (y * inv).floor() as i32)
                    })
                    .collect()
            })
            .collect();
        let top = self.params.levels.min(py.levels.len() - 1);
        let threshold = (self.params.min_score as f32) * n;
        let best = branch_and_bound(py, &offsets, win, top, threshold, |_| true);
        let Some(best) = best else {
            return RelocOutcome::NotFound {
                best_score: self.best_coarse(py, &offsets, win, n),
            };
        };
        let best_pose = self.cell_pose(py, &headings, &best);
        let best_score = f64::from(best.bound / n);
        // The best distinct pose scoring at least the ambiguity ratio.
        let (dd, da) = (self.params.distinct_distance, self.params.distinct_angle);
        let second_threshold = (self.params.ambiguity_ratio as f32 * best.bound).max(threshold);
        let block_far = |nd: &Node| -> bool {
            // A block is worth searching unless all of it is near the best.
            let da_n = wrap_angle(headings[nd.angle] - best_pose.theta).abs();
            if da_n > da {
                return true;
            }
            let size = (1i32 << nd.level) as f64 * py.res;
            let x0 = py.origin.x + f64::from(nd.cx) * py.res;
            let y0 = py.origin.y + f64::from(nd.cy) * py.res;
            // Farthest corner of the block from the best.
            let fx = (best_pose.x - x0)
                .abs()
                .max((x0 + size - best_pose.x).abs());
            let fy = (best_pose.y - y0)
                .abs()
                .max((y0 + size - best_pose.y).abs());
            fx.hypot(fy) > dd
        };
        let second = branch_and_bound(py, &offsets, win, top, second_threshold, |nd| {
            if nd.level == 0 {
                let p = self.cell_pose(py, &headings, nd);
                (p.x - best_pose.x).hypot(p.y - best_pose.y) > dd
                    || wrap_angle(p.theta - best_pose.theta).abs() > da
            } else {
                block_far(nd)
            }
        });
        let refined = self.refine(points, &best_pose);
        let best_match = RelocMatch {
            pose: refined.map_or(best_pose, |r| r.0),
            score: best_score,
            inliers: refined.map_or(0.0, |r| r.1),
        };
        if let Some(s) = second {
            return RelocOutcome::Ambiguous {
                best: best_match,
                second: RelocMatch {
                    pose: self.cell_pose(py, &headings, &s),
                    score: f64::from(s.bound / n),
                    inliers: 0.0,
                },
            };
        }
        match refined {
            Some((_, inliers)) if inliers >= self.params.min_inliers => {
                RelocOutcome::Localized(best_match)
            }
            _ => RelocOutcome::NotFound { best_score },
        }
    }

    /// The best exact score at the coarse nodes' corners (what a failed
    /// search reports).
    fn best_coarse(&self, py: &Pyramid, offsets: &[Vec<(i32, i32)>], win: Window, n: f32) -> f64 {
        let step = 1i32 << self.params.levels.min(4);
        let mut best = 0f32;
        for o in offsets {
            let mut cy = win.y.0;
            while cy <= win.y.1 {
                let mut cx = win.x.0;
                while cx <= win.x.1 {
                    best = best.max(py.score(0, o, cx, cy));
                    cx += step;
                }
                cy += step;
            }
        }
        f64::from(best / n)
    }

    fn cell_pose(&self, py: &Pyramid, headings: &[f64], nd: &Node) -> Se2 {
        Se2::new(
            py.origin.x + f64::from(nd.cx) * py.res,
            py.origin.y + f64::from(nd.cy) * py.res,
            headings[nd.angle],
        )
    }

    /// Gauss-Newton point-to-wall refinement from `start`: every point's
    /// residual is its signed distance to the line of the nearest wall
    /// (within `inlier_distance`, widened on the first iterations). Returns
    /// the pose and the share of points on a wall.
    pub fn refine(&self, points: &[Point2<f64>], start: &Se2) -> Option<(Se2, f64)> {
        self.refine_with(&self.walls, points, start)
    }

    /// [`Self::refine`] against other walls than the map's (the map as a
    /// session has grown it), with this map's tuning.
    pub fn refine_with(
        &self,
        walls: &[Segment2],
        points: &[Point2<f64>],
        start: &Se2,
    ) -> Option<(Se2, f64)> {
        let pts = {
            let mut p = self.params.clone();
            p.max_points = p.max_points.max(400);
            p.subsample = p.subsample.min(0.05);
            Relocaliser {
                params: p,
                walls: Vec::new(),
                pyramid: None,
            }
            .sample(points)
        };
        if pts.is_empty() || walls.is_empty() {
            return None;
        }
        let mut pose = *start;
        let base = self.params.inlier_distance;
        for it in 0..12 {
            let gate = if it < 4 { base * 2.5 } else { base };
            let mut a = Matrix3::<f64>::zeros();
            let mut b = Vector3::<f64>::zeros();
            let (s, c) = pose.theta.sin_cos();
            let mut used = 0usize;
            for p in &pts {
                let q = pose.apply(*p);
                let Some((seg, d)) = nearest_wall(walls, q, gate) else {
                    continue;
                };
                let _ = d;
                let dir = seg.direction();
                let nrm = nalgebra::Vector2::new(-dir.y, dir.x);
                let r = nrm.dot(&(q - seg.a));
                // d q / d theta = R'(theta) p.
                let dq_dth = nalgebra::Vector2::new(-s * p.x - c * p.y, c * p.x - s * p.y);
                let j = Vector3::new(nrm.x, nrm.y, nrm.dot(&dq_dth));
                // Huber weight at half the gate.
                let k = 0.5 * gate;
                let wgt = if r.abs() <= k { 1.0 } else { k / r.abs() };
                a += j * j.transpose() * wgt;
                b += j * (wgt * r);
                used += 1;
            }
            if used < 6 {
                return None;
            }
            let dx = (a + Matrix3::identity() * 1e-9).lu().solve(&(-b))?;
            pose = Se2::new(pose.x + dx.x, pose.y + dx.y, pose.theta + dx.z);
            if dx.xy().norm() < 1e-5 && dx.z.abs() < 1e-6 && it >= 4 {
                break;
            }
        }
        let moved = (pose.x - start.x).hypot(pose.y - start.y);
        let res = self
            .pyramid
            .as_ref()
            .map_or(self.params.resolution, |p| p.res);
        if moved > 4.0 * res + 2.0 * base
            || wrap_angle(pose.theta - start.theta).abs() > 3.0 * self.params.angle_step
        {
            // The refinement slid away from the peak the search found.
            return None;
        }
        let on = pts
            .iter()
            .filter(|p| nearest_wall(walls, pose.apply(**p), base).is_some())
            .count();
        Some((pose, on as f64 / pts.len() as f64))
    }
}

/// Best-first branch and bound over `win` at every heading: the best leaf
/// (fine cell) with a score above `threshold` that `keep` accepts, or
/// `None`. `keep` also prunes blocks (called on every node).
fn branch_and_bound(
    py: &Pyramid,
    offsets: &[Vec<(i32, i32)>],
    win: Window,
    top: usize,
    threshold: f32,
    keep: impl Fn(&Node) -> bool,
) -> Option<Node> {
    let size = 1i32 << top;
    let mut roots = Vec::new();
    for (a, o) in offsets.iter().enumerate() {
        let mut cy = win.y.0;
        while cy <= win.y.1 {
            let mut cx = win.x.0;
            while cx <= win.x.1 {
                let nd = Node {
                    angle: a,
                    cx,
                    cy,
                    level: top,
                    bound: py.score(top, o, cx, cy),
                };
                if nd.bound > threshold && keep(&nd) {
                    roots.push(nd);
                }
                cx += size;
            }
            cy += size;
        }
    }
    // Highest bound last: the stack pops the most promising first.
    roots.sort_by(|a, b| a.bound.total_cmp(&b.bound));
    let mut stack = roots;
    let mut best: Option<Node> = None;
    let mut floor = threshold;
    while let Some(nd) = stack.pop() {
        if nd.bound <= floor {
            continue;
        }
        if nd.level == 0 {
            best = Some(nd);
            floor = nd.bound;
            continue;
        }
        let l = nd.level - 1;
        let half = 1i32 << l;
        let mut kids = Vec::with_capacity(4);
        for (dx, dy) in [(0, 0), (half, 0), (0, half), (half, half)] {
            let (cx, cy) = (nd.cx + dx, nd.cy + dy);
            if cx > win.x.1 || cy > win.y.1 {
                continue;
            }
            let kid = Node {
                angle: nd.angle,
                cx,
                cy,
                level: l,
                bound: py.score(l, &offsets[nd.angle], cx, cy),
            };
            if kid.bound > floor && keep(&kid) {
                kids.push(kid);
            }
        }
        kids.sort_by(|a, b| a.bound.total_cmp(&b.bound));
        stack.extend(kids);
    }
    best
}

/// The wall whose segment is nearest `q`, within `gate` (m).
fn nearest_wall(walls: &[Segment2], q: Point2<f64>, gate: f64) -> Option<(Segment2, f64)> {
    let mut best: Option<(Segment2, f64)> = None;
    for s in walls {
        let d = s.distance_to(q);
        if d <= gate && best.is_none_or(|b| d < b.1) {
            best = Some((*s, d));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(ax: f64, ay: f64, bx: f64, by: f64) -> Segment2 {
        Segment2::new(Point2::new(ax, ay), Point2::new(bx, by))
    }

    /// A polygon room's walls.
    fn room(v: &[(f64, f64)]) -> Vec<Segment2> {
        (0..v.len())
            .map(|i| {
                let (a, b) = (v[i], v[(i + 1) % v.len()]);
                seg(a.0, a.1, b.0, b.1)
            })
            .collect()
    }

    /// Noise-free points seen from `pose` (LiDAR frame), one per degree.
    fn scan(walls: &[Segment2], pose: &Se2) -> Vec<Point2<f64>> {
        (0..360)
            .filter_map(|i| {
                let a = (i as f64).to_radians();
                let dir = nalgebra::Vector2::new((pose.theta + a).cos(), (pose.theta + a).sin());
                let o = Point2::new(pose.x, pose.y);
                let t = walls
                    .iter()
                    .filter_map(|s| {
                        let e = s.b - s.a;
                        let den = dir.x * e.y - dir.y * e.x;
                        if den == 0.0 {
                            return None;
                        }
                        let q = s.a - o;
                        let t = (q.x * e.y - q.y * e.x) / den;
                        let u = (q.x * dir.y - q.y * dir.x) / den;
                        (t > 1e-9 && (0.0..=1.0).contains(&u)).then_some(t)
                    })
                    .fold(f64::INFINITY, f64::min);
                t.is_finite().then(|| Point2::new(t * a.cos(), t * a.sin()))
            })
            .collect()
    }

    #[test]
    fn an_l_shaped_room_localises_and_a_rectangle_is_ambiguous() {
        let l = room(&[
            (0.0, 0.0),
            (7.0, 0.0),
            (7.0, 3.0),
            (3.0, 3.0),
            (3.0, 6.0),
            (0.0, 6.0),
        ]);
        let r = Relocaliser::new(&l, RelocParams::default());
        let truth = Se2::new(1.7, 1.3, 2.1);
        match r.localise(&scan(&l, &truth)) {
            RelocOutcome::Localized(m) => {
                assert!(
                    (m.pose.x - truth.x).hypot(m.pose.y - truth.y) < 0.01,
                    "{m:?}"
                );
                assert!(wrap_angle(m.pose.theta - truth.theta).abs() < 0.2f64.to_radians());
            }
            other => panic!("{other:?}"),
        }
        // Near the given pose.
        let near = r.localise_near(&scan(&l, &truth), &Se2::new(1.5, 1.5, 2.0), 0.5, 0.3);
        assert!(near.pose().is_some(), "{near:?}");
        let rect = room(&[(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)]);
        let r = Relocaliser::new(&rect, RelocParams::default());
        let out = r.localise(&scan(&rect, &Se2::new(2.2, 1.6, 0.4)));
        assert!(matches!(out, RelocOutcome::Ambiguous { .. }), "{out:?}");
        // A map larger than the grid's cap gets coarser cells, not none.
        let long = room(&[(0.0, 0.0), (400.0, 0.0), (400.0, 12.0), (0.0, 12.0)]);
        assert!(Relocaliser::new(&long, RelocParams::default()).has_map());
        // An empty map finds nothing.
        let none = Relocaliser::new(&[], RelocParams::default());
        assert!(matches!(
            none.localise(&scan(&l, &truth)),
            RelocOutcome::NotFound { .. }
        ));
    }
}
