//! Correlative scan matching over a wide window: a global fallback for when
//! ICP's local basin does not contain the answer (a motion prior that is far
//! off, a jump between scans, a turn in place faster than expected).
//!
//! The target is rasterised into a hit grid; every rotation of a subsampled
//! source is scored at every translation of the window by the grid values its
//! points land on. A coarse grid that stores, per cell, the maximum of the fine
//! cells it covers gives an upper bound of the fine score for a whole block of
//! translations, so only the best coarse candidates are searched finely
//! (branch and bound with one level, as in Olson's real-time correlative scan
//! matching). The result seeds ICP, which does the precise part.

use crate::geometry::Se2;
use nalgebra::Point2;

/// Extent and resolution of the search.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchWindow {
    /// Half width of the translation window around the centre (m).
    pub half_xy: f64,
    /// Half width of the rotation window (rad).
    pub half_theta: f64,
    /// Fine raster resolution (m).
    pub resolution: f64,
    /// Coarse cells are this many fine cells wide.
    pub coarse_factor: usize,
    /// Coarse candidates searched finely.
    pub candidates: usize,
    /// Source points used (evenly subsampled).
    pub max_points: usize,
}

impl Default for SearchWindow {
    fn default() -> Self {
        Self {
            half_xy: 1.0,
            half_theta: 0.4,
            resolution: 0.05,
            coarse_factor: 4,
            candidates: 12,
            max_points: 250,
        }
    }
}

/// Best pose found and its score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchResult {
    /// `T` with `x_target = T x_source` (same convention as ICP).
    pub pose: Se2,
    /// Mean hit value of the source points, in [0, 1] (1: every point on a
    /// target cell).
    pub score: f64,
}

/// A rasterised target for [`search`].
#[derive(Debug, Clone)]
pub struct MatchRaster {
    origin: Point2<f64>,
    res: f64,
    nx: usize,
    ny: usize,
    fine: Vec<u8>,
    coarse: Vec<u8>,
    factor: usize,
}

impl MatchRaster {
    /// Rasterises `target` with cells of `window.resolution`: 2 on cells with
    /// a point, 1 on their 8 neighbours (tolerance of one cell), 0 elsewhere.
    pub fn new(target: &[Point2<f64>], window: &SearchWindow) -> Option<Self> {
        let res = window.resolution.max(1e-3);
        let f = window.coarse_factor.max(1);
        let finite: Vec<&Point2<f64>> = target
            .iter()
            .filter(|p| p.x.is_finite() && p.y.is_finite())
            .collect();
        if finite.is_empty() {
            return None;
        }
        let (mut lx, mut ly, mut hx, mut hy) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in &finite {
            lx = lx.min(p.x);
            ly = ly.min(p.y);
            hx = hx.max(p.x);
            hy = hy.max(p.y);
        }
        let margin = 2.0 * res;
        let origin = Point2::new(lx - margin, ly - margin);
        let nx = ((hx - lx + 2.0 * margin) / res).ceil() as usize + 1;
        let ny = ((hy - ly + 2.0 * margin) / res).ceil() as usize + 1;
        if nx.saturating_mul(ny) > 1 << 24 {
            return None;
        }
        let mut fine = vec![0u8; nx * ny];
        for p in &finite {
            let cx = ((p.x - origin.x) / res) as usize;
            let cy = ((p.y - origin.y) / res) as usize;
            for dy in 0..3 {
                for dx in 0..3 {
                    let (x, y) = (cx + dx - 1, cy + dy - 1);
                    let v = if dx == 1 && dy == 1 { 2 } else { 1 };
                    let c = &mut fine[y * nx + x];
                    *c = (*c).max(v);
                }
            }
        }
        // coarse[x, y] = max fine over [x, x + f) x [y, y + f).
        let mut rows = vec![0u8; nx * ny];
        for y in 0..ny {
            for x in 0..nx {
                let mut m = 0;
                for k in x..(x + f).min(nx) {
                    m = m.max(fine[y * nx + k]);
                }
                rows[y * nx + x] = m;
            }
        }
        let mut coarse = vec![0u8; nx * ny];
        for y in 0..ny {
            for x in 0..nx {
                let mut m = 0;
                for k in y..(y + f).min(ny) {
                    m = m.max(rows[k * nx + x]);
                }
                coarse[y * nx + x] = m;
            }
        }
        Some(Self {
            origin,
            res,
            nx,
            ny,
            fine,
            coarse,
            factor: f,
        })
    }

    #[inline]
    fn at(grid: &[u8], nx: usize, ny: usize, x: i64, y: i64) -> u32 {
        if x < 0 || y < 0 || x >= nx as i64 || y >= ny as i64 {
            0
        } else {
            grid[y as usize * nx + x as usize] as u32
        }
    }
}

