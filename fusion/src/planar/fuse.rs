//! Fusion of two estimates of one keyframe motion by information.
//!
//! With `x_l` (ICP) and `x_v` (camera) on the same parameters
//! `(t_x, t_y, theta)`, the fused motion minimises
//! `|x - x_l|^2_{I_l} + |x - x_v|^2_{I_v}`: one Gauss-Newton step from `x_l`,
//! `x = x_l + (I_l + I_v)^-1 I_v (x_v - x_l)` (the angle difference wrapped),
//! which is `(I_l + I_v)^-1 (I_l x_l + I_v x_v)` and exact for this linear
//! parameterisation. Each direction takes the estimate that is certain
//! there: in a corridor the camera fills the axis ICP leaves free, across it
//! and in rotation the LiDAR keeps its weight. Nothing is switched.

use super::MotionEstimate;
use crate::geometry::{wrap_angle, Se2};
use nalgebra::{Matrix3, Vector2, Vector3};

/// A fused motion and how well its inputs agreed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusedMotion {
    /// The fused estimate (information `I_l + I_v`).
    pub estimate: MotionEstimate,
    /// `(x_v - x_l)^T (C_l + C_v)^-1 (x_v - x_l)`: chi-square (3 dof) of the
    /// disagreement, computed as `d^T I_l (I_l + I_v)^-1 I_v d`.
    pub chi2: f64,
}

/// The difference `b - a` of two motions in parameter space (angle wrapped).
pub fn difference(a: &Se2, b: &Se2) -> Vector3<f64> {
    Vector3::new(b.x - a.x, b.y - a.y, wrap_angle(b.theta - a.theta))
}

/// Fuses two estimates of the same motion by information.
pub fn fuse(a: &MotionEstimate, b: &MotionEstimate) -> FusedMotion {
    let sum = a.information + b.information;
    let d = difference(&a.motion, &b.motion);
    // A tiny ridge keeps the solve defined when both miss a direction; the
    // step along it is then (close to) zero, i.e. `a` is kept there.
    let ridge = 1e-9 * (sum.trace().abs() + 1.0);
    let inv = (sum + Matrix3::identity() * ridge)
        .try_inverse()
        .unwrap_or_else(Matrix3::zeros);
    let step = inv * b.information * d;
    let motion = Se2::new(
        a.motion.x + step.x,
        a.motion.y + step.y,
        a.motion.theta + step.z,
    );
    let chi2 = (d.transpose() * a.information * inv * b.information * d)[(0, 0)].max(0.0);
    FusedMotion {
        estimate: MotionEstimate {
            motion,
            information: sum,
        },
        chi2,
    }
}

/// Discounts the translation direction a scan match barely constrains.
///
/// Along a corridor's axis ICP returns its initial guess (constant
/// velocity), and the Hessian's small curvature there is not a measurement
/// of it; where the axis is only weakly constrained (an alcove, a door) its
/// information is still far more confident than its errors. With `r` the
/// ratio of the weakest to the strongest translation information (rotation
/// marginalised), the information along the weakest direction is scaled by
/// `r / soft_ratio` when `r < soft_ratio` (so a degenerate axis keeps
/// almost nothing, a well-constrained scene everything). Returns the information
/// and, when `r < degenerate_ratio`, the direction (translation frame of
/// the motion) ICP left free.
pub fn deflate_degenerate(
    info: &Matrix3<f64>,
    soft_ratio: f64,
    degenerate_ratio: f64,
) -> (Matrix3<f64>, Option<Vector2<f64>>) {
    let itt = info.fixed_view::<2, 2>(0, 0).into_owned();
    let itr = info.fixed_view::<2, 1>(0, 2).into_owned();
    let irr = info[(2, 2)];
    let marg = if irr > 1e-300 {
        itt - itr * itr.transpose() / irr
    } else {
        itt
    };
    let eig = marg.symmetric_eigen();
    let (imin, imax) = if eig.eigenvalues[0] <= eig.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let (lmin, lmax) = (eig.eigenvalues[imin].max(0.0), eig.eigenvalues[imax]);
    if lmax <= 0.0 {
        return (*info, None);
    }
    let r = lmin / lmax;
    let v: Vector2<f64> = eig.eigenvectors.column(imin).into_owned();
    let free = (r < degenerate_ratio).then_some(v);
    if r >= soft_ratio {
        return (*info, free);
    }
    // Basis (v, v_perp, theta); scale v's row and column by sqrt(s), s = r / soft.
    let k = (r / soft_ratio).sqrt();
    #[rustfmt::skip]
    let b = Matrix3::new(
        v.x, -v.y, 0.0,
        v.y, v.x, 0.0,
        0.0, 0.0, 1.0,
    );
    let mut ib = b.transpose() * info * b;
    for c in 0..3 {
        ib[(0, c)] *= k;
        ib[(c, 0)] *= k;
    }
    let out = b * ib * b.transpose();
    ((out + out.transpose()) * 0.5, free)
}

