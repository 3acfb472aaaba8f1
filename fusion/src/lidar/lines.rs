//! Wall line extraction from one scan by split-and-merge (docs/design.md §5.1; the
//! paper extracts line features from each LiDAR scan, section II-B).
//!
//! The scan, in angular order, is cut into runs at range discontinuities; each
//! run is split recursively at the point farthest from its chord until every
//! piece is straight within `split_distance`; neighbouring pieces that are
//! collinear are merged back; each piece is fitted by total least squares and
//! its endpoints are the projections of its extreme points on the fitted line.

use crate::geometry::{Se2, Segment2};
use nalgebra::{Point2, Vector2};

/// Parameters of [`extract_lines`].
#[derive(Debug, Clone, PartialEq)]
pub struct LineParams {
    /// A piece is split while a point lies farther than this from it (m).
    pub split_distance: f64,
    /// Minimum points of a line.
    pub min_points: usize,
    /// Minimum length of a line (m).
    pub min_length: f64,
    /// Consecutive points farther apart than
    /// `max(max_gap, gap_beam_factor * range * angle step)` start a new run (m).
    /// The angle step is the one between the two returns, but at most
    /// `max_step_factor` times the scan's typical (median) step: missing
    /// returns must not let sparse points far apart (chair legs, clutter seen
    /// through gaps) join into a "wall".
    pub max_gap: f64,
    /// Range-proportional part of the gap, in multiples of the arc between beams.
    pub gap_beam_factor: f64,
    /// Cap of the angle step in the gap test, in multiples of the median step.
    pub max_step_factor: f64,
    /// Lines whose points are spaced wider than this on average (m) are
    /// rejected: a few returns scattered along a long line at a grazing angle
    /// or far away fix neither its direction nor its extent.
    pub max_mean_spacing: f64,
    /// Neighbouring pieces closer than this in direction (rad) may merge.
    pub merge_angle: f64,
    /// Lines with a larger RMS residual (m) are rejected (clutter, curved surfaces).
    pub max_rms: f64,
}

impl Default for LineParams {
    fn default() -> Self {
        Self {
            split_distance: 0.04,
            min_points: 8,
            min_length: 0.3,
            max_gap: 0.2,
            gap_beam_factor: 3.0,
            max_step_factor: 1.5,
            max_mean_spacing: 0.25,
            merge_angle: 4f64.to_radians(),
            max_rms: 0.02,
        }
    }
}

/// A fitted line segment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineSegment {
    /// Endpoints on the fitted line.
    pub segment: Segment2,
    /// Unit normal with `normal . x = offset` on the line. In a scan's own
    /// frame it points from the sensor towards the wall (`offset >= 0`), so it
    /// tells which side the observed free space is on.
    pub normal: Vector2<f64>,
    /// Signed distance of the line from the frame origin along `normal` (m).
    pub offset: f64,
    /// Points supporting the line.
    pub points: usize,
    /// RMS orthogonal residual (m).
    pub rms: f64,
}

impl LineSegment {
    /// The line in another frame (`x' = pose.apply(x)`).
    pub fn transformed(&self, pose: &Se2) -> LineSegment {
        let segment = self.segment.transformed(pose);
        let (s, c) = pose.theta.sin_cos();
        let normal = Vector2::new(
            c * self.normal.x - s * self.normal.y,
            s * self.normal.x + c * self.normal.y,
        );
        LineSegment {
            segment,
            normal,
            offset: normal.dot(&segment.a.coords),
            ..*self
        }
    }
}

/// A total-least-squares line fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    /// Centroid of the points.
    pub centroid: Point2<f64>,
    /// Unit direction.
    pub direction: Vector2<f64>,
    /// Unit normal (direction rotated by +90 degrees).
    pub normal: Vector2<f64>,
    /// RMS orthogonal residual (m).
    pub rms: f64,
    /// Largest orthogonal residual and the index of its point.
    pub max_residual: (f64, usize),
}

