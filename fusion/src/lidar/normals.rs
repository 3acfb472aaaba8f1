//! Surface normals of a 2D point cloud from the principal axes of each point's
//! neighbourhood: the normal is the eigenvector of the smallest eigenvalue of
//! the neighbourhood covariance. Point-to-line ICP needs the target's normals;
//! the eigenvalue ratio tells a wall (one dominant axis) from clutter or a
//! corner (two), which ICP uses to ignore targets that are not on a line.

use super::grid::PointGrid;
use nalgebra::{Point2, Vector2};

/// The local line through a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalLine {
    /// Unit normal (sign arbitrary).
    pub normal: Vector2<f64>,
    /// Smallest over largest eigenvalue of the neighbourhood covariance:
    /// 0 for points on a perfect line, 1 for an isotropic blob.
    pub flatness: f64,
    /// Neighbours used (the point itself included).
    pub neighbours: usize,
    /// Centroid of the neighbourhood: the fitted line is the set of `x` with
    /// `normal . (x - centroid) = 0`.
    pub centroid: Point2<f64>,
}

/// Eigen-analysis of a symmetric 2x2 matrix `[[a, b], [b, c]]`: returns
/// (smallest eigenvalue, largest eigenvalue, unit eigenvector of the smallest).
pub fn symmetric_eigen2(a: f64, b: f64, c: f64) -> (f64, f64, Vector2<f64>) {
    let m = 0.5 * (a + c);
    let d = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    // Major axis angle; the minor axis (normal) is perpendicular to it.
    let major = 0.5 * (2.0 * b).atan2(a - c);
    let (s, co) = major.sin_cos();
    (m - d, m + d, Vector2::new(-s, co))
}

/// Normals of every point of `grid` (in grid order) from the neighbours within
/// `radius`. Points with fewer than `min_neighbours` neighbours get `None`.
pub fn estimate_normals(
    grid: &PointGrid,
    radius: f64,
    min_neighbours: usize,
) -> Vec<Option<LocalLine>> {
    grid.points()
        .iter()
        .map(|&q| {
            let mut n = 0usize;
            let mut sx = 0.0;
            let mut sy = 0.0;
            let mut sxx = 0.0;
            let mut sxy = 0.0;
            let mut syy = 0.0;
            grid.for_each_within(q, radius, |_, p| {
                // Centre on q for numerical stability far from the origin.
                let dx = p.x - q.x;
                let dy = p.y - q.y;
                n += 1;
                sx += dx;
                sy += dy;
                sxx += dx * dx;
                sxy += dx * dy;
                syy += dy * dy;
            });
            if n < min_neighbours.max(2) {
                return None;
            }
            let nf = n as f64;
            let (mx, my) = (sx / nf, sy / nf);
            let a = sxx / nf - mx * mx;
            let b = sxy / nf - mx * my;
            let c = syy / nf - my * my;
            let (l0, l1, normal) = symmetric_eigen2(a, b, c);
            if l1 <= 0.0 {
                return None;
            }
            Some(LocalLine {
                normal,
                flatness: (l0.max(0.0) / l1).min(1.0),
                neighbours: n,
                centroid: Point2::new(q.x + mx, q.y + my),
            })
        })
        .collect()
}

/// Normals shared per grid cell: every point of a cell gets the principal
/// axes of the points in the 3 x 3 block of cells around it. An order of
/// magnitude cheaper than per-point neighbourhoods (one eigen-analysis per
/// occupied cell, each point read nine times), which keeps ICP target
/// preparation well under a millisecond; near a corner the block sees both
/// walls and is rejected by its flatness, as a per-point estimate would be.
pub fn estimate_cell_normals(grid: &PointGrid, min_neighbours: usize) -> Vec<Option<LocalLine>> {
    let mut out = vec![None; grid.len()];
    for c in 0..grid.cell_count() {
        let own = grid.cell_range(c);
        if own.is_empty() {
            continue;
        }
        let q = grid.points()[own.start];
        let (mut n, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
        grid.for_each_in_block(c, 1, |_, p| {
            let (dx, dy) = (p.x - q.x, p.y - q.y);
            n += 1;
            sx += dx;
            sy += dy;
            sxx += dx * dx;
            sxy += dx * dy;
            syy += dy * dy;
        });
        if n < min_neighbours.max(2) {
            continue;
        }
        let nf = n as f64;
        let (mx, my) = (sx / nf, sy / nf);
        let (l0, l1, normal) =
            symmetric_eigen2(sxx / nf - mx * mx, sxy / nf - mx * my, syy / nf - my * my);
        if l1 <= 0.0 {
            continue;
        }
        let line = LocalLine {
            normal,
            flatness: (l0.max(0.0) / l1).min(1.0),
            neighbours: n,
            centroid: Point2::new(q.x + mx, q.y + my),
        };
        for i in own {
            out[i] = Some(line);
        }
    }
    out
}

/// Normal of an ordered run of points by total least squares (used where the
/// points are already known to be neighbours, e.g. consecutive returns).
pub fn fit_normal(points: &[Point2<f64>]) -> Option<LocalLine> {
    if points.len() < 2 {
        return None;
    }
    let nf = points.len() as f64;
    let q = points[0];
    let (mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in points {
        let (dx, dy) = (p.x - q.x, p.y - q.y);
        sx += dx;
        sy += dy;
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let (mx, my) = (sx / nf, sy / nf);
    let (l0, l1, normal) =
        symmetric_eigen2(sxx / nf - mx * mx, sxy / nf - mx * my, syy / nf - my * my);
    (l1 > 0.0).then(|| LocalLine {
        normal,
        flatness: (l0.max(0.0) / l1).min(1.0),
        neighbours: points.len(),
        centroid: Point2::new(q.x + mx, q.y + my),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigen2_finds_minor_axis() {
        // Points spread along (1, 1): the normal is along (1, -1).
        let (l0, l1, n) = symmetric_eigen2(1.0, 0.99, 1.0);
        assert!(l0 < 0.02 && l1 > 1.9);
        assert!((n.dot(&Vector2::new(1.0, 1.0))).abs() < 1e-9);
        let (_, _, n) = symmetric_eigen2(4.0, 0.0, 0.1);
        assert!((n.y.abs() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn wall_points_have_wall_normal() {
        let pts: Vec<Point2<f64>> = (0..50)
            .map(|i| Point2::new(2.0, -1.0 + i as f64 * 0.04))
            .collect();
        let grid = PointGrid::new(&pts, 0.1);
        let normals = estimate_normals(&grid, 0.15, 3);
        for n in normals.iter().flatten() {
            assert!((n.normal.x.abs() - 1.0).abs() < 1e-9 && n.flatness < 1e-9);
        }
        assert!(normals.iter().all(Option::is_some));
    }
}
