//! The sensor rig: the camera's mount on the LiDAR, bumps, and the paper's
//! parameterisation of the extrinsic.

use crate::scenario::{BumpSpec, CameraSpec};
use layoutd_fusion::geometry::Se2;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

/// Where the camera sits on the LiDAR (physical LiDAR frame: x forward,
/// y left, z up, origin at the LiDAR centre).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mount {
    /// Optical centre height above the floor, metres.
    pub height_m: f64,
    /// Optical centre (x, y) in the LiDAR frame, metres.
    pub offset_m: [f64; 2],
    /// Pitch down from level, radians.
    pub tilt: f64,
    /// Heading relative to LiDAR x, counter-clockwise, radians.
    pub yaw: f64,
    /// Roll about the optical axis, radians.
    pub roll: f64,
}

/// OpenCV camera axes of a level camera looking along LiDAR +x: columns are
/// camera x (right) = -y, camera y (down) = -z, camera z (forward) = +x.
fn base_rotation() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0)
}

impl Mount {
    /// The mount a camera section of a scenario describes.
    pub fn from_spec(c: &CameraSpec) -> Self {
        Self {
            height_m: c.height_m,
            offset_m: c.offset_m,
            tilt: c.tilt_deg.to_radians(),
            yaw: c.yaw_deg.to_radians(),
            roll: c.roll_deg.to_radians(),
        }
    }

    /// The mount after a bump.
    pub fn bumped(&self, b: &BumpSpec) -> Self {
        Self {
            height_m: self.height_m + b.height_m,
            offset_m: [
                self.offset_m[0] + b.offset_m[0],
                self.offset_m[1] + b.offset_m[1],
            ],
            tilt: self.tilt + b.tilt_deg.to_radians(),
            yaw: self.yaw + b.yaw_deg.to_radians(),
            roll: self.roll + b.roll_deg.to_radians(),
        }
    }

    /// `T_lidar_cam`: camera (OpenCV) coordinates to the physical LiDAR frame,
    /// `R = Rz(yaw) Ry(tilt) Rx(roll) R_base` (a positive tilt pitches the
    /// optical axis down).
    pub fn t_lidar_cam(&self, lidar_height_m: f64) -> Isometry3<f64> {
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), self.tilt)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), self.roll)
            * Rotation3::from_matrix_unchecked(base_rotation());
        Isometry3::from_parts(
            Translation3::new(
                self.offset_m[0],
                self.offset_m[1],
                self.height_m - lidar_height_m,
            ),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }
}

/// `T_world_lidar` of a planar LiDAR pose at `lidar_height_m` above the floor.
pub fn t_world_lidar(pose: &Se2, lidar_height_m: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(pose.x, pose.y, lidar_height_m),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.theta),
    )
}

/// The rotation from the physical LiDAR frame to the frame of a LiDAR
/// mounted upside down (half a turn about x): its scans are mirrored in y.
pub fn upside_down() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    )
}

/// The extrinsic in the paper's terms (eq. 1-3): the top-down rotation
/// `R_g` and the 2D similarity `(d, phi, o)` with a handedness `sy`, such that
/// every floor point satisfies exactly
/// `x_l = d * R(phi) * diag(1, sy) * p_g + o` in the LiDAR frame's xy, where
/// `p_g = (X_g / Z_g, Y_g / Z_g)` and `(X_g, Y_g, Z_g) = R_g x_c`.
///
/// `R_g` rows (camera coordinates): `e_Z` = the vertical pointing to the
/// floor, `e_X` = the camera's x axis made horizontal (for a camera without
/// roll this is eq. 1's `e_X` up to its sign), `e_Y = e_Z x e_X`, so `R_g` is
/// a proper rotation. A right-handed `g` with `e_Z` down is a mirror image of
/// an upright LiDAR's xy seen from above, so `sy = -1` for an upright LiDAR
/// and `+1` for one mounted upside down: that is the handedness the
/// alignment has to find.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperAlignment {
    /// Camera height above the floor, metres.
    pub d: f64,
    /// Rotation of the similarity, radians.
    pub phi: f64,
    /// Camera centre in the LiDAR frame's xy, metres.
    pub o: [f64; 2],
    /// Handedness of the map from top-down xy to LiDAR xy (+1 or -1).
    pub sy: f64,
    /// Rows e_X, e_Y, e_Z.
    pub r_g: [[f64; 3]; 3],
}

