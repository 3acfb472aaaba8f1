//! An occupancy grid accumulated from keyframe scans, and the closed floor
//! region of the explored area traced from it (the floor plan's `region`,
//! docs/design.md §7.3 and the offline output contract, §9.1).
//!
//! Each return marks the cells its beam crosses as free and its end cell as
//! occupied, in log-odds. The floor region is the connected free space that
//! contains a seed (a pose the robot occupied): free cells, small gaps
//! between beams closed morphologically (never across occupied cells), its
//! outer boundary traced with the region on the left (counter-clockwise) and
//! simplified by Douglas-Peucker. Islands inside (clutter) are not holes of
//! the region: the floor plan's region is the room's outline.

use crate::flood::flood_fill_4;
use crate::geometry::Se2;
use nalgebra::Point2;
use std::collections::HashMap;

/// Parameters of [`OccupancyGrid`].
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyParams {
    /// Cell side (m).
    pub resolution: f64,
    /// Log-odds added to a cell a return ends in.
    pub hit: f32,
    /// Log-odds added to a cell a beam crosses (negative).
    pub miss: f32,
    /// Log-odds are clamped to +-this, so the map can change its mind.
    pub clamp: f32,
    /// Cells below this log-odds are free.
    pub free_threshold: f32,
    /// Cells above this log-odds are occupied.
    pub occupied_threshold: f32,
}

impl Default for OccupancyParams {
    fn default() -> Self {
        Self {
            resolution: 0.05,
            hit: 0.85,
            miss: -0.4,
            clamp: 3.5,
            free_threshold: -0.3,
            occupied_threshold: 0.5,
        }
    }
}

/// What the grid believes about a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    /// Never observed (or observed inconsistently).
    Unknown,
    /// Crossed by beams.
    Free,
    /// Returns end here.
    Occupied,
}

/// Parameters of [`OccupancyGrid::floor_region`].
#[derive(Debug, Clone, PartialEq)]
pub struct RegionParams {
    /// Gaps between beams up to this many cells are closed.
    pub close_cells: usize,
    /// Douglas-Peucker tolerance of the outline (m).
    pub simplify_tolerance: f64,
}

impl Default for RegionParams {
    fn default() -> Self {
        Self {
            close_cells: 2,
            simplify_tolerance: 0.08,
        }
    }
}

/// A log-odds occupancy grid in the map frame that grows as needed.
#[derive(Debug, Clone)]
pub struct OccupancyGrid {
    params: OccupancyParams,
    /// Map coordinates of the corner of cell (0, 0).
    origin: Point2<f64>,
    nx: usize,
    ny: usize,
    logodds: Vec<f32>,
}

impl OccupancyGrid {
    /// An empty grid.
    pub fn new(params: OccupancyParams) -> Self {
        Self {
            params,
            origin: Point2::origin(),
            nx: 0,
            ny: 0,
            logodds: Vec::new(),
        }
    }

    /// Cell side (m).
    pub fn resolution(&self) -> f64 {
        self.params.resolution
    }

    /// Map coordinates of the corner of cell (0, 0).
    pub fn origin(&self) -> Point2<f64> {
        self.origin
    }

