//! The floor plan (docs/design.md §7.2, §7.3): walls with stable ids, corners where
//! walls meet, and the closed floor region of the explored area. The
//! segmentation rendered from it is in `segmentation` ([`render_plan`]).
//!
//! The region is the union of what the LiDAR saw: each keyframe's scan, in
//! angular order around the robot, is a star-shaped polygon of free floor;
//! they are counted into a free-space grid and the outer boundary of the
//! component holding the first keyframe is traced and simplified. Walls bound
//! it because the scans end on them. Three rules make it the floor of the
//! rooms driven through rather than of every beam's reach:
//! - openings the robot did not pass through are closed, between two walls'
//!   ends or, at the mouth of a side corridor whose walls end staggered,
//!   straight across where the shorter one ends; slots under 0.2 m (two
//!   pieces of a wall offset by a recess) always;
//! - the floor hidden behind a convex corner of the room, which the free
//!   space seen beyond it encloses, is filled ([`PlanBuilder`]'s shadow
//!   fill, assuming the hidden wall turns at a right angle);
//! - the outline is moved onto the walls and closing edges it runs along
//!   (it is traced through the centres of the free cells next to them).
//!
//! Walls are long, straight and at the boundary of the free space. From the
//! wall map's confirmed walls the plan keeps those that
//! - are not seen through: clutter stands inside the room and the space
//!   behind it is seen free from elsewhere (a thin wall's other face, a
//!   parallel wall facing the other way just behind it, keeps it a wall);
//! - the robot did not drive through;
//! - lie on the outer boundary of the free space (islands inside it, the
//!   faces of furniture and boxes, are not walls of the room).
//!
//! Collinear pieces of a wall are joined across gaps nothing was seen
//! through (the shadow of a pillar).
//!
//! Corners are the intersections of walls that meet ([`find_corners`]), the
//! two ends of a step between parallel walls whose connecting wall the LiDAR
//! saw too little of to fit ([`find_steps`], kept when the connector lies on
//! the boundary of the free space), convex corners at wall ends the free
//! space wraps around, and corners hidden from the LiDAR (furniture standing
//! in them) where two walls' lines meet behind unseen extensions.

pub use super::segmentation::render_plan;
pub use super::segmentation::render_plan_per_pixel;
use crate::align::extrinsic::unmirror_point;
use crate::flood::flood_fill_4;
use crate::geometry::{Se2, Segment2};
use crate::lidar::corners::{find_corners, find_steps, CornerParams, Step};
use crate::lidar::wall_map::{Wall, WallMap};
use nalgebra::{Point2, Vector2};
use serde::Serialize;
use std::collections::HashSet;

/// Floor plan extraction parameters.
#[derive(Debug, Clone)]
pub struct PlanParams {
    /// Walls need this many supporting keyframes to enter the plan.
    pub min_wall_support: u32,
    /// Walls shorter than this (m) are left out of the plan.
    pub min_wall_length: f64,
    /// Corner detection.
    pub corners: CornerParams,
    /// Free-space grid cell (m).
    pub cell: f64,
    /// Returns beyond this range (m) do not extend the region (glass, openings).
    pub max_range: f64,
    /// Douglas-Peucker tolerance for the region outline (m).
    pub simplify: f64,
    /// Maximum region vertices (the IPC message holds 1024).
    pub max_region_vertices: usize,
    /// Openings between wall ends up to this width (m) that the robot did not
    /// pass through close the region (a doorway into a room it only looked into).
    pub max_opening: f64,
    /// Fill the floor hidden behind convex corners of the room where seen
    /// floor encloses it (a room seen only past a corridor's corner).
    pub fill_shadows: bool,
    /// How far behind a wall (m, along its normal, away from the free space
    /// it was seen from) the space is probed: a wall is at the boundary of
    /// the free space, clutter stands inside it and is seen around.
    pub see_through_depth: f64,
    /// A probe counts as seen through when at least this many scans saw it free.
    pub see_through_scans: u16,
    /// Walls seen through over more than this share of their length are
    /// clutter (furniture, boxes, a moved bin), not walls.
    pub max_see_through: f64,
    /// A parallel wall facing the other way within this distance behind a
    /// wall is its other face (a thin wall between two explored spaces), so
    /// free space behind it does not make it clutter (m).
    pub twin_distance: f64,
}

impl Default for PlanParams {
    fn default() -> Self {
        Self {
            min_wall_support: 2,
            min_wall_length: 0.3,
            // Walls of a real scan often stop short of their corner (dark
            // corners, occlusion by clutter): allow a wider gap than the
            // per-scan default.
            corners: CornerParams {
                max_gap: 0.8,
                ..CornerParams::default()
            },
            cell: 0.05,
            max_range: 8.0,
            simplify: 0.05,
            max_region_vertices: 1024,
            max_opening: 2.5,
            fill_shadows: true,
            see_through_depth: 0.2,
            see_through_scans: 2,
            max_see_through: 0.5,
            twin_distance: 0.35,
        }
    }
}

/// A wall of the floor plan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlanWall {
    /// Stable id 1..=254 (also its segmentation label).
    pub id: u32,
    /// Endpoints in the world frame (m).
    pub segment: Segment2,
    /// Keyframes that observed it.
    pub support: u32,
}

/// The floor plan in the world frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FloorPlan {
    /// Walls.
    pub walls: Vec<PlanWall>,
    /// Corners (m).
    pub corners: Vec<Point2<f64>>,
    /// Closed polygon of the explored floor (m), last vertex joins the first.
    pub region: Vec<Point2<f64>>,
}

/// The segmentation label of what is seen beyond the mapped walls (through
/// an opening, above the horizon): a wall of no mapped plane. Wall planes
/// are labelled 1..=253.
pub const BEYOND_LABEL: u8 = 254;

/// A wall is on the boundary of the free space where the region's outline
/// passes within this distance of it (m)...
const BOUNDARY_REACH: f64 = 0.2;
/// ... along at least this share of its length ...
const BOUNDARY_SHARE: f64 = 0.3;
/// ... or at least this length (m).
const BOUNDARY_LENGTH: f64 = 1.0;

/// Collinear pieces of a wall at most this far apart (m) are joined across
/// a gap nothing was seen through.
const BRIDGE_GAP: f64 = 1.5;

/// A gap between wall ends with a wall behind it closer than this (m) is an
/// alcove of the room, not an opening to close.
const MAX_ALCOVE_DEPTH: f64 = 1.5;

/// Walls closer than this in direction (rad) may lie on one plane.
const PLANE_ANGLE: f64 = 0.087;
/// Walls on one plane are at most this far apart across (m): a door or a
/// radiator recessed into a wall is part of the wall's plane.
const PLANE_OFFSET: f64 = 0.25;
/// ... and leave at most this gap along the plane between them (m).
const PLANE_GAP: f64 = 1.2;