/// Information of the motion `M = pose_j^-1 * pose_i` from the information
/// of `pose_j` (x, y, theta, translation in the map frame), with `pose_i`
/// taken as exact: `I_M = J^-T I_j J^-1`, `J = dM / dpose_j`. This is how the
/// odometry derives [`crate::lidar::odometry::OdometryUpdate::motion_information`];
/// the engine only receives poses and pose informations, so it re-derives
/// the keyframe-to-keyframe information here.
pub fn motion_information_from_pose(
    pose_i: &Se2,
    pose_j: &Se2,
    info_j: &Matrix3<f64>,
) -> Matrix3<f64> {
    let (s, c) = pose_j.theta.sin_cos();
    let dx = pose_i.x - pose_j.x;
    let dy = pose_i.y - pose_j.y;
    // t_M = R_j^T (t_i - t_j), theta_M = theta_i - theta_j.
    #[rustfmt::skip]
    let j = Matrix3::new(
        -c, -s, -s * dx + c * dy,
        s, -c, -c * dx - s * dy,
        0.0, 0.0, -1.0,
    );
    match j.try_inverse() {
        Some(ji) => ji.transpose() * info_j * ji,
        None => Matrix3::zeros(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deflation_removes_only_the_free_axis() {
        // Free along x (1e2 vs 1e8), a little coupling of x with rotation.
        let mut info = Matrix3::from_diagonal(&Vector3::new(1e2, 1e8, 1e9));
        info[(0, 2)] = 5.0;
        info[(2, 0)] = 5.0;
        let (d, v) = deflate_degenerate(&info, 0.2, 0.05);
        let v = v.expect("degenerate");
        assert!(v.x.abs() > 0.999, "{v}");
        // 1e2 * (1e-6 / 0.2): nothing left along x, y and theta kept.
        assert!(d[(0, 0)].abs() < 1e-3, "{d}");
        assert!((d[(1, 1)] - 1e8).abs() < 1e-3 && (d[(2, 2)] - 1e9).abs() < 1e-3);
        // Weakly constrained (10 %): discounted by 0.1 / 0.2, not flagged.
        let weak = Matrix3::from_diagonal(&Vector3::new(1e7, 1e8, 1e9));
        let (d, v) = deflate_degenerate(&weak, 0.2, 0.05);
        assert!(v.is_none());
        assert!((d[(0, 0)] - 0.5e7).abs() < 1.0, "{d}");
        // A well-constrained information is left alone.
        let ok = Matrix3::from_diagonal(&Vector3::new(5e7, 1e8, 1e9));
        assert_eq!(deflate_degenerate(&ok, 0.2, 0.05), (ok, None));
    }

    #[test]
    fn equal_information_averages() {
        let i = Matrix3::identity() * 4.0;
        let a = MotionEstimate {
            motion: Se2::new(0.0, 0.0, 0.1),
            information: i,
        };
        let b = MotionEstimate {
            motion: Se2::new(0.2, -0.2, 0.3),
            information: i,
        };
        let f = fuse(&a, &b);
        let m = f.estimate.motion;
        assert!((m.x - 0.1).abs() < 1e-9 && (m.y + 0.1).abs() < 1e-9);
        assert!((m.theta - 0.2).abs() < 1e-9);
        // d^T (C_a + C_b)^-1 d with C = I/4 each: |d|^2 * 2.
        let d2 = 0.2f64 * 0.2 * 2.0 + 0.2 * 0.2;
        assert!((f.chi2 - d2 * 2.0).abs() < 1e-9, "{}", f.chi2);
    }

    #[test]
    fn angle_difference_wraps() {
        let i = Matrix3::identity();
        let a = MotionEstimate {
            motion: Se2::new(0.0, 0.0, 3.1),
            information: i,
        };
        let b = MotionEstimate {
            motion: Se2::new(0.0, 0.0, -3.1),
            information: i,
        };
        let f = fuse(&a, &b);
        assert!(
            f.estimate.motion.theta.abs() > 3.1,
            "{:?}",
            f.estimate.motion
        );
    }
}
