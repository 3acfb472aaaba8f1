//! The LiDAR's scan as the room's contour keeps wall tracks out of the
//! floor's motion (docs/design.md §6.4).
//!
//! A track on a wall, read as a floor point (the above view of eq. 1), lies
//! where its ray meets the floor plane: beyond the wall, since the point is
//! above the floor and below the camera. Where the camera sees mostly wall
//! (a camera knocked upwards, a turn towards a near wall, a low tilt) and
//! the translation is small beside the turn (a turn on the spot moves every
//! depth alike), such tracks pass the floor fit's gates and pull its
//! translation by tens of percent, so that a correct hypothesis fails the
//! pair. The LiDAR measured, in the earlier keyframe, how far the floor
//! reaches in every bearing: a track whose floor point under the hypothesis
//! lies beyond that range (less a margin for the hypothesis' error and the
//! boundary itself) is not on the floor. Bearings without a return tell
//! nothing and keep their tracks.

use nalgebra::Point2;

/// Angular bins of the profile (0.5 deg).
const BINS: usize = 720;
/// A floor point must lie this much (m) short of the LiDAR's range...
const MARGIN_M: f64 = 0.05;
/// ...plus this share of the range (the hypothesis' scale error).
const MARGIN_RATIO: f64 = 0.03;

/// The nearest LiDAR return per bearing of one keyframe (LiDAR frame, as
/// reported).
#[derive(Debug, Clone, PartialEq)]
pub struct RangeProfile {
    /// Nearest range per bin (m); infinite where the bin has no return.
    ranges: Vec<f64>,
}

impl RangeProfile {
    /// The profile of a scan's points (LiDAR frame). `None` without points.
    pub fn from_points(points: &[Point2<f64>]) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        let mut ranges = vec![f64::INFINITY; BINS];
        for p in points {
            let r = p.coords.norm();
            if !r.is_finite() || r <= 0.0 {
                continue;
            }
            let b = bin(p);
            ranges[b] = ranges[b].min(r);
        }
        Some(Self { ranges })
    }

    /// Whether a point (LiDAR frame) lies inside the free space the scan
    /// saw: short of the nearest return in its bearing and the two beside
    /// it (an edge of a wall or a door frame falls between bins), by the
    /// margin. A bearing without a return admits every point.
    pub fn admits(&self, p: &Point2<f64>) -> bool {
        let r = p.coords.norm();
        let b = bin(p);
        let near = [BINS - 1, 0, 1]
            .iter()
            .map(|d| self.ranges[(b + d) % BINS])
            .fold(f64::INFINITY, f64::min);
        !near.is_finite() || r < near - MARGIN_M - MARGIN_RATIO * near
    }
}

fn bin(p: &Point2<f64>) -> usize {
    let a = p.y.atan2(p.x).rem_euclid(std::f64::consts::TAU);
    ((a / std::f64::consts::TAU * BINS as f64) as usize).min(BINS - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square room of half-width 3 m around the LiDAR.
    fn room() -> RangeProfile {
        let pts: Vec<Point2<f64>> = (0..1440)
            .map(|i| {
                let a = f64::from(i) / 1440.0 * std::f64::consts::TAU;
                let (s, c) = a.sin_cos();
                let r = 3.0 / c.abs().max(s.abs());
                Point2::new(r * c, r * s)
            })
            .collect();
        RangeProfile::from_points(&pts).expect("points")
    }

    #[test]
    fn points_short_of_the_walls_are_admitted_and_beyond_them_not() {
        let p = room();
        assert!(p.admits(&Point2::new(2.5, 0.0)));
        assert!(p.admits(&Point2::new(-1.0, 2.7)));
        assert!(!p.admits(&Point2::new(3.2, 0.1)));
        // Within the margin of the wall: not taken as floor.
        assert!(!p.admits(&Point2::new(2.95, 0.0)));
        assert!(!p.admits(&Point2::new(-4.0, -4.0)));
    }

    #[test]
    fn a_bearing_without_returns_admits_everything() {
        let pts = vec![Point2::new(2.0, 0.0)];
        let p = RangeProfile::from_points(&pts).expect("points");
        assert!(p.admits(&Point2::new(0.0, 10.0)));
        assert!(!p.admits(&Point2::new(2.5, 0.0)));
        assert!(RangeProfile::from_points(&[]).is_none());
    }
}
