//! The top-down frame of eq. 1: `R_g` (camera to top-down rotation) and
//! `H_g = K_g R_g K^-1` with `K_g = I`.
//!
//! Eq. 1 writes, with `[x_v, y_v, 1]^T = K^-1 p_v`,
//! `e_X = [-1/x_v, 0, 1]^T / h_X`, `e_Y = ±[x_v, -(x_v^2+1)/y_v, 1]^T / h_Y`,
//! `e_Z = ±n_v`, `e_Z` towards the floor and the sign of `e_Y` making
//! `R_g = [e_X, e_Y, e_Z]^T` right-handed. As printed it is singular for a
//! camera without roll (`x_v -> 0`, then `e_X -> ±[1, 0, 0]` with a sign that
//! flips with the sign of `x_v`), and for a level camera (`y_v -> inf`).
//!
//! What is built here instead: `e_Z` = the unit vertical towards the floor (as
//! in eq. 1); `e_X` = the camera's x axis made orthogonal to `e_Z` by
//! Gram-Schmidt, `(x - (x.e_Z) e_Z)/|.|`; `e_Y = e_Z x e_X`, which is the sign
//! choice giving det(R_g) = +1. This has eq. 1's intent (e_X horizontal and
//! along the image's x direction, e_Y horizontal, e_Z vertical) and is exact
//! and continuous for every camera with |roll| < 90 degrees. For a camera
//! without roll it equals eq. 1 in the limit `x_v -> 0-` exactly; otherwise it
//! differs from eq. 1 only by a rotation about e_Z (a yaw of the top-down
//! frame: eq. 1's e_X lies in the camera's x-z plane, this one is the
//! horizontal projection of the camera's x axis), which the similarity
//! transformation's angle phi absorbs.
//!
//! Note on handedness: with e_Z pointing down, (X_g, Y_g) seen from above
//! (z up, as the LiDAR frame) is a mirror image: for a camera looking along
//! the LiDAR's x axis, X_g = -y_l and Y_g = -x_l. The alignment's 2D map from
//! top-down to LiDAR coordinates (`x_l = d M p_g + o`) therefore has det(M) =
//! -1 for an upright LiDAR and +1 for a mirrored one.

use nalgebra::{Matrix2, Matrix3, Point2, Vector2, Vector3};

use crate::camera::Intrinsics;

/// The top-down rotation and homography (eq. 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopDown {
    /// Rotation from the camera frame to the top-down frame, rows e_X, e_Y, e_Z.
    pub r_g: Matrix3<f64>,
    /// `R_g K^-1`: image pixels (homogeneous) to top-down rays.
    pub h_g: Matrix3<f64>,
}

impl TopDown {
    /// From the vertical direction in the camera frame (either sign).
    /// Returns `None` if the vertical is (nearly) the camera's x axis.
    pub fn from_vertical(intr: &Intrinsics, vertical: &Vector3<f64>) -> Option<Self> {
        let n = vertical.try_normalize(1e-12)?;
        let e_z = if n.y < 0.0 { -n } else { n };
        let x = Vector3::x();
        let e_x = (x - e_z * x.dot(&e_z)).try_normalize(1e-6)?;
        let e_y = e_z.cross(&e_x);
        let r_g = Matrix3::from_rows(&[e_x.transpose(), e_y.transpose(), e_z.transpose()]);
        Some(Self {
            r_g,
            h_g: r_g * intr.k_inv(),
        })
    }

    /// From the vertical vanishing point, homogeneous pixels: `n_v ∝ K^-1 p_v`.
    pub fn from_vp(intr: &Intrinsics, vp: &Vector3<f64>) -> Option<Self> {
        Self::from_vertical(intr, &(intr.k_inv() * vp))
    }

    /// e_X (camera frame).
    pub fn e_x(&self) -> Vector3<f64> {
        self.r_g.row(0).transpose()
    }

    /// e_Y (camera frame).
    pub fn e_y(&self) -> Vector3<f64> {
        self.r_g.row(1).transpose()
    }

    /// e_Z, the vertical towards the floor (camera frame).
    pub fn e_z(&self) -> Vector3<f64> {
        self.r_g.row(2).transpose()
    }

    /// Top-down point of a pixel: `p_g = (h1.p / h3.p, h2.p / h3.p)` with h_n
    /// the rows of H_g. A floor point at camera height d is at `d p_g` (metres)
    /// horizontally from the camera. `None` for pixels at or above the horizon.
    pub fn to_topdown(&self, px: &Point2<f64>) -> Option<Point2<f64>> {
        let q = self.h_g * Vector3::new(px.x, px.y, 1.0);
        if q.z <= 1e-12 {
            return None;
        }
        Some(Point2::new(q.x / q.z, q.y / q.z))
    }

    /// The pixel of a top-down point (inverse of [`Self::to_topdown`]), or `None`
    /// if it is behind the camera.
    pub fn from_topdown(&self, intr: &Intrinsics, pg: &Point2<f64>) -> Option<Point2<f64>> {
        let ray = self.r_g.transpose() * Vector3::new(pg.x, pg.y, 1.0);
        intr.project(&ray)
    }
}