impl FloorPlan {
    /// The walls as the segmentation labels them (`(label, footprint)`, for
    /// [`crate::render::render_plan_labels`]): walls on one plane (parallel,
    /// at most `PLANE_OFFSET` apart across, `PLANE_GAP` along) carry the label
    /// of the oldest of them, the plane's id, so a wall plane with a recess
    /// is one plane as in the ground truth of the paper's data; the short
    /// step between two offset pieces of a plane is added with the plane's
    /// label so no floor shows through between them.
    pub fn label_walls(&self) -> Vec<(u8, Segment2)> {
        let n = self.walls.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn root(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let mut steps: Vec<(usize, Segment2)> = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (&self.walls[i].segment, &self.walls[j].segment);
                let Some(step) = plane_step(a, b) else {
                    continue;
                };
                let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                parent[ri.max(rj)] = ri.min(rj);
                if let Some(s) = step {
                    steps.push((i, s));
                }
            }
        }
        // The label of a plane: its oldest (smallest) wall id.
        let mut label = vec![u32::MAX; n];
        for i in 0..n {
            let r = root(&mut parent, i);
            label[r] = label[r].min(self.walls[i].id);
        }
        let of =
            |p: &mut [usize], i: usize| label[root(p, i)].clamp(1, BEYOND_LABEL as u32 - 1) as u8;
        let mut out: Vec<(u8, Segment2)> = (0..n)
            .map(|i| (of(&mut parent, i), self.walls[i].segment))
            .collect();
        for (i, s) in steps {
            out.push((of(&mut parent, i), s));
        }
        out
    }
}

/// Whether two walls lie on one plane (`None` if not); with the step between
/// them when they are offset across it.
fn plane_step(a: &Segment2, b: &Segment2) -> Option<Option<Segment2>> {
    if a.length() < 1e-6 || b.length() < 1e-6 {
        return None;
    }
    let da = a.direction();
    if da.dot(&b.direction()).abs() < PLANE_ANGLE.cos() {
        return None;
    }
    let normal = nalgebra::Vector2::new(-da.y, da.x);
    let across = |p: &Point2<f64>| normal.dot(&(p - a.a));
    let offset = 0.5 * (across(&b.a) + across(&b.b));
    if offset.abs() > PLANE_OFFSET {
        return None;
    }
    let along = |p: &Point2<f64>| da.dot(&(p - a.a));
    let (a0, a1) = (0.0, a.length());
    let (b0, b1) = (along(&b.a).min(along(&b.b)), along(&b.a).max(along(&b.b)));
    let gap = (b0 - a1).max(a0 - b1);
    if gap > PLANE_GAP {
        return None;
    }
    if offset.abs() < 0.04 {
        return Some(None);
    }
    // The step joins the facing ends: a's end towards b, b's end towards a.
    let (b_lo, b_hi) = if along(&b.a) <= along(&b.b) {
        (b.a, b.b)
    } else {
        (b.b, b.a)
    };
    let (pa, pb) = if b0 + b1 > a0 + a1 {
        (a.b, b_lo)
    } else {
        (a.a, b_hi)
    };
    Some(Some(Segment2::new(pa, pb)))
}

/// A growable free-space raster: per cell, the number of keyframe scans
/// that saw it as free floor (saturating).
#[derive(Debug, Clone)]
struct FreeGrid {
    cell: f64,
    x0: i64,
    y0: i64,
    w: usize,
    h: usize,
    data: Vec<u16>,
}

impl FreeGrid {
    fn new(cell: f64) -> Self {
        Self {
            cell,
            x0: 0,
            y0: 0,
            w: 0,
            h: 0,
            data: Vec::new(),
        }
    }

    fn ensure(&mut self, xa: i64, ya: i64, xb: i64, yb: i64) {
        let (nx0, ny0) = if self.w == 0 {
            (xa, ya)
        } else {
            (self.x0.min(xa), self.y0.min(ya))
        };
        let (nx1, ny1) = if self.w == 0 {
            (xb, yb)
        } else {
            (
                (self.x0 + self.w as i64 - 1).max(xb),
                (self.y0 + self.h as i64 - 1).max(yb),
            )
        };
        let nw = (nx1 - nx0 + 1) as usize;
        let nh = (ny1 - ny0 + 1) as usize;
        if nw == self.w && nh == self.h && nx0 == self.x0 && ny0 == self.y0 {
            return;
        }
        // Grow with slack so repeated small growth stays cheap.
        let slack = 64;
        let (nx0, ny0) = (nx0 - slack, ny0 - slack);
        let (nw, nh) = (nw + 2 * slack as usize, nh + 2 * slack as usize);
        let mut data = vec![0u16; nw * nh];
        for y in 0..self.h {
            let sy = (self.y0 + y as i64 - ny0) as usize;
            let sx = (self.x0 - nx0) as usize;
            data[sy * nw + sx..sy * nw + sx + self.w]
                .copy_from_slice(&self.data[y * self.w..(y + 1) * self.w]);
        }
        self.x0 = nx0;
        self.y0 = ny0;
        self.w = nw;
        self.h = nh;
        self.data = data;
    }

    fn cell_of(&self, p: &Point2<f64>) -> (i64, i64) {
        (
            (p.x / self.cell).floor() as i64,
            (p.y / self.cell).floor() as i64,
        )
    }

