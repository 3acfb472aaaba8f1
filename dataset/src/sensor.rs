//! The sensor sample types shared by every crate.

use nalgebra::Point2;

/// One LiDAR return as recorded: counter-clockwise angle (rad) in [0, 2pi),
/// range (m), quality (0-255 as the device reports it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Return {
    /// Angle in radians, counter-clockwise from x, in [0, 2pi).
    pub angle: f64,
    /// Range in metres.
    pub range: f64,
    /// Device quality value.
    pub quality: u8,
}

impl Return {
    /// The return as a point in the LiDAR frame: (r cos a, r sin a).
    pub fn point(&self) -> Point2<f64> {
        Point2::new(self.range * self.angle.cos(), self.range * self.angle.sin())
    }
}