/// Searches the window around `center` for the pose that puts the most
/// `source` points on `raster`'s target.
pub fn search(
    source: &[Point2<f64>],
    raster: &MatchRaster,
    center: &Se2,
    window: &SearchWindow,
) -> Option<SearchResult> {
    if source.is_empty() {
        return None;
    }
    let stride = source.len().div_ceil(window.max_points.max(1));
    let pts: Vec<Point2<f64>> = source.iter().step_by(stride.max(1)).copied().collect();
    let mut ranges: Vec<f64> = pts.iter().map(|p| p.coords.norm()).collect();
    ranges.sort_by(|a, b| a.total_cmp(b));
    let r_far = ranges[(ranges.len() * 9) / 10].max(raster.res);
    // A rotation step that moves the far points by one fine cell.
    let dtheta = raster.res / r_far;
    let n_theta = (window.half_theta / dtheta).ceil() as i64;
    let f = raster.factor as i64;
    let n_xy = (window.half_xy / raster.res).ceil() as i64;
    let n_coarse = n_xy.div_euclid(f) + 1;
    let max_score = 2 * pts.len() as u32;
    let mut candidates: Vec<(u32, i64, i64, i64)> = Vec::new();
    let mut cells: Vec<(i64, i64)> = Vec::with_capacity(pts.len());
    let project = |theta: f64, cells: &mut Vec<(i64, i64)>| {
        let (s, c) = theta.sin_cos();
        cells.clear();
        for p in &pts {
            let x = c * p.x - s * p.y + center.x - raster.origin.x;
            let y = s * p.x + c * p.y + center.y - raster.origin.y;
            cells.push((
                (x / raster.res).floor() as i64,
                (y / raster.res).floor() as i64,
            ));
        }
    };
    for it in -n_theta..=n_theta {
        project(center.theta + it as f64 * dtheta, &mut cells);
        for oy in -n_coarse..n_coarse {
            for ox in -n_coarse..n_coarse {
                let (bx, by) = (ox * f, oy * f);
                let score: u32 = cells
                    .iter()
                    .map(|&(x, y)| {
                        MatchRaster::at(&raster.coarse, raster.nx, raster.ny, x + bx, y + by)
                    })
                    .sum();
                candidates.push((score, it, bx, by));
            }
        }
    }
    let keep = window.candidates.max(1).min(candidates.len());
    candidates.select_nth_unstable_by(keep - 1, |a, b| b.0.cmp(&a.0));
    candidates.truncate(keep);
    candidates.sort_by_key(|c| std::cmp::Reverse(c.0));
    let mut best: Option<(u32, i64, i64, i64)> = None;
    for &(bound, it, bx, by) in &candidates {
        if best.is_some_and(|b| b.0 >= bound) {
            break; // the coarse score bounds every fine score of its block
        }
        project(center.theta + it as f64 * dtheta, &mut cells);
        for dy in 0..f {
            for dx in 0..f {
                let score: u32 = cells
                    .iter()
                    .map(|&(x, y)| {
                        MatchRaster::at(
                            &raster.fine,
                            raster.nx,
                            raster.ny,
                            x + bx + dx,
                            y + by + dy,
                        )
                    })
                    .sum();
                if best.is_none_or(|b| score > b.0) {
                    best = Some((score, it, bx + dx, by + dy));
                }
            }
        }
    }
    best.map(|(score, it, x, y)| SearchResult {
        pose: Se2::new(
            center.x + x as f64 * raster.res,
            center.y + y as f64 * raster.res,
            center.theta + it as f64 * dtheta,
        ),
        score: score as f64 / max_score as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_a_large_offset() {
        // An L-shaped room corner with a side wall, seen from two poses 1.2 m apart.
        let mut target = Vec::new();
        for i in 0..300 {
            let s = i as f64 * 0.02;
            target.push(Point2::new(s - 1.0, -1.5));
            target.push(Point2::new(-1.0, s - 1.5));
            target.push(Point2::new(s - 1.0, 2.0 + 0.3 * (s > 3.0) as i32 as f64));
        }
        let truth = Se2::new(0.9, -0.4, 0.2);
        let source: Vec<Point2<f64>> = target.iter().map(|p| truth.inverse().apply(*p)).collect();
        let w = SearchWindow {
            half_xy: 1.5,
            ..SearchWindow::default()
        };
        let raster = MatchRaster::new(&target, &w).expect("raster");
        let r = search(&source, &raster, &Se2::identity(), &w).expect("found");
        assert!(
            (r.pose.x - truth.x).abs() < 0.08 && (r.pose.y - truth.y).abs() < 0.08,
            "{:?}",
            r
        );
        assert!((r.pose.theta - truth.theta).abs() < 0.03, "{:?}", r);
        assert!(r.score > 0.8, "{:?}", r);
    }
}
