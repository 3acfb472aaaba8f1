//! A uniform-grid spatial index for 2D points: nearest-neighbour and radius
//! queries in (near) constant time for scan-sized clouds.
//!
//! Why a grid and not a k-d tree: LiDAR points lie on walls at roughly known
//! density, so a grid with cells of the correspondence scale gives a handful of
//! candidates per query with no tree descent, and building it is one counting
//! sort. Points are stored sorted by cell, so the cells touched by a query are
//! contiguous in memory.

use nalgebra::Point2;

/// Upper bound on the number of cells; the cell size grows to respect it when
/// the cloud is very large compared with the requested cell.
const MAX_CELLS: usize = 1 << 22;

/// A grid index over a fixed set of points.
#[derive(Debug, Clone)]
pub struct PointGrid {
    origin: Point2<f64>,
    cell: f64,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// `cell_start[c]..cell_start[c + 1]` are the points of cell `c`.
    cell_start: Vec<u32>,
    points: Vec<Point2<f64>>,
    original: Vec<u32>,
}

impl PointGrid {
    /// Indexes `points` (non-finite points are dropped) with square cells of
    /// side `cell` metres (clamped to at least 1 mm).
    pub fn new(points: &[Point2<f64>], cell: f64) -> Self {
        let finite: Vec<(u32, Point2<f64>)> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.x.is_finite() && p.y.is_finite())
            .map(|(i, p)| (i as u32, *p))
            .collect();
        let mut lo = Point2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (_, p) in &finite {
            lo.x = lo.x.min(p.x);
            lo.y = lo.y.min(p.y);
            hi.x = hi.x.max(p.x);
            hi.y = hi.y.max(p.y);
        }
        if finite.is_empty() {
            lo = Point2::origin();
            hi = Point2::origin();
        }
        let mut cell = cell.max(1e-3);
        let (mut nx, mut ny);
        loop {
            nx = ((hi.x - lo.x) / cell).floor() as usize + 1;
            ny = ((hi.y - lo.y) / cell).floor() as usize + 1;
            if nx.saturating_mul(ny) <= MAX_CELLS {
                break;
            }
            cell *= 2.0;
        }
        let inv_cell = 1.0 / cell;
        let cell_of = |p: &Point2<f64>| -> usize {
            let cx = (((p.x - lo.x) * inv_cell) as usize).min(nx - 1);
            let cy = (((p.y - lo.y) * inv_cell) as usize).min(ny - 1);
            cy * nx + cx
        };
        let mut counts = vec![0u32; nx * ny + 1];
        for (_, p) in &finite {
            counts[cell_of(p) + 1] += 1;
        }
        for c in 1..counts.len() {
            counts[c] += counts[c - 1];
        }
        let cell_start = counts.clone();
        let mut fill = counts;
        let mut sorted = vec![Point2::origin(); finite.len()];
        let mut original = vec![0u32; finite.len()];
        for (i, p) in &finite {
            let c = cell_of(p);
            let k = fill[c] as usize;
            fill[c] += 1;
            sorted[k] = *p;
            original[k] = *i;
        }
        Self {
            origin: lo,
            cell,
            inv_cell,
            nx,
            ny,
            cell_start,
            points: sorted,
            original,
        }
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when no point is indexed.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The indexed points in grid order (the order every returned index uses).
    pub fn points(&self) -> &[Point2<f64>] {
        &self.points
    }

    /// Index in the caller's input slice of the point at grid index `k`.
    pub fn original_index(&self, k: usize) -> usize {
        self.original[k] as usize
    }

    /// The cell side actually used, in metres.
    pub fn cell_size(&self) -> f64 {
        self.cell
    }

    /// Number of cells (`nx * ny`).
    pub fn cell_count(&self) -> usize {
        self.nx * self.ny
    }

