//! The top-down view of eq. 1 seen from above (the *above view* `q`).
//!
//! `X_g = R_g K^-1 p~` and `p_g = (X_g/Z_g, Y_g/Z_g)` (the paper's `H_g`); for a
//! floor point `Z_g` is the camera height `d`, so `d p_g` is metric. With `e_Z`
//! pointing down, a det(+1) `R_g` (eq. 1's right-hand rule) has `(e_X, e_Y)`
//! clockwise seen from above; the above view `q = D p_g` undoes that
//! (`D = diag(1,-1)` for det > 0, `I` for det < 0), so that `q` and the world
//! share one handedness and eq. 2 is a proper similarity.

use crate::camera::Intrinsics;
use nalgebra::{Matrix3, Point2, Vector2, Vector3};

/// Pixel <-> above-view mapping for one `R_g`.
#[derive(Debug, Clone, Copy)]
pub struct TopDown {
    /// `D R_g K^-1`.
    h: Matrix3<f64>,
    /// Its inverse.
    h_inv: Matrix3<f64>,
}

/// +1 if `R_g` is a proper rotation, -1 if it is a reflection.
pub fn r_g_sign(r_g: &Matrix3<f64>) -> f64 {
    if r_g.determinant() >= 0.0 {
        1.0
    } else {
        -1.0
    }
}

/// The flip `D` as a 3x3 (acting on `X_g`).
pub fn d_flip(r_g: &Matrix3<f64>) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -r_g_sign(r_g), 1.0))
}

impl TopDown {
    /// The mapping for a camera and a top-down rotation.
    pub fn new(k: &Intrinsics, r_g: &Matrix3<f64>) -> Self {
        let h = d_flip(r_g) * r_g * k.k_inv();
        let h_inv = h
            .try_inverse()
            .unwrap_or_else(|| k.k() * r_g.transpose() * d_flip(r_g));
        Self { h, h_inv }
    }

    /// The above-view point of a pixel; `None` at or above the horizon (the
    /// ray never meets the floor in front of the camera).
    #[inline]
    pub fn to_q(&self, px: &Point2<f64>) -> Option<Vector2<f64>> {
        let x = self.h * Vector3::new(px.x, px.y, 1.0);
        if x.z <= 1e-6 {
            return None;
        }
        Some(Vector2::new(x.x / x.z, x.y / x.z))
    }

    /// The pixel of an above-view point (a floor point in front of the camera).
    #[inline]
    pub fn to_px(&self, q: &Vector2<f64>) -> Option<Point2<f64>> {
        let y = self.h_inv * Vector3::new(q.x, q.y, 1.0);
        if y.z <= 1e-9 {
            return None;
        }
        Some(Point2::new(y.x / y.z, y.y / y.z))
    }
}