impl PaperAlignment {
    /// From `T_frame_cam` and the floor's downward direction in that frame.
    pub fn from_extrinsic(
        t_frame_cam: &Isometry3<f64>,
        down_in_frame: Vector3<f64>,
        d: f64,
    ) -> Self {
        let r = t_frame_cam.rotation.to_rotation_matrix();
        let n = r.inverse() * down_in_frame.normalize();
        let x = Vector3::x();
        let ex = (x - n * x.dot(&n)).normalize();
        let ey = n.cross(&ex);
        let rg = Matrix3::from_rows(&[ex.transpose(), ey.transpose(), n.transpose()]);
        // Columns of R_frame_cam R_g^T are the g axes in the frame.
        let m = r.matrix() * rg.transpose();
        let (a00, a01, a10, a11) = (m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]);
        let sy = if a00 * a11 - a01 * a10 >= 0.0 {
            1.0
        } else {
            -1.0
        };
        let t = t_frame_cam.translation.vector;
        Self {
            d,
            phi: a10.atan2(a00),
            o: [t.x, t.y],
            sy,
            r_g: [[ex.x, ex.y, ex.z], [ey.x, ey.y, ey.z], [n.x, n.y, n.z]],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Point3, Vector2};

    fn check_floor_points(t: &Isometry3<f64>, down: Vector3<f64>, floor_z: f64, d: f64) -> f64 {
        let pa = PaperAlignment::from_extrinsic(t, down, d);
        let rg = Matrix3::from_row_slice(&pa.r_g.concat());
        let rphi = Matrix2::new(pa.phi.cos(), -pa.phi.sin(), pa.phi.sin(), pa.phi.cos());
        let s = Matrix2::new(1.0, 0.0, 0.0, pa.sy);
        let mut worst = 0.0f64;
        for (x, y) in [(2.0, 0.5), (1.5, -1.0), (4.0, 2.0), (1.2, 0.0)] {
            let p = Point3::new(x, y, floor_z);
            let xc = t.inverse_transform_point(&p).coords;
            let xg = rg * xc;
            assert!((xg.z - d).abs() < 1e-9, "Z_g {} != d {d}", xg.z);
            let pg = Vector2::new(xg.x / xg.z, xg.y / xg.z);
            let back = rphi * s * pg * d + Vector2::new(pa.o[0], pa.o[1]);
            worst = worst.max((back - Vector2::new(x, y)).norm());
        }
        worst
    }

    #[test]
    fn paper_parameters_reproduce_floor_points() {
        let m = Mount {
            height_m: 0.9,
            offset_m: [0.08, -0.03],
            tilt: 0.25,
            yaw: 0.1,
            roll: 0.03,
        };
        let hl = 0.3;
        let t = m.t_lidar_cam(hl);
        assert!(check_floor_points(&t, -Vector3::z(), -hl, 0.9) < 1e-9);
        assert_eq!(
            PaperAlignment::from_extrinsic(&t, -Vector3::z(), 0.9).sy,
            -1.0
        );
        // Upside down: the floor is at +hl along the device's z, which points down.
        let td = upside_down() * t;
        assert!(check_floor_points(&td, Vector3::z(), hl, 0.9) < 1e-9);
        assert_eq!(
            PaperAlignment::from_extrinsic(&td, Vector3::z(), 0.9).sy,
            1.0
        );
    }
}