/// Fits a line by total least squares (principal axis of the points).
pub fn fit_line(points: &[Point2<f64>]) -> Option<LineFit> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let c = points.iter().fold(Vector2::zeros(), |a, p| a + p.coords) / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p.coords - c;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    if sxx + syy <= 0.0 {
        return None;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let direction = Vector2::new(angle.cos(), angle.sin());
    let normal = Vector2::new(-direction.y, direction.x);
    let mut sq = 0.0;
    let mut max_residual = (0.0, 0);
    for (i, p) in points.iter().enumerate() {
        let r = normal.dot(&(p.coords - c)).abs();
        sq += r * r;
        if r > max_residual.0 {
            max_residual = (r, i);
        }
    }
    Some(LineFit {
        centroid: Point2::from(c),
        direction,
        normal,
        rms: (sq / n).sqrt(),
        max_residual,
    })
}

fn chord_split(points: &[Point2<f64>]) -> (f64, usize) {
    let a = points[0];
    let b = points[points.len() - 1];
    let d = b - a;
    let len = d.norm();
    let mut best = (0.0, 0);
    for (i, p) in points
        .iter()
        .enumerate()
        .skip(1)
        .take(points.len().saturating_sub(2))
    {
        let dist = if len > 0.0 {
            (d.x * (p.y - a.y) - d.y * (p.x - a.x)).abs() / len
        } else {
            (p - a).norm()
        };
        if dist > best.0 {
            best = (dist, i);
        }
    }
    best
}

/// Split-and-merge of `ordered[rs..re]`: index ranges of straight pieces.
fn split_run(
    ordered: &[Point2<f64>],
    rs: usize,
    re: usize,
    params: &LineParams,
) -> Vec<(usize, usize)> {
    let mut pieces: Vec<(usize, usize)> = Vec::new();
    let mut stack = vec![(rs, re)];
    while let Some((a, b)) = stack.pop() {
        if b - a < params.min_points.max(2) {
            continue;
        }
        let (d, k) = chord_split(&ordered[a..b]);
        if d > params.split_distance && k > 0 {
            stack.push((a + k, b));
            stack.push((a, a + k));
            continue;
        }
        match fit_line(&ordered[a..b]) {
            Some(f)
                if f.max_residual.0 > params.split_distance
                    && f.max_residual.1 > 0
                    && f.max_residual.1 < b - a - 1 =>
            {
                let k = f.max_residual.1;
                stack.push((a + k, b));
                stack.push((a, a + k));
            }
            Some(_) => pieces.push((a, b)),
            None => {}
        }
    }
    pieces.sort();
    // Merge neighbouring collinear pieces.
    let mut merged: Vec<(usize, usize)> = Vec::new();
    for p in pieces {
        if let Some(last) = merged.last_mut() {
            if last.1 == p.0 {
                let fa = fit_line(&ordered[last.0..last.1]);
                let fb = fit_line(&ordered[p.0..p.1]);
                let union = fit_line(&ordered[last.0..p.1]);
                if let (Some(fa), Some(fb), Some(u)) = (fa, fb, union) {
                    let angle = fa.direction.dot(&fb.direction).abs().min(1.0).acos();
                    if angle < params.merge_angle && u.max_residual.0 <= params.split_distance {
                        last.1 = p.1;
                        continue;
                    }
                }
            }
        }
        merged.push(p);
    }
    merged
}

