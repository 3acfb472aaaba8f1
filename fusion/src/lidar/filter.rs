//! Scan filtering: the first thing done to a revolution (docs/design.md §5.1).
//!
//! Drops returns that carry no geometry (out of range, zero quality, the
//! robot's own body inside `min_range`) and isolated returns (mixed pixels at
//! depth discontinuities, dust, glass reflections), then optionally thins the
//! scan. The output stays in angular order, which line extraction relies on.

use layoutd_dataset::Return;
use nalgebra::Point2;
use std::collections::HashMap;

/// Parameters of [`filter_scan`]. Defaults suit an RPLIDAR A3 indoors.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterParams {
    /// Returns closer than this are dropped (m): the robot's own body. The
    /// paper's robot sees its own structure at 0.25-0.45 m in every scan; use
    /// 0.5 there (robot-fixed points pull ICP towards zero motion wherever
    /// walls leave a direction unconstrained, e.g. in a corridor).
    pub min_range: f64,
    /// Returns farther than this are dropped (m).
    pub max_range: f64,
    /// Returns with a lower quality are dropped (0 means "no return" on the RPLIDAR).
    pub min_quality: u8,
    /// A return is isolated, and dropped, when none of its `isolation_window`
    /// angular neighbours on either side lies within
    /// `max(isolation_radius, isolation_beam_factor * range * angle step)`.
    /// Set the window to 0 to keep isolated returns.
    pub isolation_window: usize,
    /// Absolute part of the isolation distance (m).
    pub isolation_radius: f64,
    /// Range-proportional part of the isolation distance, in multiples of the
    /// arc between the two beams: tolerates surfaces seen at grazing angles.
    pub isolation_beam_factor: f64,
    /// Keep at most one return per angular bin of this width (rad), if set.
    pub angular_step: Option<f64>,
    /// Replace the points of each square voxel of this side (m) by their
    /// centroid, if set.
    pub voxel_size: Option<f64>,
}

impl Default for FilterParams {
    fn default() -> Self {
        Self {
            min_range: 0.2,
            max_range: 25.0,
            min_quality: 1,
            isolation_window: 2,
            isolation_radius: 0.05,
            isolation_beam_factor: 4.0,
            angular_step: None,
            voxel_size: None,
        }
    }
}

/// Filters one revolution: returns the kept points in the LiDAR frame,
/// sorted by angle (counter-clockwise from x in [0, 2pi)).
pub fn filter_scan(returns: &[Return], params: &FilterParams) -> Vec<Point2<f64>> {
    let mut kept: Vec<(f64, f64)> = returns
        .iter()
        .filter(|r| {
            r.quality >= params.min_quality
                && r.range.is_finite()
                && r.angle.is_finite()
                && r.range >= params.min_range
                && r.range <= params.max_range
        })
        .map(|r| (r.angle.rem_euclid(std::f64::consts::TAU), r.range))
        .collect();
    filter_polar(&mut kept, params)
}

/// Filters plain points (LiDAR frame, sensor at the origin), for sources that
/// have no quality value (the simulator, a recorded cloud). Same output as
/// [`filter_scan`].
pub fn filter_points(points: &[Point2<f64>], params: &FilterParams) -> Vec<Point2<f64>> {
    let mut kept: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .map(|p| {
            (
                p.y.atan2(p.x).rem_euclid(std::f64::consts::TAU),
                p.coords.norm(),
            )
        })
        .filter(|(_, r)| *r >= params.min_range && *r <= params.max_range)
        .collect();
    filter_polar(&mut kept, params)
}

