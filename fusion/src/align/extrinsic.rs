//! An alignment hypothesis and the camera pose it implies (eq. 2, eq. 7).

use super::topdown::{r_g_sign, TopDown};
use crate::camera::Intrinsics;
use crate::geometry::Se2;
use nalgebra::{
    Isometry3, Matrix2, Matrix3, Point2, Rotation2, Rotation3, Translation3, UnitQuaternion,
    Vector2, Vector3,
};
use serde::{Deserialize, Serialize};

/// One alignment of camera and LiDAR: the 2D similarity of eq. 2 plus the
/// handedness and the top-down rotation it was built with.
///
/// World frame (all outputs): the LiDAR frame un-mirrored (y flipped when
/// `mirrored`), z up, floor at z = 0. A floor point seen at above-view `q`
/// ([`TopDown`]) is at `d R_phi q + o` in it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hypothesis {
    /// Camera height above the floor (m); the scale `delta` of eq. 2.
    pub d: f64,
    /// Rotation of the above-view axes into the world frame (rad).
    pub phi: f64,
    /// Camera centre in the world XY plane (m).
    pub o: Vector2<f64>,
    /// The LiDAR frame is a mirror image of the world.
    pub mirrored: bool,
    /// Camera-to-top-down rotation (eq. 1) the hypothesis is expressed with.
    pub r_g: Matrix3<f64>,
}

/// A 2D rotation matrix.
#[inline]
pub fn rot2(a: f64) -> Matrix2<f64> {
    *Rotation2::new(a).matrix()
}

/// The 3D rigid motion of an SE(2) motion in the plane z = const.
pub fn se2_to_iso3(m: &Se2) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(m.x, m.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), m.theta),
    )
}

/// Un-mirrors a LiDAR point or vector (flip y when `mirrored`).
#[inline]
pub fn unmirror_point(p: Point2<f64>, mirrored: bool) -> Point2<f64> {
    if mirrored {
        Point2::new(p.x, -p.y)
    } else {
        p
    }
}

/// Un-mirrors a LiDAR motion or pose: `S m S` with `S = diag(1, -1)`.
#[inline]
pub fn unmirror_se2(m: &Se2, mirrored: bool) -> Se2 {
    if mirrored {
        Se2::new(m.x, -m.y, -m.theta)
    } else {
        *m
    }
}

/// The nearest rotation to a 3x3 matrix (polar decomposition by SVD).
pub fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let mut r = u * v_t;
            if r.determinant() < 0.0 {
                let mut u2 = u;
                u2.column_mut(2).neg_mut();
                r = u2 * v_t;
            }
            Rotation3::from_matrix_unchecked(r)
        }
        _ => Rotation3::identity(),
    }
}

impl Hypothesis {
    /// `s = d R_phi` as the pair `(a, b) = (d cos phi, d sin phi)`.
    pub fn similarity_ab(&self) -> Vector2<f64> {
        Vector2::new(self.d * self.phi.cos(), self.d * self.phi.sin())
    }

    /// The motion-cue equations' unknowns `(a, b, o_x, o_y)` at this
    /// hypothesis ([`super::similarity::MotionCueNormal`]).
    pub fn normal_x(&self) -> nalgebra::Vector4<f64> {
        let ab = self.similarity_ab();
        nalgebra::Vector4::new(ab.x, ab.y, self.o.x, self.o.y)
    }

    /// The above-view mapping of this hypothesis' `R_g`.
    pub fn topdown(&self, k: &Intrinsics) -> TopDown {
        TopDown::new(k, &self.r_g)
    }

    /// A LiDAR point (LiDAR frame) in the world frame (un-mirrored, XY).
    pub fn lidar_to_world(&self, p: Point2<f64>) -> Point2<f64> {
        unmirror_point(p, self.mirrored)
    }

    /// A LiDAR motion or pose in the world frame's handedness.
    pub fn motion_to_world(&self, m: &Se2) -> Se2 {
        unmirror_se2(m, self.mirrored)
    }

    /// World XY of a floor point seen at above-view `q` (eq. 2).
    pub fn floor_to_world(&self, q: &Vector2<f64>) -> Vector2<f64> {
        rot2(self.phi) * q * self.d + self.o
    }

    /// Above-view point of a world XY floor point (inverse of eq. 2).
    pub fn world_to_q(&self, x: &Vector2<f64>) -> Vector2<f64> {
        rot2(self.phi).transpose() * (x - self.o) / self.d
    }