    /// Calls `f(grid_index, point)` for every point in the square block of
    /// cells within `reach` cells of cell `c` (Chebyshev distance).
    pub fn for_each_in_block(
        &self,
        c: usize,
        reach: usize,
        mut f: impl FnMut(usize, &Point2<f64>),
    ) {
        let (cx, cy) = (c % self.nx, c / self.nx);
        for iy in cy.saturating_sub(reach)..=(cy + reach).min(self.ny - 1) {
            for ix in cx.saturating_sub(reach)..=(cx + reach).min(self.nx - 1) {
                for i in self.cell_range(iy * self.nx + ix) {
                    f(i, &self.points[i]);
                }
            }
        }
    }

    /// Grid indices of the points of cell `c`.
    pub fn cell_range(&self, c: usize) -> std::ops::Range<usize> {
        self.cell_start[c] as usize..self.cell_start[c + 1] as usize
    }

    /// The nearest indexed point within `max_dist` of `q`: its grid index and
    /// squared distance.
    pub fn nearest(&self, q: Point2<f64>, max_dist: f64) -> Option<(usize, f64)> {
        if self.points.is_empty() || !(q.x.is_finite() && q.y.is_finite()) {
            return None;
        }
        let u = (q.x - self.origin.x) * self.inv_cell;
        let v = (q.y - self.origin.y) * self.inv_cell;
        if max_dist <= self.cell {
            return self.nearest_in_quadrant(q, u, v, max_dist);
        }
        let kmax = (max_dist * self.inv_cell).ceil() as i64 + 1;
        let cu = u.floor() as i64;
        let cv = v.floor() as i64;
        // Queries far outside the grid: nothing can be within reach.
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        if cu < -kmax || cv < -kmax || cu >= nx + kmax || cv >= ny + kmax {
            return None;
        }
        let fu = u - cu as f64;
        let fv = v - cv as f64;
        let edge = fu.min(1.0 - fu).min(fv).min(1.0 - fv) * self.cell;
        let mut best_d2 = max_dist * max_dist;
        let mut best = None;
        // Rings 0 and 1 (the 3 x 3 block) row by row: each row's cells are
        // contiguous in `points`.
        let xa = (cu - 1).max(0);
        let xb = (cu + 1).min(nx - 1);
        if xa <= xb {
            for iy in (cv - 1).max(0)..=(cv + 1).min(ny - 1) {
                let row = iy as usize * self.nx;
                let from = self.cell_start[row + xa as usize] as usize;
                let to = self.cell_start[row + xb as usize + 1] as usize;
                for (i, p) in self.points[from..to].iter().enumerate() {
                    let (dx, dy) = (p.x - q.x, p.y - q.y);
                    let d2 = dx * dx + dy * dy;
                    if d2 < best_d2 {
                        best_d2 = d2;
                        best = Some(from + i);
                    }
                }
            }
        }
        for k in 1..=kmax {
            // Every point of ring k + 1 is at least this far from q.
            let reach = edge + k as f64 * self.cell;
            if reach * reach >= best_d2 {
                break;
            }
            let k = k + 1;
            let visit = |ix: i64, iy: i64, best_d2: &mut f64, best: &mut Option<usize>| {
                if ix < 0 || iy < 0 || ix >= nx || iy >= ny {
                    return;
                }
                let c = iy as usize * self.nx + ix as usize;
                for i in self.cell_range(c) {
                    let d2 = (self.points[i] - q).norm_squared();
                    if d2 < *best_d2 {
                        *best_d2 = d2;
                        *best = Some(i);
                    }
                }
            };
            for ix in (cu - k)..=(cu + k) {
                visit(ix, cv - k, &mut best_d2, &mut best);
                visit(ix, cv + k, &mut best_d2, &mut best);
            }
            for iy in (cv - k + 1)..=(cv + k - 1) {
                visit(cu - k, iy, &mut best_d2, &mut best);
                visit(cu + k, iy, &mut best_d2, &mut best);
            }
        }
        best.map(|i| (i, best_d2))
    }