/// The floor homography from image i pixels to image j pixels for a motion
/// x_j = R^l x_i + t^l of static points in the LiDAR frame and an alignment
/// `x_l = d M p_g + o` (M = R_phi, or R_phi times a mirror, see the module
/// doc). Top-down points move by `p_gj = M^-1 R^l M p_gi + M^-1 (R^l o + t^l
/// - o) / d` (eq. 3 with M for R_phi), so `H = H_g^-1 A H_g`.
/// `None` if M or H_g is singular or d is not positive.
pub fn floor_homography(
    td: &TopDown,
    r_l: &Matrix2<f64>,
    t_l: &Vector2<f64>,
    d: f64,
    m: &Matrix2<f64>,
    o: &Vector2<f64>,
) -> Option<Matrix3<f64>> {
    if d <= 0.0 {
        return None;
    }
    let mi = m.try_inverse()?;
    let lin = mi * r_l * m;
    let tr = mi * (r_l * o + t_l - o) / d;
    let a = Matrix3::new(
        lin[(0, 0)],
        lin[(0, 1)],
        tr.x,
        lin[(1, 0)],
        lin[(1, 1)],
        tr.y,
        0.0,
        0.0,
        1.0,
    );
    let hgi = td.h_g.try_inverse()?;
    Some(hgi * a * td.h_g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// Camera pitched down by `tilt` and rolled by `roll` (degrees): the
    /// vertical (down) direction in its frame.
    fn down(tilt: f64, roll: f64) -> Vector3<f64> {
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), roll.to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), tilt.to_radians());
        r * Vector3::y()
    }

    #[test]
    fn proper_rotation_with_floor_axis() {
        let k = Intrinsics::paper_dataset();
        for (t, r) in [
            (0.0, 0.0),
            (20.0, 0.0),
            (20.0, 3.0),
            (35.0, -7.0),
            (0.0, 10.0),
        ] {
            let td = TopDown::from_vertical(&k, &down(t, r)).expect("valid");
            assert!((td.r_g.determinant() - 1.0).abs() < 1e-12);
            assert!((td.r_g * td.r_g.transpose() - Matrix3::identity()).norm() < 1e-12);
            assert!((td.e_z() - down(t, r)).norm() < 1e-12);
            assert!(td.e_x().x > 0.0);
            // Same result from the vanishing point, and with the opposite sign.
            let td2 = TopDown::from_vp(&k, &(-(k.k() * down(t, r)))).expect("valid");
            assert!((td2.r_g - td.r_g).norm() < 1e-9);
        }
    }

    #[test]
    fn matches_eq1_with_roll() {
        // Eq. 1 as printed, for x_v != 0; ours differs by a yaw about e_Z only.
        let k = Intrinsics::paper_dataset();
        let v = down(25.0, 4.0);
        let td = TopDown::from_vertical(&k, &v).expect("valid");
        let (xv, yv) = (v.x / v.z, v.y / v.z);
        let ex = Vector3::new(-1.0 / xv, 0.0, 1.0).normalize();
        let ey = Vector3::new(xv, -(xv * xv + 1.0) / yv, 1.0).normalize();
        assert!(ex.dot(&td.e_z()).abs() < 1e-12);
        assert!(ey.dot(&td.e_z()).abs() < 1e-12);
        assert!(ex.dot(&ey).abs() < 1e-12);
        // Both e_X lie in the horizontal plane: a yaw relates them.
        let yaw = ex.dot(&td.e_x()).abs();
        assert!(yaw > 0.99 && yaw <= 1.0);
    }

    #[test]
    fn floor_point_round_trip_and_metric_scale() {
        let k = Intrinsics::paper_dataset();
        let v = down(30.0, 2.0);
        let td = TopDown::from_vertical(&k, &v).expect("valid");
        // A floor point 1.2 m below the camera: its top-down coordinates times
        // the height give its horizontal offset.
        let d = 1.2;
        let horiz = td.e_x() * 0.4 + td.e_y() * -2.0;
        let p = horiz + td.e_z() * d;
        let px = k.project(&p).expect("in front");
        let pg = td.to_topdown(&px).expect("below horizon");
        assert!((pg.x * d - 0.4).abs() < 1e-9 && (pg.y * d + 2.0).abs() < 1e-9);
        let back = td.from_topdown(&k, &pg).expect("in front");
        assert!((back - px).norm() < 1e-9);
    }

    #[test]
    fn floor_homography_moves_floor_points() {
        let k = Intrinsics::paper_dataset();
        let td = TopDown::from_vertical(&k, &down(30.0, 1.0)).expect("valid");
        let d = 0.8;
        let m = Matrix2::new(0.0, -1.0, -1.0, 0.0);
        let o = Vector2::new(0.1, -0.05);
        let th = 0.2f64;
        let r_l = Matrix2::new(th.cos(), -th.sin(), th.sin(), th.cos());
        let t_l = Vector2::new(-0.15, 0.03);
        let h = floor_homography(&td, &r_l, &t_l, d, &m, &o).expect("valid");
        let px = Point2::new(900.0, 900.0);
        let pg = td.to_topdown(&px).expect("floor");
        let xl = m * pg.coords * d + o;
        let xj = r_l * xl + t_l;
        let pgj = m.try_inverse().expect("invertible") * (xj - o) / d;
        let expect = td.from_topdown(&k, &Point2::from(pgj)).expect("visible");
        let q = h * Vector3::new(px.x, px.y, 1.0);
        assert!((Point2::new(q.x / q.z, q.y / q.z) - expect).norm() < 1e-6);
    }
}