    /// Translation `w` of eq. 3 for a world-frame motion:
    /// `q_j = R q_i + w`, `w = (1/d) R_phi^T (R o + t - o)`.
    pub fn predicted_w(&self, motion_w: &Se2) -> Vector2<f64> {
        let r = motion_w.rotation();
        rot2(self.phi).transpose() * (r * self.o + motion_w.translation() - self.o) / self.d
    }

    /// Camera-to-world rotation `R_wc = blockdiag(R_phi D, -1) R_g`.
    pub fn camera_rotation_in_world(&self) -> Matrix3<f64> {
        let (s, c) = self.phi.sin_cos();
        let dy = -r_g_sign(&self.r_g);
        let m = Matrix3::new(c, -s * dy, 0.0, s, c * dy, 0.0, 0.0, 0.0, -1.0);
        m * self.r_g
    }

    /// The camera pose in the (un-mirrored) LiDAR frame with the floor at z = 0:
    /// maps OpenCV camera coordinates to the world; its translation is the
    /// camera centre `(o_x, o_y, d)`.
    pub fn camera_pose_in_lidar(&self) -> Isometry3<f64> {
        let r = nearest_rotation(&self.camera_rotation_in_world());
        Isometry3::from_parts(
            Translation3::new(self.o.x, self.o.y, self.d),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    /// `T_world_cam` of a keyframe given the LiDAR pose in the map (as the
    /// LiDAR reports it, possibly mirrored): the world is the map frame
    /// un-mirrored, z up, floor at z = 0.
    pub fn camera_pose_in_map(&self, lidar_pose_in_map: &Se2) -> Isometry3<f64> {
        se2_to_iso3(&self.motion_to_world(lidar_pose_in_map)) * self.camera_pose_in_lidar()
    }

    /// Relative camera motion `X_cj = R^c X_ci + t^c` (eq. 7, metric) of a
    /// LiDAR motion `x_j = R^l x_i + t^l` (LiDAR frame, as reported).
    pub fn relative_camera_motion(&self, lidar_motion: &Se2) -> (Matrix3<f64>, Vector3<f64>) {
        let m = self.motion_to_world(lidar_motion);
        let r_wc = self.camera_rotation_in_world();
        let rz = *Rotation3::from_axis_angle(&Vector3::z_axis(), m.theta).matrix();
        let r_c = r_wc.transpose() * rz * r_wc;
        let shift = m.rotation() * self.o + m.translation() - self.o;
        let t_c = r_wc.transpose() * Vector3::new(shift.x, shift.y, 0.0);
        (r_c, t_c)
    }

    /// The same physical alignment expressed with another `R_g` (e.g. the
    /// vision's refined estimate): `phi` is re-derived so that the camera's
    /// heading in the world stays. Returns the heading change `alpha`
    /// (`s' = s R_alpha`) with the new hypothesis.
    pub fn with_r_g(&self, r_g: Matrix3<f64>) -> (Hypothesis, f64) {
        let r_wc = self.camera_rotation_in_world();
        // M' = R_wc R_g'^-1; R_phi' = M'_xy D' whose first column is M'_xy e_0.
        let inv = r_g.try_inverse().unwrap_or_else(|| r_g.transpose());
        let m = r_wc * inv;
        let phi = m[(1, 0)].atan2(m[(0, 0)]);
        let alpha = crate::geometry::wrap_angle(phi - self.phi);
        (
            Hypothesis {
                phi,
                r_g,
                ..self.clone()
            },
            alpha,
        )
    }

    /// The floor plane in camera coordinates: unit normal pointing to the floor
    /// and the camera's distance `d` to it (`n . X = d` for floor points).
    pub fn floor_plane_in_camera(&self) -> (Vector3<f64>, f64) {
        let n = self.camera_rotation_in_world().transpose() * Vector3::new(0.0, 0.0, -1.0);
        (n.normalize(), self.d)
    }

    /// The pixel where a world floor point (XY, floor z = 0) appears.
    pub fn project_floor_point(&self, k: &Intrinsics, x_w: &Vector2<f64>) -> Option<Point2<f64>> {
        let r_wc = self.camera_rotation_in_world();
        let p = Vector3::new(x_w.x - self.o.x, x_w.y - self.o.y, -self.d);
        k.project(&(r_wc.transpose() * p))
    }
}