    /// Counts one more scan for the cells whose centres lie inside `poly`
    /// (even-odd rule).
    fn fill_polygon(&mut self, poly: &[Point2<f64>]) {
        if poly.len() < 3 {
            return;
        }
        let (mut xa, mut ya, mut xb, mut yb) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for p in poly {
            let (cx, cy) = self.cell_of(p);
            xa = xa.min(cx);
            ya = ya.min(cy);
            xb = xb.max(cx);
            yb = yb.max(cy);
        }
        self.ensure(xa, ya, xb, yb);
        let n = poly.len();
        let mut xs: Vec<f64> = Vec::new();
        for cy in ya..=yb {
            let y = (cy as f64 + 0.5) * self.cell;
            xs.clear();
            for i in 0..n {
                let a = poly[i];
                let b = poly[(i + 1) % n];
                if (a.y > y) != (b.y > y) {
                    xs.push(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y));
                }
            }
            xs.sort_by(f64::total_cmp);
            let row = (cy - self.y0) as usize * self.w;
            for pair in xs.chunks_exact(2) {
                let c0 = ((pair[0] / self.cell) - 0.5).ceil() as i64;
                let c1 = ((pair[1] / self.cell) - 0.5).floor() as i64;
                for cx in c0.max(self.x0)..=c1.min(self.x0 + self.w as i64 - 1) {
                    let c = &mut self.data[row + (cx - self.x0) as usize];
                    *c = c.saturating_add(1);
                }
            }
        }
    }

    fn set(&mut self, x: i64, y: i64) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let c = &mut self.data[y as usize * self.w + x as usize];
            *c = (*c).max(1);
        }
    }

    /// Clears the cells along a segment, 8-connected, so no 4-connected
    /// flood crosses it.
    fn block_line(&mut self, a: &Point2<f64>, b: &Point2<f64>) {
        self.line(a, b, false);
    }

    /// Sets (`free`) or clears the cells along a segment as a 4-connected run.
    fn line(&mut self, a: &Point2<f64>, b: &Point2<f64>, free: bool) {
        let (ax, ay) = self.cell_of(a);
        let (bx, by) = self.cell_of(b);
        let n = (bx - ax).abs().max((by - ay).abs()).max(1);
        let mut prev: Option<(i64, i64)> = None;
        for k in 0..=n {
            let x = ax + ((bx - ax) * k + n / 2).div_euclid(n);
            let y = ay + ((by - ay) * k + n / 2).div_euclid(n);
            if let Some((px, py)) = prev {
                // A diagonal step leaves a 4-connected gap: close it.
                if px != x && py != y {
                    self.mark(x, py, free);
                }
            }
            self.mark(x, y, free);
            prev = Some((x, y));
        }
    }

    fn mark(&mut self, x: i64, y: i64, free: bool) {
        let (gx, gy) = (x - self.x0, y - self.y0);
        if gx >= 0 && gy >= 0 && (gx as usize) < self.w && (gy as usize) < self.h {
            let c = &mut self.data[gy as usize * self.w + gx as usize];
            *c = if free { (*c).max(1) } else { 0 };
        }
    }

    /// Scans that saw the cell containing world point `p` as free.
    fn count_at(&self, p: &Point2<f64>) -> u16 {
        let (cx, cy) = self.cell_of(p);
        let (gx, gy) = (cx - self.x0, cy - self.y0);
        if gx >= 0 && gy >= 0 && (gx as usize) < self.w && (gy as usize) < self.h {
            self.data[gy as usize * self.w + gx as usize]
        } else {
            0
        }
    }

    fn get(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && (x as usize) < self.w
            && (y as usize) < self.h
            && self.data[y as usize * self.w + x as usize] != 0
    }

    /// Outer boundary (cell centres, world metres) of the 4-connected
    /// component containing cell `seed` (grid-relative), by Moore tracing.
    fn outline(&self, seed: (i64, i64)) -> Vec<Point2<f64>> {
        if !self.get(seed.0, seed.1) {
            return Vec::new();
        }
        // Flood fill the component; the trace starts at its first cell in
        // row-major order (lowest row, leftmost).
        let mut comp = vec![false; self.w * self.h];
        let seed_index = seed.1 as usize * self.w + seed.0 as usize;
        let mut first = seed_index;
        flood_fill_4(self.w, self.h, seed_index, |i| {
            let take = self.data[i] != 0 && !comp[i];
            if take {
                comp[i] = true;
                first = first.min(i);
            }
            take
        });
        let start = ((first % self.w) as i64, (first / self.w) as i64);
        let inside = |x: i64, y: i64| {
            x >= 0
                && y >= 0
                && (x as usize) < self.w
                && (y as usize) < self.h
                && comp[y as usize * self.w + x as usize]
        };
        // Moore neighbourhood, clockwise starting west.
        const DIRS: [(i64, i64); 8] = [
            (-1, 0),
            (-1, -1),
            (0, -1),
            (1, -1),
            (1, 0),
            (1, 1),
            (0, 1),
            (-1, 1),
        ];
        let mut out = Vec::new();
        let mut cur = start;
        let mut back = 0usize; // we entered `start` from the west (lowest row, leftmost)
        let limit = 4 * (self.w + self.h) * 8 + 16;
        for _ in 0..limit {
            out.push(Point2::new(
                ((self.x0 + cur.0) as f64 + 0.5) * self.cell,
                ((self.y0 + cur.1) as f64 + 0.5) * self.cell,
            ));
            let mut moved = false;
            for k in 1..=8 {
                let d = (back + k) % 8;
                let (nx, ny) = (cur.0 + DIRS[d].0, cur.1 + DIRS[d].1);
                if inside(nx, ny) {
                    back = (d + 4) % 8;
                    cur = (nx, ny);
                    moved = true;
                    break;
                }
            }
            if !moved || cur == start {
                break;
            }
        }
        out
    }
}

/// The robot's path as the steps it took between 4-adjacent cells of the
/// free-space grid: each keyframe's origin joined to the previous one by a
/// 4-connected run of cells, and only the steps between neighbouring cell
/// centres kept, each once. A loop driven again and again adds no step it
/// already holds, so the path's size grows with the area driven over, not
/// with the time driven (a polyline of every keyframe grew by a point per
/// keyframe and every crossing test scanned all of it). Crossings are tested
/// against the steps, which stay within a cell of the driven path.
#[derive(Debug, Clone)]
struct PathCells {
    cell: f64,
    /// `(x, y, horizontal)`: the step from cell `(x, y)` to `(x + 1, y)`
    /// when horizontal, else to `(x, y + 1)`.
    steps: HashSet<(i64, i64, bool)>,
    /// The steps in the order first taken (deterministic iteration).
    order: Vec<(i64, i64, bool)>,
    last: Option<(i64, i64)>,
}

impl PathCells {
    fn new(cell: f64) -> Self {
        Self {
            cell,
            steps: HashSet::new(),
            order: Vec::new(),
            last: None,
        }
    }

    fn cell_of(&self, p: &Point2<f64>) -> (i64, i64) {
        (
            (p.x / self.cell).floor() as i64,
            (p.y / self.cell).floor() as i64,
        )
    }

    fn centre(&self, c: (i64, i64)) -> Point2<f64> {
        Point2::new(
            (c.0 as f64 + 0.5) * self.cell,
            (c.1 as f64 + 0.5) * self.cell,
        )
    }

    fn step(&mut self, a: (i64, i64), b: (i64, i64)) {
        let key = if a.1 == b.1 {
            (a.0.min(b.0), a.1, true)
        } else {
            (a.0, a.1.min(b.1), false)
        };
        if self.steps.insert(key) {
            self.order.push(key);
        }
    }

    /// Extends the path to `p` (a keyframe's origin).
    fn push(&mut self, p: &Point2<f64>) {
        let to = self.cell_of(p);
        let Some(from) = self.last.replace(to) else {
            return;
        };
        // The cells of the straight run from the previous origin, made
        // 4-connected as FreeGrid::line does.
        let n = (to.0 - from.0).abs().max((to.1 - from.1).abs());
        let mut prev = from;
        for k in 1..=n {
            let x = from.0 + ((to.0 - from.0) * k + n / 2).div_euclid(n);
            let y = from.1 + ((to.1 - from.1) * k + n / 2).div_euclid(n);
            if prev.0 != x && prev.1 != y {
                self.step(prev, (x, prev.1));
                prev = (x, prev.1);
            }
            if prev != (x, y) {
                self.step(prev, (x, y));
            }
            prev = (x, y);
        }
    }

    /// The steps as segments between cell centres (map frame).
    fn segments(&self) -> impl Iterator<Item = Segment2> + '_ {
        self.order.iter().map(|&(x, y, h)| {
            let b = if h { (x + 1, y) } else { (x, y + 1) };
            Segment2::new(self.centre((x, y)), self.centre(b))
        })
    }

    /// Whether a step of the path crosses `s` (map frame). The steps are
    /// bounded by the area driven over (a few thousand for a room), so a
    /// scan with a bounding-box reject is cheap.
    fn crosses(&self, s: &Segment2) -> bool {
        let (x0, x1) = (s.a.x.min(s.b.x), s.a.x.max(s.b.x));
        let (y0, y1) = (s.a.y.min(s.b.y), s.a.y.max(s.b.y));
        self.segments().any(|step| {
            step.a.x.max(step.b.x) >= x0
                && step.a.x.min(step.b.x) <= x1
                && step.a.y.max(step.b.y) >= y0
                && step.a.y.min(step.b.y) <= y1
                && segments_cross(s, &step)
        })
    }
}

