//! The floor plan (DESIGN.md step 7): walls with stable ids, corners where
//! walls meet, and the closed floor region of the explored area.
//!
//! The region is the union of what the LiDAR saw: each keyframe's scan, in
//! angular order around the robot, is a star-shaped polygon of free floor;
//! they are rasterised into a free-space grid and the outer boundary of the
//! component holding the first keyframe is traced and simplified. Walls bound
//! it because the scans end on them.

use crate::align::extrinsic::unmirror_point;
use crate::geometry::{Se2, Segment2};
use crate::lidar::corners::{find_corners, CornerParams};
use crate::lidar::wall_map::WallMap;
use nalgebra::Point2;
use serde::Serialize;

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

/// A growable free-space raster.
#[derive(Debug, Clone)]
struct FreeGrid {
    cell: f64,
    x0: i64,
    y0: i64,
    w: usize,
    h: usize,
    data: Vec<u8>,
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
        let mut data = vec![0u8; nw * nh];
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

    /// Marks the cells whose centres lie inside `poly` (even-odd rule).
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
                    self.data[row + (cx - self.x0) as usize] = 1;
                }
            }
        }
    }

    fn set(&mut self, x: i64, y: i64) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.data[y as usize * self.w + x as usize] = 1;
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
            self.data[gy as usize * self.w + gx as usize] = u8::from(free);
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
        // Flood fill the component.
        let mut comp = vec![false; self.w * self.h];
        let mut stack = vec![seed];
        comp[seed.1 as usize * self.w + seed.0 as usize] = true;
        let mut start = seed;
        while let Some((x, y)) = stack.pop() {
            if (y, x) < (start.1, start.0) {
                start = (x, y);
            }
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let (nx, ny) = (x + dx, y + dy);
                if self.get(nx, ny) {
                    let k = ny as usize * self.w + nx as usize;
                    if !comp[k] {
                        comp[k] = true;
                        stack.push((nx, ny));
                    }
                }
            }
        }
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

/// Openings to close: pairs of ends of different walls, nearest first, each
/// end used once, no wider than `max_width`, that the robot's path does not
/// cross.
fn closed_openings(
    walls: &[&crate::lidar::wall_map::Wall],
    path: &[Point2<f64>],
    max_width: f64,
) -> Vec<Segment2> {
    let ends: Vec<(usize, Point2<f64>)> = walls
        .iter()
        .enumerate()
        .flat_map(|(i, w)| [(i, w.segment.a), (i, w.segment.b)])
        .collect();
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (x, (wi, p)) in ends.iter().enumerate() {
        for (y, (wj, q)) in ends.iter().enumerate().skip(x + 1) {
            let d = (p - q).norm();
            if wi != wj && d > 0.2 && d <= max_width {
                pairs.push((d, x, y));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut used = vec![false; ends.len()];
    let mut out = Vec::new();
    for (_, x, y) in pairs {
        if used[x] || used[y] {
            continue;
        }
        let gap = Segment2::new(ends[x].1, ends[y].1);
        let crossed = path
            .windows(2)
            .any(|s| segments_cross(&gap, &Segment2::new(s[0], s[1])));
        if !crossed {
            used[x] = true;
            used[y] = true;
            out.push(gap);
        }
    }
    out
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
    path: Vec<Point2<f64>>,
}

impl PlanBuilder {
    /// An empty builder.
    pub fn new(params: PlanParams) -> Self {
        let grid = FreeGrid::new(params.cell);
        Self {
            params,
            grid,
            first: None,
            path: Vec::new(),
        }
    }

    /// Adds a keyframe scan (points in the LiDAR frame, pose in the map).
    pub fn add_scan(&mut self, pose: &Se2, points: &[Point2<f64>]) {
        let origin = Point2::new(pose.x, pose.y);
        self.first.get_or_insert(origin);
        self.path.push(origin);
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
        self.path.windows(2).any(|s| {
            let seg = Segment2::new(
                unmirror_point(s[0], mirrored),
                unmirror_point(s[1], mirrored),
            );
            segments_cross(wall, &seg)
        })
    }

    /// The floor plan of a wall map in the world frame.
    pub fn plan(&self, walls: &WallMap, mirrored: bool) -> FloorPlan {
        let chosen: Vec<_> = walls
            .confirmed(self.params.min_wall_support)
            .filter(|w| w.segment.length() >= self.params.min_wall_length)
            .collect();
        let corners = find_corners(chosen.iter().copied(), &self.params.corners)
            .into_iter()
            .map(|c| unmirror_point(c.point, mirrored))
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
        let region = match self.first {
            Some(f) => {
                let mut grid = self.grid.clone();
                for w in &chosen {
                    grid.block_line(&w.segment.a, &w.segment.b);
                }
                for g in closed_openings(&chosen, &self.path, self.params.max_opening) {
                    grid.block_line(&g.a, &g.b);
                }
                // Where the robot drove is free, whatever a (possibly
                // misplaced) wall says: this also keeps every visited part
                // connected to the start.
                for w in self.path.windows(2) {
                    grid.line(&w[0], &w[1], true);
                }
                let (cx, cy) = grid.cell_of(&f);
                grid.set(cx - grid.x0, cy - grid.y0);
                let outline = grid.outline((cx - grid.x0, cy - grid.y0));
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