/// Extracts wall lines from one scan's points (LiDAR frame, sensor at the
/// origin; any order, they are sorted by angle here).
pub fn extract_lines(points: &[Point2<f64>], params: &LineParams) -> Vec<LineSegment> {
    let mut pts: Vec<(f64, Point2<f64>)> = points
        .iter()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .map(|p| (p.y.atan2(p.x).rem_euclid(std::f64::consts::TAU), *p))
        .collect();
    if pts.len() < params.min_points.max(2) {
        return Vec::new();
    }
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = pts.len();
    let mut steps: Vec<f64> = (0..n)
        .map(|i| (pts[(i + 1) % n].0 - pts[i].0).rem_euclid(std::f64::consts::TAU))
        .collect();
    steps.sort_by(f64::total_cmp);
    let max_step = steps[n / 2].max(1e-6) * params.max_step_factor;
    let is_gap = |i: usize, j: usize| -> bool {
        let (ai, pi) = pts[i];
        let (aj, pj) = pts[j];
        let da = (aj - ai).rem_euclid(std::f64::consts::TAU).min(max_step);
        let r = pi.coords.norm().min(pj.coords.norm());
        (pj - pi).norm() > params.max_gap.max(params.gap_beam_factor * r * da)
    };
    // Start at a gap so no run wraps across the start of the revolution. A
    // closed room has no gap: start at a breakpoint of a first split instead,
    // so the wall crossing angle 0 is not cut in two.
    let gap_start = (0..n).find(|&i| is_gap((i + n - 1) % n, i));
    let start = match gap_start {
        Some(s) => s,
        None => {
            let all: Vec<Point2<f64>> = pts.iter().map(|p| p.1).collect();
            split_run(&all, 0, n, params).last().map_or(0, |p| p.0)
        }
    };
    let ordered: Vec<Point2<f64>> = (0..n).map(|k| pts[(start + k) % n].1).collect();
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut s = 0;
    for k in 1..=n {
        if k == n || is_gap((start + k - 1) % n, (start + k) % n) {
            runs.push((s, k));
            s = k;
        }
    }
    let mut out = Vec::new();
    for (rs, re) in runs {
        let merged = split_run(&ordered, rs, re, params);
        for (a, b) in merged {
            let run = &ordered[a..b];
            let Some(f) = fit_line(run) else { continue };
            if run.len() < params.min_points || f.rms > params.max_rms {
                continue;
            }
            let project =
                |p: &Point2<f64>| f.centroid + f.direction * f.direction.dot(&(p - f.centroid));
            let segment = Segment2::new(project(&run[0]), project(&run[run.len() - 1]));
            if segment.length() < params.min_length
                || segment.length() / (run.len() - 1) as f64 > params.max_mean_spacing
            {
                continue;
            }
            let mut normal = f.normal;
            let mut offset = normal.dot(&f.centroid.coords);
            if offset < 0.0 {
                normal = -normal;
                offset = -offset;
            }
            out.push(LineSegment {
                segment,
                normal,
                offset,
                points: run.len(),
                rms: f.rms,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square room seen from inside: 4 walls.
    fn room_scan() -> Vec<Point2<f64>> {
        (0..720)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 720.0;
                let (s, c) = a.sin_cos();
                // Walls at x = 3, x = -2, y = 2.5, y = -1.5.
                let tx = if c > 0.0 { 3.0 / c } else { -2.0 / c };
                let ty = if s > 0.0 { 2.5 / s } else { -1.5 / s };
                let r = tx.min(ty);
                Point2::new(r * c, r * s)
            })
            .collect()
    }

    #[test]
    fn finds_the_four_walls_of_a_box() {
        let lines = extract_lines(&room_scan(), &LineParams::default());
        assert_eq!(lines.len(), 4, "{lines:?}");
        let mut offsets: Vec<f64> = lines.iter().map(|l| l.offset).collect();
        offsets.sort_by(|a, b| a.total_cmp(b));
        for (o, e) in offsets.iter().zip([1.5, 2.0, 2.5, 3.0]) {
            assert!((o - e).abs() < 1e-3, "{offsets:?}");
        }
        for l in &lines {
            assert!(l.rms < 1e-3 && l.segment.length() > 3.0);
            // Normal points away from the sensor.
            assert!(l.normal.dot(&l.segment.a.coords) > 0.0);
        }
    }

    #[test]
    fn transformed_line_keeps_its_equation() {
        let l = extract_lines(&room_scan(), &LineParams::default())[0];
        let pose = Se2::new(1.0, -2.0, 0.7);
        let t = l.transformed(&pose);
        assert!((t.normal.dot(&t.segment.b.coords) - t.offset).abs() < 1e-9);
        assert!((t.segment.length() - l.segment.length()).abs() < 1e-9);
    }
}
