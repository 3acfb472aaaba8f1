//! Small planar geometry types shared by every stage.

use nalgebra::{Matrix2, Point2, Rotation2, Vector2};
use serde::{Deserialize, Serialize};

/// A rigid motion in the plane, SE(2): `x' = R(theta) x + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Se2 {
    /// Translation in metres.
    pub x: f64,
    /// Translation in metres.
    pub y: f64,
    /// Rotation in radians, kept in (-pi, pi].
    pub theta: f64,
}

/// A `pose.txt` row (metres, radians) as a pose, its angle normalised.
impl From<layoutd_dataset::PlanarPose> for Se2 {
    fn from(p: layoutd_dataset::PlanarPose) -> Self {
        Se2::new(p.x, p.y, p.theta)
    }
}

/// A `floorPlan.txt` row as a segment.
impl From<layoutd_dataset::Wall> for Segment2 {
    fn from(w: layoutd_dataset::Wall) -> Self {
        Segment2::new(w.a, w.b)
    }
}

impl Default for Se2 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se2 {
    /// Builds a motion, normalising the angle.
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    /// The identity motion.
    pub const fn identity() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        }
    }

    /// Rotation part as a 2x2 matrix.
    pub fn rotation(&self) -> Matrix2<f64> {
        *Rotation2::new(self.theta).matrix()
    }

    /// Translation part.
    pub fn translation(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }

    /// Applies the motion to a point.
    pub fn apply(&self, p: Point2<f64>) -> Point2<f64> {
        let (s, c) = self.theta.sin_cos();
        Point2::new(c * p.x - s * p.y + self.x, s * p.x + c * p.y + self.y)
    }

    /// Composition `self * other` (apply `other` first).
    pub fn compose(&self, other: &Se2) -> Se2 {
        let p = self.apply(Point2::new(other.x, other.y));
        Se2::new(p.x, p.y, self.theta + other.theta)
    }

    /// The inverse motion.
    pub fn inverse(&self) -> Se2 {
        let (s, c) = self.theta.sin_cos();
        Se2::new(
            -(c * self.x + s * self.y),
            -(-s * self.x + c * self.y),
            -self.theta,
        )
    }
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let mut r = a % std::f64::consts::TAU;
    if r <= -std::f64::consts::PI {
        r += std::f64::consts::TAU;
    } else if r > std::f64::consts::PI {
        r -= std::f64::consts::TAU;
    }
    r
}

/// A line segment in the plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment2 {
    /// First endpoint.
    pub a: Point2<f64>,
    /// Second endpoint.
    pub b: Point2<f64>,
}

impl Segment2 {
    /// A segment from two endpoints.
    pub fn new(a: Point2<f64>, b: Point2<f64>) -> Self {
        Self { a, b }
    }

    /// Length in metres.
    pub fn length(&self) -> f64 {
        (self.b - self.a).norm()
    }

    /// Unit direction from `a` to `b` (zero for a degenerate segment).
    pub fn direction(&self) -> Vector2<f64> {
        let d = self.b - self.a;
        let n = d.norm();
        if n > 0.0 {
            d / n
        } else {
            Vector2::zeros()
        }
    }

    /// Distance from a point to the segment (not the infinite line).
    pub fn distance_to(&self, p: Point2<f64>) -> f64 {
        let d = self.b - self.a;
        let l2 = d.norm_squared();
        if l2 == 0.0 {
            return (p - self.a).norm();
        }
        let t = ((p - self.a).dot(&d) / l2).clamp(0.0, 1.0);
        (p - (self.a + d * t)).norm()
    }

    /// Transforms both endpoints.
    pub fn transformed(&self, m: &Se2) -> Segment2 {
        Segment2::new(m.apply(self.a), m.apply(self.b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_with_inverse_is_identity() {
        let m = Se2::new(1.5, -0.3, 2.9);
        let i = m.compose(&m.inverse());
        assert!(i.x.abs() < 1e-12 && i.y.abs() < 1e-12 && i.theta.abs() < 1e-12);
    }

    #[test]
    fn wrap_keeps_half_open_interval() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn segment_distance() {
        let s = Segment2::new(Point2::new(0.0, 0.0), Point2::new(2.0, 0.0));
        assert!((s.distance_to(Point2::new(1.0, 1.0)) - 1.0).abs() < 1e-12);
        assert!((s.distance_to(Point2::new(3.0, 0.0)) - 1.0).abs() < 1e-12);
    }
}
