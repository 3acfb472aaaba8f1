//! The pinhole camera model (OpenCV convention: x right, y down, z forward).

use nalgebra::{Matrix3, Point2, Vector3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels. Images are already undistorted.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Skew (K[0][1]), pixels.
    pub skew: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl Intrinsics {
    /// The paper dataset's camera (see the data README), 1920x1080.
    pub const fn paper_dataset() -> Self {
        Self {
            fx: 1064.2,
            fy: 1066.2,
            cx: 982.2,
            cy: 519.8,
            skew: -4.0,
            width: 1920,
            height: 1080,
        }
    }

    /// The intrinsic matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, self.skew, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0,
        )
    }

    /// K^-1 in closed form (K is upper triangular).
    pub fn k_inv(&self) -> Matrix3<f64> {
        let (fx, fy, s, cx, cy) = (self.fx, self.fy, self.skew, self.cx, self.cy);
        Matrix3::new(
            1.0 / fx,
            -s / (fx * fy),
            (s * cy - cx * fy) / (fx * fy),
            0.0,
            1.0 / fy,
            -cy / fy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Projects a point in the camera frame; `None` behind the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Point2<f64>> {
        if p.z <= 1e-9 {
            return None;
        }
        let x = p.x / p.z;
        let y = p.y / p.z;
        Some(Point2::new(
            self.fx * x + self.skew * y + self.cx,
            self.fy * y + self.cy,
        ))
    }

    /// The ray (z = 1) through a pixel.
    pub fn unproject(&self, px: &Point2<f64>) -> Vector3<f64> {
        self.k_inv() * Vector3::new(px.x, px.y, 1.0)
    }

    /// The same camera at another image size (e.g. 2/3 for the GT labels).
    pub fn scaled(&self, width: u32, height: u32) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        // Pixel centres: x' + 0.5 = s (x + 0.5).
        Self {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            skew: self.skew * sx,
            width,
            height,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn k_inv_is_inverse() {
        let c = Intrinsics::paper_dataset();
        let i = c.k() * c.k_inv();
        assert!((i - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn project_unproject_round_trip() {
        let c = Intrinsics::paper_dataset();
        let p = Vector3::new(0.3, -0.2, 2.0);
        let px = c.project(&p).expect("in front");
        let r = c.unproject(&px) * 2.0;
        assert!((r - p).norm() < 1e-9);
    }
}