    /// Cells along x and y.
    pub fn dims(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    /// Log-odds of every cell, row-major (`iy * nx + ix`).
    pub fn logodds(&self) -> &[f32] {
        &self.logodds
    }

    fn cell_of(&self, p: Point2<f64>) -> (i64, i64) {
        (
            ((p.x - self.origin.x) / self.params.resolution).floor() as i64,
            ((p.y - self.origin.y) / self.params.resolution).floor() as i64,
        )
    }

    /// State of cell (ix, iy).
    pub fn cell_state(&self, ix: i64, iy: i64) -> CellState {
        if ix < 0 || iy < 0 || ix >= self.nx as i64 || iy >= self.ny as i64 {
            return CellState::Unknown;
        }
        let l = self.logodds[iy as usize * self.nx + ix as usize];
        if l >= self.params.occupied_threshold {
            CellState::Occupied
        } else if l <= self.params.free_threshold {
            CellState::Free
        } else {
            CellState::Unknown
        }
    }

    /// State of the cell containing a map point.
    pub fn state(&self, p: Point2<f64>) -> CellState {
        let (x, y) = self.cell_of(p);
        self.cell_state(x, y)
    }

    /// Grows the grid (keeping its contents) to contain the box, plus a margin.
    fn ensure(&mut self, lo: Point2<f64>, hi: Point2<f64>) {
        let r = self.params.resolution;
        let inside = self.nx > 0 && {
            let (a, b) = (self.cell_of(lo), self.cell_of(hi));
            a.0 >= 0 && a.1 >= 0 && b.0 < self.nx as i64 && b.1 < self.ny as i64
        };
        if inside {
            return;
        }
        let margin = 2.0;
        let (mut nlo, mut nhi) = (
            Point2::new(lo.x - margin, lo.y - margin),
            Point2::new(hi.x + margin, hi.y + margin),
        );
        if self.nx > 0 {
            nlo.x = nlo.x.min(self.origin.x);
            nlo.y = nlo.y.min(self.origin.y);
            nhi.x = nhi.x.max(self.origin.x + self.nx as f64 * r);
            nhi.y = nhi.y.max(self.origin.y + self.ny as f64 * r);
            // Keep cell boundaries aligned with the old grid.
            nlo.x = self.origin.x - ((self.origin.x - nlo.x) / r).ceil() * r;
            nlo.y = self.origin.y - ((self.origin.y - nlo.y) / r).ceil() * r;
        }
        let nx = ((nhi.x - nlo.x) / r).ceil() as usize + 1;
        let ny = ((nhi.y - nlo.y) / r).ceil() as usize + 1;
        let mut grid = vec![0f32; nx * ny];
        if self.nx > 0 {
            let ox = ((self.origin.x - nlo.x) / r).round() as usize;
            let oy = ((self.origin.y - nlo.y) / r).round() as usize;
            for y in 0..self.ny {
                let src = &self.logodds[y * self.nx..(y + 1) * self.nx];
                let d = (y + oy) * nx + ox;
                grid[d..d + self.nx].copy_from_slice(src);
            }
        }
        self.origin = nlo;
        self.nx = nx;
        self.ny = ny;
        self.logodds = grid;
    }

    /// Adds one scan (`points` in the LiDAR frame) taken at `pose` (map frame).
    pub fn integrate(&mut self, pose: &Se2, points: &[Point2<f64>]) {
        let o = Point2::new(pose.x, pose.y);
        let world: Vec<Point2<f64>> = points
            .iter()
            .filter(|p| p.x.is_finite() && p.y.is_finite())
            .map(|p| pose.apply(*p))
            .collect();
        let (mut lo, mut hi) = (o, o);
        for p in &world {
            lo.x = lo.x.min(p.x);
            lo.y = lo.y.min(p.y);
            hi.x = hi.x.max(p.x);
            hi.y = hi.y.max(p.y);
        }
        self.ensure(lo, hi);
        let (hit, miss, clamp) = (self.params.hit, self.params.miss, self.params.clamp);
        let nx = self.nx;
        let r = self.params.resolution;
        let start = self.cell_of(o);
        for p in &world {
            let end = self.cell_of(*p);
            // Amanatides-Woo traversal from the sensor's cell to the end cell.
            let (mut x, mut y) = start;
            let d = p - o;
            let step_x = if d.x > 0.0 { 1 } else { -1 };
            let step_y = if d.y > 0.0 { 1 } else { -1 };
            let fx = (o.x - self.origin.x) / r - x as f64;
            let fy = (o.y - self.origin.y) / r - y as f64;
            let inv_x = if d.x != 0.0 {
                r / d.x.abs()
            } else {
                f64::INFINITY
            };
            let inv_y = if d.y != 0.0 {
                r / d.y.abs()
            } else {
                f64::INFINITY
            };
            let mut t_x = if d.x > 0.0 {
                (1.0 - fx) * inv_x
            } else {
                fx * inv_x
            };
            let mut t_y = if d.y > 0.0 {
                (1.0 - fy) * inv_y
            } else {
                fy * inv_y
            };
            let max_steps = (end.0 - x).unsigned_abs() + (end.1 - y).unsigned_abs();
            for _ in 0..max_steps {
                if (x, y) == end {
                    break;
                }
                let c = &mut self.logodds[y as usize * nx + x as usize];
                *c = (*c + miss).max(-clamp);
                if t_x < t_y {
                    x += step_x;
                    t_x += inv_x;
                } else {
                    y += step_y;
                    t_y += inv_y;
                }
            }
            let c = &mut self.logodds[end.1 as usize * nx + end.0 as usize];
            *c = (*c + hit).min(clamp);
        }
    }

    /// The closed floor region (counter-clockwise polygon, map frame, first
    /// vertex not repeated) of the free space connected to `seed`, or `None`
    /// when the seed is not in observed free space.
    pub fn floor_region(
        &self,
        seed: Point2<f64>,
        params: &RegionParams,
    ) -> Option<Vec<Point2<f64>>> {
        let (nx, ny) = (self.nx, self.ny);
        if nx == 0 {
            return None;
        }
        let occupied: Vec<bool> = self
            .logodds
            .iter()
            .map(|l| *l >= self.params.occupied_threshold)
            .collect();
        let mut free: Vec<bool> = self
            .logodds
            .iter()
            .map(|l| *l <= self.params.free_threshold)
            .collect();
        // Closing (dilate then erode) fills the gaps between diverging beams.
        let k = params.close_cells as i64;
        if k > 0 {
            let dil = morph(&free, nx, ny, k, true);
            free = morph(&dil, nx, ny, k, false);
            for (f, o) in free.iter_mut().zip(&occupied) {
                *f &= !*o;
            }
        }
        let (sx, sy) = self.cell_of(seed);
        // The seed may sit on the robot's own unobserved cell: take the
        // nearest free cell within a few cells.
        let seed_cell = (0..=4i64).find_map(|r| {
            (-r..=r)
                .flat_map(move |dy| (-r..=r).map(move |dx| (sx + dx, sy + dy)))
                .find(|&(x, y)| {
                    x >= 0
                        && y >= 0
                        && x < nx as i64
                        && y < ny as i64
                        && free[y as usize * nx + x as usize]
                })
        })?;
        let mut comp = vec![false; nx * ny];
        let s = seed_cell.1 as usize * nx + seed_cell.0 as usize;
        flood_fill_4(nx, ny, s, |i| {
            let take = free[i] && !comp[i];
            comp[i] |= take;
            take
        });
        let outline = outer_boundary(&comp, nx, ny)?;
        let r = self.params.resolution;
        let pts: Vec<Point2<f64>> = outline
            .iter()
            .map(|&(x, y)| Point2::new(self.origin.x + x as f64 * r, self.origin.y + y as f64 * r))
            .collect();
        Some(simplify_closed(&pts, params.simplify_tolerance))
    }
}

fn morph(m: &[bool], nx: usize, ny: usize, k: i64, dilate: bool) -> Vec<bool> {
    // Separable square structuring element: rows then columns.
    let pass = |src: &[bool], horizontal: bool| -> Vec<bool> {
        let mut out = vec![false; nx * ny];
        for y in 0..ny {
            for x in 0..nx {
                let mut acc = !dilate;
                for d in -k..=k {
                    let (xx, yy) = if horizontal {
                        (x as i64 + d, y as i64)
                    } else {
                        (x as i64, y as i64 + d)
                    };
                    let v = xx >= 0
                        && yy >= 0
                        && xx < nx as i64
                        && yy < ny as i64
                        && src[yy as usize * nx + xx as usize];
                    if dilate {
                        acc |= v;
                    } else {
                        acc &= v;
                    }
                }
                out[y * nx + x] = acc;
            }
        }
        out
    };
    let h = pass(m, true);
    pass(&h, false)
}

/// The outer boundary of a 4-connected cell set as grid-corner vertices,
/// counter-clockwise.
fn outer_boundary(comp: &[bool], nx: usize, ny: usize) -> Option<Vec<(i64, i64)>> {
    let inside = |x: i64, y: i64| {
        x >= 0 && y >= 0 && x < nx as i64 && y < ny as i64 && comp[y as usize * nx + x as usize]
    };
    // Directed edges with the set on the left, keyed by start vertex.
    let mut edges: HashMap<(i64, i64), Vec<(i64, i64)>> = HashMap::new();
    for y in 0..ny as i64 {
        for x in 0..nx as i64 {
            if !inside(x, y) {
                continue;
            }
            if !inside(x, y - 1) {
                edges.entry((x, y)).or_default().push((x + 1, y));
            }
            if !inside(x + 1, y) {
                edges.entry((x + 1, y)).or_default().push((x + 1, y + 1));
            }
            if !inside(x, y + 1) {
                edges.entry((x + 1, y + 1)).or_default().push((x, y + 1));
            }
            if !inside(x - 1, y) {
                edges.entry((x, y + 1)).or_default().push((x, y));
            }
        }
    }
    let mut best: Option<(f64, Vec<(i64, i64)>)> = None;
    let mut starts: Vec<(i64, i64)> = edges.keys().copied().collect();
    starts.sort();
    for s in starts {
        while let Some(first) = edges.get_mut(&s).and_then(|v| v.pop()) {
            let mut lp = vec![s];
            let (mut prev, mut cur) = (s, first);
            while cur != s {
                lp.push(cur);
                let din = (cur.0 - prev.0, cur.1 - prev.1);
                let Some(outs) = edges.get_mut(&cur) else {
                    break;
                };
                if outs.is_empty() {
                    break;
                }
                // At a saddle vertex turn left: keep hugging the same cell,
                // so diagonal cells (not 4-connected) stay apart.
                let pick = if outs.len() > 1 {
                    let left = (-din.1, din.0);
                    outs.iter()
                        .position(|o| (o.0 - cur.0, o.1 - cur.1) == left)
                        .unwrap_or(0)
                } else {
                    0
                };
                let next = outs.swap_remove(pick);
                prev = cur;
                cur = next;
            }
            let area = polygon_area_i(&lp);
            if best.as_ref().is_none_or(|b| area > b.0) {
                best = Some((area, lp));
            }
        }
    }
    best.filter(|b| b.0 > 0.0).map(|b| b.1)
}

fn polygon_area_i(p: &[(i64, i64)]) -> f64 {
    let n = p.len();
    (0..n)
        .map(|i| (p[i].0 * p[(i + 1) % n].1 - p[(i + 1) % n].0 * p[i].1) as f64)
        .sum::<f64>()
        * 0.5
}

/// Signed area of a polygon (positive when counter-clockwise), m^2.
pub fn polygon_area(p: &[Point2<f64>]) -> f64 {
    let n = p.len();
    (0..n)
        .map(|i| p[i].x * p[(i + 1) % n].y - p[(i + 1) % n].x * p[i].y)
        .sum::<f64>()
        * 0.5
}

fn point_line_distance(p: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> f64 {
    let d = b - a;
    let l = d.norm();
    if l == 0.0 {
        (p - a).norm()
    } else {
        (d.x * (p.y - a.y) - d.y * (p.x - a.x)).abs() / l
    }
}

fn douglas_peucker(p: &[Point2<f64>], tol: f64, out: &mut Vec<Point2<f64>>) {
    // Appends the simplified polyline without its last point.
    if p.len() < 3 {
        out.push(p[0]);
        return;
    }
    let (a, b) = (p[0], p[p.len() - 1]);
    let (mut dmax, mut k) = (0.0, 0);
    for (i, q) in p.iter().enumerate().take(p.len() - 1).skip(1) {
        let d = point_line_distance(q, &a, &b);
        if d > dmax {
            dmax = d;
            k = i;
        }
    }
    if dmax > tol {
        douglas_peucker(&p[..=k], tol, out);
        douglas_peucker(&p[k..], tol, out);
    } else {
        out.push(a);
    }
}

/// Douglas-Peucker on a closed polygon, split at its two mutually farthest
/// vertices (stable anchors).
pub fn simplify_closed(p: &[Point2<f64>], tol: f64) -> Vec<Point2<f64>> {
    if p.len() < 4 {
        return p.to_vec();
    }
    let a = 0;
    let b = (0..p.len())
        .max_by(|&i, &j| (p[i] - p[a]).norm().total_cmp(&(p[j] - p[a]).norm()))
        .unwrap_or(0);
    let mut ring: Vec<Point2<f64>> = p[b..].to_vec();
    ring.extend_from_slice(&p[..=b]);
    let split = p.len() - b;
    let mut out = Vec::new();
    douglas_peucker(&ring[..=split], tol, &mut out);
    douglas_peucker(&ring[split..], tol, &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_room_region_is_the_room() {
        // A 4 x 3 m room seen from two poses; walls at x = 0, 4 and y = 0, 3.
        let mut g = OccupancyGrid::new(OccupancyParams::default());
        for pose in [Se2::new(1.0, 1.0, 0.0), Se2::new(3.0, 2.0, 0.5)] {
            let pts: Vec<Point2<f64>> = (0..2000)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 2000.0;
                    let (s, c) = (pose.theta + a).sin_cos();
                    let tx = if c > 0.0 {
                        (4.0 - pose.x) / c
                    } else {
                        -pose.x / c
                    };
                    let ty = if s > 0.0 {
                        (3.0 - pose.y) / s
                    } else {
                        -pose.y / s
                    };
                    let r = tx.min(ty);
                    Point2::new(r * a.cos(), r * a.sin())
                })
                .collect();
            g.integrate(&pose, &pts);
        }
        assert_eq!(g.state(Point2::new(2.0, 1.5)), CellState::Free);
        assert_eq!(g.state(Point2::new(4.01, 1.5)), CellState::Occupied);
        assert_eq!(g.state(Point2::new(6.0, 1.5)), CellState::Unknown);
        let region = g
            .floor_region(Point2::new(1.0, 1.0), &RegionParams::default())
            .expect("region");
        let area = polygon_area(&region);
        assert!(
            (area - 12.0).abs() < 0.8,
            "area {area}, {} vertices",
            region.len()
        );
        assert!(region.len() <= 8, "{region:?}");
    }
}
