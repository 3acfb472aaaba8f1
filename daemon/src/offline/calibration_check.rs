//! The calibration check: a keyframe's image with the LiDAR points of its
//! scan drawn where they meet the floor, through the current alignment,
//! and the floor plan's walls drawn at the floor (the ground-wall
//! boundary), so that a person sees at a glance whether the alignment
//! holds: the dots and the line sit on the walls' feet in the image when it
//! does.
//!
//! A LiDAR point `(x, y)` (mirrored: `(x, -y)`, docs/design.md §4.4) goes
//! into the world with the keyframe's un-mirrored LiDAR pose, at `z = 0`
//! (the floor: walls are vertical, so the wall's foot is beneath the LiDAR
//! return, as the paper projects it), then into the image with the camera
//! pose `T_world_cam` (OpenCV axes) and the intrinsics `K`. Dots are
//! coloured by range (red near, through green, to blue at 8 m and beyond).

use image::{Rgb, RgbImage};
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::geometry::Se2;
use nalgebra::{Isometry3, Point2, Point3};

/// The pixel of a world point, when it is in front of the camera and in
/// the image.
fn project(k: &Intrinsics, t_world_cam: &Isometry3<f64>, p: Point3<f64>) -> Option<(i64, i64)> {
    let c = t_world_cam.inverse_transform_point(&p);
    if c.z <= 1e-3 {
        return None;
    }
    let (x, y) = (c.x / c.z, c.y / c.z);
    let u = k.fx * x + k.skew * y + k.cx;
    let v = k.fy * y + k.cy;
    let inside = u >= 0.0 && v >= 0.0 && u < f64::from(k.width) && v < f64::from(k.height);
    inside.then(|| (u.round() as i64, v.round() as i64))
}

fn dot(img: &mut RgbImage, (u, v): (i64, i64), r: i64, c: [u8; 3]) {
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    for y in (v - r).max(0)..=(v + r).min(h - 1) {
        for x in (u - r).max(0)..=(u + r).min(w - 1) {
            img.put_pixel(x as u32, y as u32, Rgb(c));
        }
    }
}

/// Red (near) to green to blue (8 m and beyond).
pub fn range_color(range_m: f64) -> [u8; 3] {
    let t = (range_m / 8.0).clamp(0.0, 1.0);
    let r = (255.0 * (1.0 - 2.0 * t).max(0.0)) as u8;
    let g = (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8;
    let b = (255.0 * (2.0 * t - 1.0).max(0.0)) as u8;
    [r, g, b]
}

/// The picture (see the module doc). `gray` is `w x h` (the intrinsics'
/// size), `points` the keyframe's LiDAR points in the LiDAR frame, `walls`
/// the floor plan's segments in the world frame.
#[allow(clippy::too_many_arguments)]
pub fn picture(
    gray: &[u8],
    w: u32,
    h: u32,
    k: &Intrinsics,
    t_world_cam: &Isometry3<f64>,
    lidar_pose: &Se2,
    mirrored: bool,
    points: &[Point2<f64>],
    walls: &[(Point2<f64>, Point2<f64>)],
) -> RgbImage {
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let g = gray
            .get(y as usize * w as usize + x as usize)
            .copied()
            .unwrap_or(0);
        Rgb([g, g, g])
    });
    let r = i64::from((w / 400).max(1));
    // The ground-wall boundary first, the points over it.
    for (a, b) in walls {
        let len = (b - a).norm();
        let n = ((len / 0.01).ceil() as usize).clamp(1, 20_000);
        for i in 0..=n {
            let p = a + (b - a) * (i as f64 / n as f64);
            if let Some(px) = project(k, t_world_cam, Point3::new(p.x, p.y, 0.0)) {
                dot(&mut img, px, r, [255, 230, 0]);
            }
        }
    }
    for q in points {
        let local = Point2::new(q.x, if mirrored { -q.y } else { q.y });
        let p = lidar_pose.apply(local);
        if let Some(px) = project(k, t_world_cam, Point3::new(p.x, p.y, 0.0)) {
            dot(&mut img, px, r + 1, range_color(q.coords.norm()));
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};

    /// A camera 1 m up looking along the world x axis, tilted down 30 deg: a
    /// floor point ahead of it lands below the image centre, on the centre
    /// column; a point behind it is not drawn.
    #[test]
    fn a_floor_point_ahead_projects_below_the_centre() {
        let k = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 99.5,
            cy: 99.5,
            skew: 0.0,
            width: 200,
            height: 200,
        };
        // OpenCV axes (x right, y down, z forward) to the world (x forward, z up).
        let level = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let tilt = Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), -30f64.to_radians());
        let r = Rotation3::from_matrix_unchecked(level) * tilt;
        let t = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_rotation_matrix(&r),
        );
        // The floor point the optical axis meets: 1 / tan 30 deg ahead.
        let ahead = 1.0 / 30f64.to_radians().tan();
        let (u, v) = project(&k, &t, Point3::new(ahead, 0.0, 0.0)).expect("in view");
        assert_eq!((u, v), (100, 100));
        let (u2, v2) = project(&k, &t, Point3::new(ahead * 0.8, 0.0, 0.0)).expect("in view");
        assert_eq!(u2, 100);
        assert!(v2 > v, "nearer is lower in the image");
        assert!(project(&k, &t, Point3::new(-1.0, 0.0, 0.0)).is_none());
        let img = picture(
            &vec![10; 200 * 200],
            200,
            200,
            &k,
            &t,
            &Se2::new(ahead, 0.0, 0.0),
            false,
            &[Point2::new(0.0, 0.0)],
            &[],
        );
        assert_eq!(img.get_pixel(100, 100).0, range_color(0.0));
        assert_eq!(img.get_pixel(0, 0).0, [10, 10, 10]);
    }
}