fn filter_polar(kept: &mut Vec<(f64, f64)>, params: &FilterParams) -> Vec<Point2<f64>> {
    kept.sort_by(|a, b| a.0.total_cmp(&b.0));
    if let Some(step) = params.angular_step.filter(|s| *s > 0.0) {
        let mut last_bin = i64::MIN;
        kept.retain(|(a, _)| {
            let bin = (a / step).floor() as i64;
            let keep = bin != last_bin;
            last_bin = bin;
            keep
        });
    }
    let pts: Vec<Point2<f64>> = kept
        .iter()
        .map(|(a, r)| Point2::new(r * a.cos(), r * a.sin()))
        .collect();
    let n = pts.len();
    let w = params.isolation_window;
    let out: Vec<Point2<f64>> = if w == 0 || n < 2 {
        pts
    } else {
        (0..n)
            .filter(|&i| {
                let (ai, ri) = kept[i];
                (1..=w.min(n - 1)).any(|k| {
                    [(i + k) % n, (i + n - k) % n].into_iter().any(|j| {
                        let da = (kept[j].0 - ai).rem_euclid(std::f64::consts::TAU);
                        let da = da.min(std::f64::consts::TAU - da);
                        let reach = params
                            .isolation_radius
                            .max(params.isolation_beam_factor * ri * da);
                        (pts[j] - pts[i]).norm() <= reach
                    })
                })
            })
            .map(|i| pts[i])
            .collect()
    };
    match params.voxel_size.filter(|v| *v > 0.0) {
        Some(v) => voxel_downsample(&out, v),
        None => out,
    }
}

/// Centroid of the points in each square voxel of side `size` (m), in the
/// order each voxel was first met (so angular order is preserved).
pub fn voxel_downsample(points: &[Point2<f64>], size: f64) -> Vec<Point2<f64>> {
    let inv = 1.0 / size;
    let mut index: HashMap<(i64, i64), usize> = HashMap::with_capacity(points.len());
    let mut sums: Vec<(f64, f64, u32)> = Vec::new();
    for p in points {
        let key = ((p.x * inv).floor() as i64, (p.y * inv).floor() as i64);
        let k = *index.entry(key).or_insert_with(|| {
            sums.push((0.0, 0.0, 0));
            sums.len() - 1
        });
        sums[k].0 += p.x;
        sums[k].1 += p.y;
        sums[k].2 += 1;
    }
    sums.into_iter()
        .map(|(x, y, n)| Point2::new(x / n as f64, y / n as f64))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ret(angle_deg: f64, range: f64, quality: u8) -> Return {
        Return {
            angle: angle_deg.to_radians(),
            range,
            quality,
        }
    }

    #[test]
    fn drops_out_of_range_low_quality_and_isolated() {
        let mut scan: Vec<Return> = (0..360).map(|i| ret(i as f64, 3.0, 100)).collect();
        scan[10].range = 0.05; // robot body
        scan[20].range = 40.0; // beyond range
        scan[30].quality = 0; // no return
        scan[40].range = 1.5; // isolated: neighbours are at 3 m
        let pts = filter_scan(&scan, &FilterParams::default());
        assert_eq!(pts.len(), 356);
        assert!(pts.iter().all(|p| (p.coords.norm() - 3.0).abs() < 1e-9));
        // Sorted by angle.
        let angles: Vec<f64> = pts
            .iter()
            .map(|p| p.y.atan2(p.x).rem_euclid(std::f64::consts::TAU))
            .collect();
        assert!(angles.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn downsampling_thins_dense_scans() {
        let scan: Vec<Return> = (0..1600).map(|i| ret(i as f64 * 0.225, 2.0, 50)).collect();
        let p = FilterParams {
            angular_step: Some(1f64.to_radians()),
            ..FilterParams::default()
        };
        assert_eq!(filter_scan(&scan, &p).len(), 360);
        let v = FilterParams {
            voxel_size: Some(0.1),
            ..FilterParams::default()
        };
        let n = filter_scan(&scan, &v).len();
        assert!(n > 100 && n < 200, "{n}");
        let plain: Vec<Point2<f64>> = scan.iter().map(Return::point).collect();
        assert_eq!(filter_points(&plain, &FilterParams::default()).len(), 1600);
    }
}