    /// Fast path for `max_dist <= cell`: every point within reach lies in the
    /// 2 x 2 block of cells on the side of the cell that `q` is nearest to.
    #[inline]
    fn nearest_in_quadrant(
        &self,
        q: Point2<f64>,
        u: f64,
        v: f64,
        max_dist: f64,
    ) -> Option<(usize, f64)> {
        let x0 = (u - 0.5).floor();
        let y0 = (v - 0.5).floor();
        if x0 < -1.0 || y0 < -1.0 || x0 >= self.nx as f64 || y0 >= self.ny as f64 {
            return None;
        }
        let (x0, y0) = (x0 as i64, y0 as i64);
        let mut best_d2 = max_dist * max_dist;
        let mut best = None;
        for iy in y0.max(0)..=(y0 + 1).min(self.ny as i64 - 1) {
            let row = iy as usize * self.nx;
            let xa = x0.max(0) as usize;
            let xb = ((x0 + 1).min(self.nx as i64 - 1)) as usize;
            if xa > xb {
                continue;
            }
            // The cells of one row are contiguous in `points`.
            let from = self.cell_start[row + xa] as usize;
            let to = self.cell_start[row + xb + 1] as usize;
            for (i, p) in self.points[from..to].iter().enumerate() {
                let dx = p.x - q.x;
                let dy = p.y - q.y;
                let d2 = dx * dx + dy * dy;
                if d2 < best_d2 {
                    best_d2 = d2;
                    best = Some(from + i);
                }
            }
        }
        best.map(|i| (i, best_d2))
    }

    /// Calls `f(grid_index, point)` for every indexed point within `radius`
    /// of `q`.
    pub fn for_each_within(
        &self,
        q: Point2<f64>,
        radius: f64,
        mut f: impl FnMut(usize, &Point2<f64>),
    ) {
        if self.points.is_empty() || !(q.x.is_finite() && q.y.is_finite()) {
            return;
        }
        let r2 = radius * radius;
        let x0 = ((q.x - radius - self.origin.x) * self.inv_cell)
            .floor()
            .max(0.0) as usize;
        let y0 = ((q.y - radius - self.origin.y) * self.inv_cell)
            .floor()
            .max(0.0) as usize;
        let x1f = ((q.x + radius - self.origin.x) * self.inv_cell).floor();
        let y1f = ((q.y + radius - self.origin.y) * self.inv_cell).floor();
        if x1f < 0.0 || y1f < 0.0 {
            return;
        }
        let x1 = (x1f as usize).min(self.nx - 1);
        let y1 = (y1f as usize).min(self.ny - 1);
        for iy in y0..=y1 {
            for ix in x0..=x1 {
                for i in self.cell_range(iy * self.nx + ix) {
                    if (self.points[i] - q).norm_squared() <= r2 {
                        f(i, &self.points[i]);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn nearest_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let pts: Vec<Point2<f64>> = (0..500)
            .map(|_| Point2::new(rng.random_range(-5.0..5.0), rng.random_range(-3.0..3.0)))
            .collect();
        let grid = PointGrid::new(&pts, 0.2);
        for _ in 0..500 {
            let q = Point2::new(rng.random_range(-6.0..6.0), rng.random_range(-4.0..4.0));
            let max = rng.random_range(0.05..1.5);
            let brute = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (p - q).norm_squared()))
                .filter(|(_, d)| *d < max * max)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let got = grid
                .nearest(q, max)
                .map(|(k, d)| (grid.original_index(k), d));
            match (brute, got) {
                (None, None) => {}
                (Some((i, d)), Some((j, e))) => {
                    assert!((d - e).abs() < 1e-12, "{i} {j} {d} {e}");
                }
                other => panic!("mismatch {other:?} for {q} within {max}"),
            }
        }
    }

    #[test]
    fn radius_query_is_complete() {
        let pts: Vec<Point2<f64>> = (0..100)
            .map(|i| Point2::new(i as f64 * 0.05, 0.0))
            .collect();
        let grid = PointGrid::new(&pts, 0.1);
        let mut n = 0;
        grid.for_each_within(Point2::new(1.0, 0.0), 0.101, |_, _| n += 1);
        assert_eq!(n, 5);
        let mut m = 0;
        grid.for_each_within(Point2::new(-10.0, 0.0), 0.5, |_, _| m += 1);
        assert_eq!(m, 0);
    }
}