fn segments_cross(a: &Segment2, b: &Segment2) -> bool {
    let cross = |o: Point2<f64>, p: Point2<f64>, q: Point2<f64>| {
        (p.x - o.x) * (q.y - o.y) - (p.y - o.y) * (q.x - o.x)
    };
    let d1 = cross(a.a, a.b, b.a);
    let d2 = cross(a.a, a.b, b.b);
    let d3 = cross(b.a, b.b, a.a);
    let d4 = cross(b.a, b.b, a.b);
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}

/// Whether `b` is the other face of the thin wall `a`: parallel, facing the
/// other way, behind `a` within `max_distance`, overlapping along it.
fn is_twin(a: &Wall, b: &Wall, max_distance: f64) -> bool {
    if a.normal.dot(&b.normal) > -15f64.to_radians().cos() {
        return false;
    }
    let mid = Point2::from((b.segment.a.coords + b.segment.b.coords) * 0.5);
    let behind = a.normal.dot(&mid.coords) - a.offset;
    if !(0.0..=max_distance).contains(&behind) {
        return false;
    }
    let dir = a.segment.direction();
    let (a0, a1) = (dir.dot(&a.segment.a.coords), dir.dot(&a.segment.b.coords));
    let (b0, b1) = (dir.dot(&b.segment.a.coords), dir.dot(&b.segment.b.coords));
    a0.max(a1).min(b0.max(b1)) - a0.min(a1).max(b0.min(b1)) > 0.0
}

/// Wall ends closer than this (m) are a slot no one passes through (two
/// pieces of a wall offset by a recess, a door frame): closed without the
/// opening tests, so beams through the slot do not leak the region.
const SLOT_WIDTH: f64 = 0.2;

/// The foot on wall `b` of the perpendicular from the end `p` of wall `a`,
/// when the two walls are parallel and face each other and the foot lies
/// within `b`: `b` reaches further than `a` there, and the opening between
/// them (the mouth of a side corridor, one wall longer than the other) is
/// where `a` ends, straight across. An edge from `p` to an end of `b`
/// instead would leave the triangle between them in the region.
fn jamb_foot(a: &Wall, p: Point2<f64>, b: &Wall) -> Option<Point2<f64>> {
    if a.normal.dot(&b.normal) > -(10f64.to_radians().cos()) {
        return None;
    }
    let d = b.segment.direction();
    let t = d.dot(&(p - b.segment.a));
    (t > 0.05 && t < b.segment.length() - 0.05).then(|| b.segment.a + d * t)
}

