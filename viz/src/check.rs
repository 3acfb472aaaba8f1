//! The calibration check of a live keyframe: its image with the LiDAR
//! points of its scan drawn where they meet the floor (the walls' feet),
//! through the alignment the pose carries, coloured by range, and the floor
//! plan's walls drawn at the floor (the ground-wall boundary). The drawing
//! is `layoutctl run`'s ([`layoutd::offline::calibration_check::picture`]);
//! this module gathers its inputs from the published messages and makes a
//! JPEG of it.

use foxglove::messages::CompressedImage;
use image::codecs::jpeg::JpegEncoder;
use image::{imageops, ExtendedColorType, RgbImage};
use layoutd::offline::Gray;
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::geometry::Se2;
use layoutd_ipc::{AlignedPose, LidarSample, Wall, SAMPLE_FLAG_NO_RETURN};
use layoutd_record::foxglove::{camera_in_map, timestamp};
use nalgebra::Point2;

/// Topic of the calibration check.
pub const TOPIC_CHECK: &str = "/calibration/check";

/// The scan's returns as points in the LiDAR frame (no-return samples left out).
pub fn scan_points(samples: &[LidarSample]) -> Vec<Point2<f64>> {
    samples
        .iter()
        .filter(|s| s.flags & SAMPLE_FLAG_NO_RETURN == 0 && s.range_m > 0.0)
        .filter(|s| s.angle_rad.is_finite() && s.range_m.is_finite())
        .map(|s| {
            let (a, r) = (f64::from(s.angle_rad), f64::from(s.range_m));
            Point2::new(r * a.cos(), r * a.sin())
        })
        .collect()
}

/// The floor plan's walls as segments in the map frame.
pub fn wall_segments(walls: &[Wall]) -> Vec<(Point2<f64>, Point2<f64>)> {
    walls
        .iter()
        .map(|w| (Point2::new(w.a[0], w.a[1]), Point2::new(w.b[0], w.b[1])))
        .collect()
}

/// The picture of a keyframe: `frame` (the one the daemon paired with it),
/// `pose` (its published pose: the LiDAR pose un-mirrored and, while the
/// alignment is valid, the camera pose), `samples` (its scan), `walls` (the
/// latest floor plan), `mirrored` (the status' handedness), `intrinsics`
/// (the config's, scaled to the frame). None while the alignment is not
/// valid: there is no camera pose to project with.
pub fn picture(
    frame: &Gray,
    pose: &AlignedPose,
    samples: &[LidarSample],
    walls: &[(Point2<f64>, Point2<f64>)],
    mirrored: bool,
    intrinsics: &Intrinsics,
) -> Option<RgbImage> {
    let t_world_cam = camera_in_map(pose)?;
    if frame.width == 0 || frame.height == 0 || intrinsics.width == 0 || intrinsics.height == 0 {
        return None;
    }
    let k = if (frame.width, frame.height) == (intrinsics.width, intrinsics.height) {
        *intrinsics
    } else {
        intrinsics.scaled(frame.width, frame.height)
    };
    let [x, y, theta] = pose.lidar_pose;
    Some(layoutd::offline::calibration_check::picture(
        &frame.pixels,
        frame.width,
        frame.height,
        &k,
        &t_world_cam,
        &Se2::new(x, y, theta),
        mirrored,
        &scan_points(samples),
        walls,
    ))
}

/// `img` as a Foxglove JPEG image in the camera frame, at most `max_width`
/// wide (scaled keeping the aspect).
pub fn jpeg(
    img: &RgbImage,
    max_width: Option<u32>,
    quality: u8,
    unix_ns: u64,
) -> Result<CompressedImage, image::ImageError> {
    let scaled;
    let img = match max_width {
        Some(w) if w > 0 && w < img.width() => {
            let h = ((u64::from(img.height()) * u64::from(w)) / u64::from(img.width())).max(1);
            scaled = imageops::thumbnail(img, w, h as u32);
            &scaled
        }
        _ => img,
    };
    let mut data = Vec::new();
    JpegEncoder::new_with_quality(&mut data, quality.clamp(1, 100)).encode(
        img.as_raw(),
        img.width(),
        img.height(),
        ExtendedColorType::Rgb8,
    )?;
    Ok(CompressedImage {
        timestamp: Some(timestamp(unix_ns)),
        frame_id: "camera".into(),
        data: data.into(),
        format: "jpeg".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_picture_without_a_valid_alignment_and_a_jpeg_of_the_width_asked() {
        let frame = Gray {
            stamp: 0,
            width: 64,
            height: 48,
            pixels: vec![100; 64 * 48],
        };
        let k = Intrinsics {
            fx: 50.0,
            fy: 50.0,
            cx: 31.5,
            cy: 23.5,
            skew: 0.0,
            width: 64,
            height: 48,
        };
        let pose = AlignedPose::default();
        assert!(picture(&frame, &pose, &[], &[], false, &k).is_none());
        // A camera at the LiDAR, 1 m up, looking down at the floor (OpenCV
        // axes: z down into the floor, x along map x, y along -map y).
        let pose = AlignedPose {
            camera_valid: 1,
            camera_position: [0.0, 0.0, 1.0],
            camera_orientation: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let sample = LidarSample {
            angle_rad: 0.0,
            range_m: 0.2,
            ..Default::default()
        };
        let img = picture(&frame, &pose, &[sample], &[], false, &k).expect("a picture");
        // The point 0.2 m along x, 1 m below the camera: u = cx + 50 * 0.2.
        let near = layoutd::offline::calibration_check::range_color(f64::from(0.2f32));
        assert_eq!(img.get_pixel(42, 24).0, near);
        assert_eq!(img.get_pixel(0, 0).0, [100, 100, 100]);
        let j = jpeg(&img, Some(32), 80, 1_500_000_000).expect("jpeg");
        assert_eq!(j.format, "jpeg");
        let back = image::load_from_memory(&j.data).expect("decodes");
        assert_eq!((back.width(), back.height()), (32, 24));
    }
}