/// Openings to close, narrowest first, no wider than `max_width`, that the
/// robot's path does not cross: edges between the ends of two different
/// walls (each end used once), and edges from a wall's end straight across
/// onto a facing parallel wall that reaches further ([`jamb_foot`]; only the
/// end is used). Slots narrower than [`SLOT_WIDTH`] are always closed.
fn closed_openings(walls: &[Wall], path: &PathCells, max_width: f64) -> Vec<Segment2> {
    let ends: Vec<(usize, Point2<f64>)> = walls
        .iter()
        .enumerate()
        .flat_map(|(i, w)| [(i, w.segment.a), (i, w.segment.b)])
        .collect();
    // (width, end, other end if any, edge)
    let mut pairs: Vec<(f64, usize, Option<usize>, Segment2)> = Vec::new();
    for (x, (wi, p)) in ends.iter().enumerate() {
        for (y, (wj, q)) in ends.iter().enumerate().skip(x + 1) {
            let d = (p - q).norm();
            if wi != wj && d <= max_width {
                pairs.push((d, x, Some(y), Segment2::new(*p, *q)));
            }
        }
        for (j, b) in walls.iter().enumerate() {
            if j == *wi {
                continue;
            }
            if let Some(f) = jamb_foot(&walls[*wi], *p, b) {
                let d = (f - p).norm();
                if d <= max_width {
                    pairs.push((d, x, None, Segment2::new(*p, f)));
                }
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut used = vec![false; ends.len()];
    let mut out = Vec::new();
    for (d, x, y, gap) in pairs {
        if used[x] || y.is_some_and(|y| used[y]) {
            continue;
        }
        let take = |used: &mut [bool]| {
            used[x] = true;
            if let Some(y) = y {
                used[y] = true;
            }
        };
        if d < SLOT_WIDTH {
            take(&mut used);
            out.push(gap);
            continue;
        }
        let crossed = path.crosses(&gap);
        // A wall across the back of the gap, close behind it, makes it an
        // alcove or a recess of the room, not an opening.
        // (A jamb edge is between facing walls: no back.)
        let behind = walls[ends[x].0].normal
            + y.map_or(-walls[ends[x].0].normal, |y| walls[ends[y].0].normal);
        let gd = gap.direction();
        let alcove = behind.norm() > 1e-6
            && walls.iter().enumerate().any(|(k, w)| {
                if k == ends[x].0
                    || y.is_some_and(|y| k == ends[y].0)
                    || w.segment.direction().dot(&gd).abs() < 15f64.to_radians().cos()
                {
                    return false;
                }
                let mid = Point2::from((w.segment.a.coords + w.segment.b.coords) * 0.5);
                let t = gd.dot(&(mid - gap.a));
                let depth = (mid - gap.a - gd * t).dot(&behind.normalize());
                t > 0.0 && t < gap.length() && depth > 0.1 && depth < MAX_ALCOVE_DEPTH
            });
        if !crossed && !alcove {
            take(&mut used);
            out.push(gap);
        }
    }
    out
}

/// A wall end the free space wraps around (a convex corner of the room).
#[derive(Debug, Clone, Copy)]
struct ConvexEnd {
    point: Point2<f64>,
    /// Unit direction along the wall, towards and past the end.
    along: Vector2<f64>,
    /// The wall's normal: from its free side into and behind it.
    behind: Vector2<f64>,
}

/// How far from a convex corner (m, across the wall's line) its shadow is
/// filled ...
const SHADOW_WIDTH: f64 = 5.0;
/// ... and how far past the corner (m, along it) seen floor must bound it.
const SHADOW_DEPTH: f64 = 3.0;
/// The first this many metres across are the wall's own body.
const SHADOW_BODY: f64 = 0.15;

/// Walls are extended at most this far (m) to a corner hidden from the
/// LiDAR ([`PlanBuilder::hidden_corners`]).
const HIDDEN_CORNER_REACH: f64 = 3.0;
/// A wall running past the crossing by up to this much (m) still ends there.
const HIDDEN_CORNER_OVERLAP: f64 = 0.05;

/// Outline vertices within this distance (m) of a wall or a closing edge are
/// moved onto it.
const SNAP_REACH: f64 = 0.125;

/// Moves the outline's vertices onto the wall lines and closing edges they
/// lie along. The outline runs through the centres of the free cells next to
/// a wall, half to one and a half cells inside it; on the wall itself the
/// region's area is unbiased. Only vertices on a wall's free side (its
/// `normal` points away from them) move onto it, so the free space seen
/// behind a thin wall is not folded onto its front; a vertex near two edges
/// that cross moves to their crossing (a corner).
fn snap_to_edges(
    outline: &[Point2<f64>],
    edges: &[(Segment2, Option<Vector2<f64>>)],
) -> Vec<Point2<f64>> {
    outline
        .iter()
        .map(|v| {
            let near: Vec<&Segment2> = edges
                .iter()
                .filter(|(s, normal)| {
                    let d = s.direction();
                    let len = s.length();
                    if len < 1e-6 {
                        return false;
                    }
                    let t = d.dot(&(v - s.a));
                    let across = Vector2::new(-d.y, d.x).dot(&(v - s.a));
                    let front = normal.is_none_or(|n| n.dot(&(v - s.a)) <= 0.0);
                    t > -SNAP_REACH && t < len + SNAP_REACH && across.abs() <= SNAP_REACH && front
                })
                .map(|(s, _)| s)
                .collect();
            let project = |s: &Segment2| {
                let d = s.direction();
                s.a + d * d.dot(&(v - s.a))
            };
            match near.as_slice() {
                [] => *v,
                [s] => project(s),
                [s, rest @ ..] => rest
                    .iter()
                    .find_map(|o| {
                        line_crossing(s, o).filter(|x| (x - v).norm() <= 2.0 * SNAP_REACH)
                    })
                    .unwrap_or_else(|| project(s)),
            }
        })
        .collect()
}

/// Where the lines through two segments cross, `None` when near parallel.
fn line_crossing(a: &Segment2, b: &Segment2) -> Option<Point2<f64>> {
    let (da, db) = (a.direction(), b.direction());
    let den = da.x * db.y - da.y * db.x;
    if den.abs() < 0.2 {
        return None;
    }
    let w = b.a - a.a;
    let t = (w.x * db.y - w.y * db.x) / den;
    Some(a.a + da * t)
}

/// Douglas-Peucker simplification of a closed polygon.
fn simplify_closed(poly: &[Point2<f64>], tol: f64) -> Vec<Point2<f64>> {
    if poly.len() < 4 {
        return poly.to_vec();
    }
    // Split at the point farthest from the first to make two open chains.
    let far = (1..poly.len())
        .max_by(|&a, &b| {
            (poly[a] - poly[0])
                .norm_squared()
                .total_cmp(&(poly[b] - poly[0]).norm_squared())
        })
        .unwrap_or(poly.len() / 2);
    let mut keep = vec![false; poly.len()];
    keep[0] = true;
    keep[far] = true;
    fn dp(p: &[Point2<f64>], i: usize, j: usize, tol: f64, keep: &mut [bool]) {
        if j <= i + 1 {
            return;
        }
        let seg = Segment2::new(p[i], p[j % p.len()]);
        let (mut best, mut bi) = (0.0, i);
        for (k, q) in p.iter().enumerate().take(j).skip(i + 1) {
            let d = seg.distance_to(*q);
            if d > best {
                best = d;
                bi = k;
            }
        }
        if best > tol {
            keep[bi] = true;
            dp(p, i, bi, tol, keep);
            dp(p, bi, j, tol, keep);
        }
    }
    dp(poly, 0, far, tol, &mut keep);
    dp(poly, far, poly.len(), tol, &mut keep);
    poly.iter()
        .zip(keep)
        .filter_map(|(p, k)| k.then_some(*p))
        .collect()
}

/// Accumulates free space and builds floor plans.
#[derive(Debug, Clone)]
pub struct PlanBuilder {
    params: PlanParams,
    grid: FreeGrid,
    first: Option<Point2<f64>>,
    path: PathCells,
}

impl PlanBuilder {
    /// An empty builder.
    pub fn new(params: PlanParams) -> Self {
        let grid = FreeGrid::new(params.cell);
        let path = PathCells::new(params.cell);
        Self {
            params,
            grid,
            first: None,
            path,
        }
    }

    /// Adds a keyframe scan (points in the LiDAR frame, pose in the map).
    pub fn add_scan(&mut self, pose: &Se2, points: &[Point2<f64>]) {
        let origin = Point2::new(pose.x, pose.y);
        self.first.get_or_insert(origin);
        self.path.push(&origin);
        let mut pts: Vec<(f64, Point2<f64>)> = points
            .iter()
            .filter(|p| p.coords.norm() <= self.params.max_range && p.coords.norm() > 0.05)
            .map(|p| (p.y.atan2(p.x), pose.apply(*p)))
            .collect();
        if pts.len() < 3 {
            return;
        }
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut poly = Vec::with_capacity(pts.len() + 1);
        // Angular gaps wider than 10 degrees go back through the robot so no
        // unseen floor is claimed.
        for (k, (a, p)) in pts.iter().enumerate() {
            let prev = if k == 0 {
                pts[pts.len() - 1].0 - std::f64::consts::TAU
            } else {
                pts[k - 1].0
            };
            if a - prev > 10f64.to_radians() {
                poly.push(origin);
            }
            poly.push(*p);
        }
        self.grid.fill_polygon(&poly);
    }

    /// Whether the robot's path crosses `wall` (world frame; `mirrored` as
    /// for [`Self::plan`]). A wall cannot stand where the robot drove: such a
    /// segment is a bad merge or an outlier line in the map.
    pub fn path_crosses(&self, wall: &Segment2, mirrored: bool) -> bool {
        // Un-mirroring is its own inverse: the wall back in the map frame.
        self.path.crosses(&Segment2::new(
            unmirror_point(wall.a, mirrored),
            unmirror_point(wall.b, mirrored),
        ))
    }

    /// Per probe along `w` (5 cm apart), whether the space behind it was seen
    /// free by enough scans.
    fn see_through(&self, w: &Wall) -> Vec<bool> {
        let len = w.segment.length();
        let n = (len / 0.05).ceil().max(1.0) as usize;
        let d = self.params.see_through_depth;
        (0..n)
            .map(|i| {
                let t = (i as f64 + 0.5) / n as f64;
                let p = w.segment.a + (w.segment.b - w.segment.a) * t;
                [d, d + 0.1].iter().any(|k| {
                    self.grid.count_at(&(p + w.normal * *k)) >= self.params.see_through_scans
                })
            })
            .collect()
    }

    /// The walls of the plan: confirmed, long enough, not clutter (seen
    /// through, i.e. with free space on both sides, and no other face behind
    /// it).
    fn plan_walls(&self, walls: &WallMap) -> Vec<Wall> {
        let candidates: Vec<&Wall> = walls
            .confirmed(self.params.min_wall_support)
            .filter(|w| w.segment.length() >= self.params.min_wall_length)
            .collect();
        candidates
            .iter()
            .filter(|w| {
                candidates
                    .iter()
                    .any(|o| is_twin(w, o, self.params.twin_distance))
                    || {
                        let probes = self.see_through(w);
                        let through = probes.iter().filter(|s| **s).count();
                        through as f64 <= self.params.max_see_through * probes.len() as f64
                    }
            })
            .map(|w| (*w).clone())
            .collect()
    }

    /// Steps between parallel walls whose connector lies on the boundary of
    /// the free space: seen free on one side only, and not driven through.
    fn boundary_steps(&self, walls: &[Wall]) -> Vec<Step> {
        find_steps(walls.iter(), &self.params.corners)
            .into_iter()
            .filter(|s| {
                let c = &s.connector;
                let len = c.length();
                if len < 1e-6 {
                    return false;
                }
                let d = (c.b - c.a) / len;
                let n = nalgebra::Vector2::new(-d.y, d.x);
                let m = Point2::from((c.a.coords + c.b.coords) * 0.5);
                let probe =
                    |k: f64| self.grid.count_at(&(m + n * k)) >= self.params.see_through_scans;
                let depth = self.params.see_through_depth;
                probe(depth) != probe(-depth) && !self.path.crosses(c)
            })
            .collect()
    }

    /// Joins collinear pieces of a wall across gaps the LiDAR saw nothing
    /// through (the wall behind a pillar or a box, seen from one side only):
    /// a gap with free space seen behind it is an opening and stays open, as
    /// does one the robot drove through. The older piece is extended.
    fn bridge_shadows(&self, walls: &mut [Wall]) {
        let d = self.params.see_through_depth;
        let free = |p: Point2<f64>| self.grid.count_at(&p) >= self.params.see_through_scans;
        for i in 0..walls.len() {
            for j in 0..walls.len() {
                if i == j || walls[i].id > walls[j].id {
                    continue;
                }
                let (a, b) = (&walls[i], &walls[j]);
                if a.normal.dot(&b.normal) < 5f64.to_radians().cos() {
                    continue;
                }
                let n = a.normal;
                let across = 0.5 * (n.dot(&b.segment.a.coords) + n.dot(&b.segment.b.coords));
                if (across - a.offset).abs() > 0.05 {
                    continue;
                }
                let dir = a.segment.direction();
                let span = |w: &Wall| {
                    let (s, e) = (dir.dot(&w.segment.a.coords), dir.dot(&w.segment.b.coords));
                    (s.min(e), s.max(e))
                };
                let ((a0, a1), (b0, b1)) = (span(a), span(b));
                let (from, to) = if b0 >= a1 {
                    (a1, b0)
                } else if a0 >= b1 {
                    (b1, a0)
                } else {
                    continue;
                };
                if to - from > BRIDGE_GAP {
                    continue;
                }
                let at = |t: f64| Point2::from(n * a.offset + dir * t);
                let gap = Segment2::new(at(from), at(to));
                let m = Point2::from((gap.a.coords + gap.b.coords) * 0.5);
                let seen_through = free(m + n * d) || free(m + n * (d + 0.1));
                let driven = self.path.crosses(&gap);
                if seen_through || driven {
                    continue;
                }
                let (lo, hi) = (a0.min(b0), a1.max(b1));
                walls[i] = walls[i].with_extent(Segment2::new(at(lo), at(hi)));
            }
        }
    }

    /// Corners of the room hidden from the LiDAR (furniture standing in
    /// them): two walls at an angle whose lines meet beyond both their ends,
    /// within `HIDDEN_CORNER_REACH`, with each wall on the other's free side
    /// (a corner seen from inside the room), where nothing was seen free
    /// behind either extension and the robot did not drive across it. Were
    /// the walls not there, the scans would have seen through the extensions
    /// from the room.
    fn hidden_corners(&self, walls: &[Wall], corners: &[Point2<f64>]) -> Vec<Point2<f64>> {
        let free = |p: Point2<f64>| self.grid.count_at(&p) >= self.params.see_through_scans;
        // Nothing seen free behind the extension (at the see-through depth,
        // as for `see_through`: the cells on a wall's own line hold the
        // scans' noise), its last 0.1 m before the crossing aside.
        let depth = self.params.see_through_depth;
        let clear = |from: Point2<f64>, to: Point2<f64>, behind: Vector2<f64>| {
            let len = (to - from).norm();
            let n = (len / 0.05).ceil() as usize;
            let seg = Segment2::new(from, to);
            (0..=n)
                .map(|k| k as f64 * len / n.max(1) as f64)
                .filter(|t| *t < len - 0.1)
                .all(|t| !free(from + (to - from) * (t / len.max(1e-9)) + behind * depth))
                && !self.path.crosses(&seg)
        };
        let mut found = Vec::new();
        for (i, a) in walls.iter().enumerate() {
            for b in walls.iter().skip(i + 1) {
                if a.normal.dot(&b.normal).abs() > 60f64.to_radians().cos() {
                    continue;
                }
                let Some(c) = line_crossing(&a.segment, &b.segment) else {
                    continue;
                };
                // Each wall on the other's free side (behind its normal's tail).
                let mid = |w: &Wall| Point2::from((w.segment.a.coords + w.segment.b.coords) * 0.5);
                if a.normal.dot(&mid(b).coords) - a.offset > 0.0
                    || b.normal.dot(&mid(a).coords) - b.offset > 0.0
                {
                    continue;
                }
                // The end of each wall towards the crossing, which lies beyond it.
                // (A wall may already reach it, up to `HIDDEN_CORNER_OVERLAP`.)
                let toward = |w: &Wall| -> Option<Point2<f64>> {
                    let d = w.segment.direction();
                    let t = d.dot(&(c - w.segment.a));
                    let len = w.segment.length();
                    if t > len - HIDDEN_CORNER_OVERLAP {
                        Some(w.segment.b)
                    } else if t < HIDDEN_CORNER_OVERLAP {
                        Some(w.segment.a)
                    } else {
                        None
                    }
                };
                let (Some(ea), Some(eb)) = (toward(a), toward(b)) else {
                    continue;
                };
                let (la, lb) = ((c - ea).norm(), (c - eb).norm());
                if la > HIDDEN_CORNER_REACH || lb > HIDDEN_CORNER_REACH {
                    continue;
                }
                if clear(ea, c, a.normal) && clear(eb, c, b.normal) {
                    found.push((la + lb, c, ea, eb));
                }
            }
        }
        // Shortest completions first; a wall end already at a corner (found,
        // or completed here) is not extended past it: beyond that corner the
        // wall's line runs outside the room, unseen for that reason alone.
        found.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut out: Vec<Point2<f64>> = Vec::new();
        for (len, c, ea, eb) in found {
            let cornered = |e: &Point2<f64>| {
                (c - e).norm() > 0.15
                    && corners
                        .iter()
                        .chain(out.iter())
                        .any(|k| (k - e).norm() < 0.15)
            };
            if len > 0.0 && (cornered(&ea) || cornered(&eb)) {
                continue;
            }
            out.push(c);
        }
        out
    }

    /// Convex corners at wall ends the boundary turns around: where the free
    /// space continues beyond a wall's end along its line and wraps behind
    /// it, while behind the wall just before its end is not free (the wall
    /// has a body there). The wall the boundary turns onto is not mapped
    /// (seen only edge-on), but the turn is. A wall end with another wall
    /// continuing on its line within `max_opening` is a doorway's jamb, not a
    /// corner; ends near a corner already found are skipped.
    fn convex_ends(&self, walls: &[Wall], corners: &[Point2<f64>]) -> Vec<ConvexEnd> {
        let d = self.params.see_through_depth;
        let free = |p: Point2<f64>| self.grid.count_at(&p) >= self.params.see_through_scans;
        let mut out: Vec<ConvexEnd> = Vec::new();
        for w in walls.iter().filter(|w| w.segment.length() >= 0.5) {
            let u_ab = w.segment.direction();
            for (e, u) in [(w.segment.a, -u_ab), (w.segment.b, u_ab)] {
                if corners
                    .iter()
                    .chain(out.iter().map(|c| &c.point))
                    .any(|c| (c - e).norm() < 0.3)
                {
                    continue;
                }
                let n = w.normal;
                let turns = free(e + u * d)
                    && free(e + u * d + n * d)
                    && !free(e - u * d + n * d)
                    && !free(e - u * d + n * (d + 0.1));
                if !turns {
                    continue;
                }
                let jamb = walls.iter().any(|o| {
                    o.id != w.id
                        && o.normal.dot(&n) > 10f64.to_radians().cos()
                        && (n.dot(&o.segment.a.coords) - w.offset).abs() < 0.15
                        && [o.segment.a, o.segment.b].iter().any(|q| {
                            let t = u.dot(&(q - e));
                            t > 0.0 && t < self.params.max_opening
                        })
                });
                if !jamb {
                    out.push(ConvexEnd {
                        point: e,
                        along: u,
                        behind: n,
                    });
                }
            }
        }
        out
    }

    /// The outer boundary (cell centres, unsimplified) of the free space
    /// connected to the first keyframe, bounded by `walls` (and the openings
    /// between them closed, with `close_openings`), with the floor hidden
    /// behind each of `shadows` added ([`Self::fill_shadow`]). Also returns
    /// the closing edges of the openings.
    fn outline(
        &self,
        walls: &[Wall],
        close_openings: bool,
        shadows: &[ConvexEnd],
    ) -> Option<(Vec<Point2<f64>>, Vec<Segment2>)> {
        let f = self.first?;
        let mut grid = self.grid.clone();
        let closures = if close_openings {
            closed_openings(walls, &self.path, self.params.max_opening)
        } else {
            Vec::new()
        };
        // The walls and closing edges alone, as 0 cells on a grid of 1s: the
        // shadow fill must not run through them.
        let mut barrier = grid.clone();
        barrier.data.iter_mut().for_each(|c| *c = 1);
        for s in walls.iter().map(|w| &w.segment).chain(closures.iter()) {
            barrier.block_line(&s.a, &s.b);
        }
        if self.params.fill_shadows {
            for end in shadows {
                self.fill_shadow(&mut grid, &barrier, end);
            }
        }
        for s in walls.iter().map(|w| &w.segment).chain(closures.iter()) {
            grid.block_line(&s.a, &s.b);
        }
        // Where the robot drove is free, whatever a (possibly misplaced)
        // wall says: this also keeps every visited part connected to the start.
        for step in self.path.segments() {
            grid.line(&step.a, &step.b, true);
        }
        let (cx, cy) = grid.cell_of(&f);
        grid.set(cx - grid.x0, cy - grid.y0);
        Some((grid.outline((cx - grid.x0, cy - grid.y0)), closures))
    }

    /// Adds to `grid` the floor hidden behind a convex wall end: the corner
    /// of the room the wall turns at occludes the floor just past it, so the
    /// scans leave a shadow there that the free space seen further away
    /// encloses (a room beside a corridor, seen only past the corridor's
    /// corner). Assuming the hidden wall runs on from the corner at a right
    /// angle (indoor walls mostly do), the cells between that line and the
    /// free space seen beyond it are floor. Column by column away from the
    /// corner (up to `SHADOW_WIDTH`), cells are walked from the hidden line
    /// along the wall's direction until seen free floor (at most
    /// `SHADOW_DEPTH`); a column that meets a wall or a closed opening (a
    /// cell of `barrier` at 0) first, or that finds no free floor, ends the
    /// fill: the shadow is filled only where observed floor bounds it, never
    /// out into space nothing was seen in.
    fn fill_shadow(&self, grid: &mut FreeGrid, barrier: &FreeGrid, end: &ConvexEnd) {
        // Half-cell steps, so no cell is skipped.
        let step = 0.5 * grid.cell;
        // Seen floor, by more than a stray beam.
        let seen = |g: &FreeGrid, p: &Point2<f64>| g.count_at(p) >= self.params.see_through_scans;
        let open = |p: &Point2<f64>| {
            let (x, y) = barrier.cell_of(p);
            let (gx, gy) = (x - barrier.x0, y - barrier.y0);
            gx < 0
                || gy < 0
                || gx as usize >= barrier.w
                || gy as usize >= barrier.h
                || barrier.data[gy as usize * barrier.w + gx as usize] != 0
        };
        let columns = (SHADOW_WIDTH / step).ceil() as usize;
        let depth = (SHADOW_DEPTH / step).ceil() as usize;
        let mut walked: Vec<Point2<f64>> = Vec::new();
        for k in 1..=columns {
            let across = k as f64 * step;
            // The first columns run along the wall's body, where the scans'
            // noise about its fitted line and its own raster leave stray
            // cells: they are filled where they can be but end nothing.
            let body = across < SHADOW_BODY;
            let base = end.point + end.behind * across + end.along * step;
            // Floor seen before the hidden line (beyond the noise of the
            // wall's fit): no wall runs there.
            if seen(grid, &(base - end.along * (SHADOW_BODY + step))) {
                if body {
                    continue;
                }
                break;
            }
            walked.clear();
            let mut bounded = false;
            for t in 0..depth {
                let p = base + end.along * (t as f64 * step);
                if !open(&p) {
                    break;
                }
                if seen(grid, &p) {
                    bounded = true;
                    break;
                }
                walked.push(p);
            }
            if !bounded {
                if body {
                    continue;
                }
                break;
            }
            for p in &walked {
                let (x, y) = grid.cell_of(p);
                grid.mark(x, y, true);
            }
        }
    }

    /// Cells of the free grid within `BOUNDARY_REACH` of an outline point.
    fn near_outline(&self, outline: &[Point2<f64>]) -> Vec<bool> {
        let g = &self.grid;
        let mut near = vec![false; g.w * g.h];
        let k = (BOUNDARY_REACH / g.cell).ceil() as i64;
        for p in outline {
            let (cx, cy) = g.cell_of(p);
            let (gx, gy) = (cx - g.x0, cy - g.y0);
            for y in (gy - k).max(0)..=(gy + k).min(g.h as i64 - 1) {
                for x in (gx - k).max(0)..=(gx + k).min(g.w as i64 - 1) {
                    near[y as usize * g.w + x as usize] = true;
                }
            }
        }
        near
    }

    /// Whether a wall lies on the outer boundary of the free space: at least
    /// `BOUNDARY_SHARE` of it, or `BOUNDARY_LENGTH` metres, near the outline.
    fn on_boundary(&self, w: &Wall, near: &[bool]) -> bool {
        let g = &self.grid;
        let len = w.segment.length();
        let n = (len / 0.05).ceil().max(1.0) as usize;
        let hits = (0..n)
            .filter(|i| {
                let t = (*i as f64 + 0.5) / n as f64;
                let p = w.segment.a + (w.segment.b - w.segment.a) * t;
                let (cx, cy) = g.cell_of(&p);
                let (gx, gy) = (cx - g.x0, cy - g.y0);
                gx >= 0
                    && gy >= 0
                    && (gx as usize) < g.w
                    && (gy as usize) < g.h
                    && near[gy as usize * g.w + gx as usize]
            })
            .count();
        hits as f64 >= BOUNDARY_SHARE * n as f64 || hits as f64 * len / n as f64 >= BOUNDARY_LENGTH
    }

    /// The floor plan of a wall map in the world frame.
    pub fn plan(&self, walls: &WallMap, mirrored: bool) -> FloorPlan {
        let mut chosen = self.plan_walls(walls);
        // A wall cannot stand where the robot drove (a bad merge or an
        // outlier line); it would also occlude everything behind it.
        chosen.retain(|w| !self.path.crosses(&w.segment));
        // Walls away from the outer boundary of the free space are islands
        // inside it (the faces of furniture and boxes), not walls of the room.
        if let Some((outline, _)) = self.outline(&chosen, false, &[]) {
            let near = self.near_outline(&outline);
            chosen.retain(|w| self.on_boundary(w, &near));
        }
        self.bridge_shadows(&mut chosen);
        let mut corner_points: Vec<Point2<f64>> = find_corners(chosen.iter(), &self.params.corners)
            .into_iter()
            .map(|c| c.point)
            .collect();
        for step in self.boundary_steps(&chosen) {
            for p in [step.connector.a, step.connector.b] {
                if !corner_points.iter().any(|c| (c - p).norm() < 0.1) {
                    corner_points.push(p);
                }
            }
        }
        for c in self.hidden_corners(&chosen, &corner_points) {
            if !corner_points.iter().any(|p| (p - c).norm() < 0.3) {
                corner_points.push(c);
            }
        }
        let ends = self.convex_ends(&chosen, &corner_points);
        corner_points.extend(ends.iter().map(|e| e.point));
        let corners = corner_points
            .into_iter()
            .map(|c| unmirror_point(c, mirrored))
            .collect();
        let plan_walls = chosen
            .iter()
            .map(|w| PlanWall {
                id: w.id,
                segment: Segment2::new(
                    unmirror_point(w.segment.a, mirrored),
                    unmirror_point(w.segment.b, mirrored),
                ),
                support: w.support,
            })
            .collect();
        let region = match self.outline(&chosen, true, &ends) {
            Some((outline, closures)) => {
                let edges: Vec<(Segment2, Option<Vector2<f64>>)> = chosen
                    .iter()
                    .map(|w| (w.segment, Some(w.normal)))
                    .chain(closures.into_iter().map(|c| (c, None)))
                    .collect();
                let outline = snap_to_edges(&outline, &edges);
                let mut tol = self.params.simplify;
                let mut r = simplify_closed(&outline, tol);
                while r.len() > self.params.max_region_vertices {
                    tol *= 1.5;
                    r = simplify_closed(&outline, tol);
                }
                r.into_iter().map(|p| unmirror_point(p, mirrored)).collect()
            }
            None => Vec::new(),
        };
        FloorPlan {
            walls: plan_walls,
            corners,
            region,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::polygon_area;

    #[test]
    fn a_recessed_piece_of_a_wall_is_on_its_plane() {
        let wall = |id, a: (f64, f64), b: (f64, f64)| PlanWall {
            id,
            segment: Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1)),
            support: 5,
        };
        let plan = FloorPlan {
            walls: vec![
                // A wall at x = 1 with a piece recessed 0.17 m (a door), and
                // the wall across the corridor.
                wall(3, (1.0, 0.0), (1.0, 5.5)),
                wall(9, (0.83, 5.5), (0.83, 7.4)),
                wall(4, (3.4, 0.0), (3.4, 7.4)),
            ],
            ..FloorPlan::default()
        };
        let labels = plan.label_walls();
        assert_eq!(labels[0].0, 3);
        assert_eq!(labels[1].0, 3, "the recessed piece takes the plane's id");
        assert_eq!(labels[2].0, 4);
        // The step between the two pieces closes the gap with the plane's label.
        assert_eq!(labels.len(), 4);
        let (l, step) = labels[3];
        assert_eq!(l, 3);
        assert!((step.length() - 0.17).abs() < 1e-9, "{step:?}");
    }

    #[test]
    fn the_path_of_a_loop_driven_again_does_not_grow() {
        // A 3 m x 2 m rectangle driven ten times, keyframes 0.13 m apart,
        // each lap a little off the last (noise below a cell).
        let corners = [(0.0, 0.0), (3.0, 0.0), (3.0, 2.0), (0.0, 2.0), (0.0, 0.0)];
        let mut path = PathCells::new(0.05);
        let mut sizes = Vec::new();
        for lap in 0..10 {
            let jitter = 0.004 * f64::from(lap % 3);
            for c in corners.windows(2) {
                let a: Point2<f64> = Point2::new(c[0].0, c[0].1);
                let b: Point2<f64> = Point2::new(c[1].0, c[1].1);
                let n = ((b - a).norm() / 0.13).ceil() as usize;
                for k in 0..n {
                    let p = a + (b - a) * (k as f64 / n as f64);
                    path.push(&Point2::new(p.x + 0.011 + jitter, p.y + 0.013 + jitter));
                }
            }
            sizes.push(path.order.len());
        }
        // About one step per cell of the 10 m perimeter.
        assert!((190..=260).contains(&sizes[0]), "{sizes:?}");
        assert!(sizes[9] <= sizes[0] + 10, "{sizes:?}");
        // Crossings: a doorway across the bottom edge is crossed, a wall
        // inside the loop and one outside it are not.
        let seg = |a: (f64, f64), b: (f64, f64)| {
            Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1))
        };
        assert!(path.crosses(&seg((1.5, -0.4), (1.5, 0.4))));
        assert!(path.crosses(&seg((2.6, 1.0), (3.4, 1.2))));
        assert!(!path.crosses(&seg((1.0, 0.5), (2.0, 1.5))));
        assert!(!path.crosses(&seg((-0.5, -0.5), (3.5, -0.5))));
    }

    #[test]
    fn region_of_a_square_room() {
        // A robot at the centre of a 4 m x 4 m room sees its walls.
        let mut pts = Vec::new();
        for k in 0..720 {
            let a = k as f64 * std::f64::consts::TAU / 720.0;
            let (s, c) = a.sin_cos();
            let r = (2.0 / c.abs()).min(2.0 / s.abs());
            pts.push(Point2::new(r * c, r * s));
        }
        let mut b = PlanBuilder::new(PlanParams::default());
        b.add_scan(&Se2::identity(), &pts);
        let plan = b.plan(&WallMap::new(Default::default()), false);
        let area = polygon_area(&plan.region);
        assert!((area - 16.0).abs() < 0.5, "area {area}");
        assert!(plan.region.len() <= 40, "{} vertices", plan.region.len());
    }
}
