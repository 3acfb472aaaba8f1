//! The one encoding of layoutd's messages into Foxglove's published schemas
//! (protobuf, from the `foxglove` crate without its server features), used
//! by the recorder and by a live view.
//!
//! | layoutd message | topic | schema | frame |
//! |---|---|---|---|
//! | scan | `/lidar/points` | `foxglove.PointCloud` (x, y, z, intensity, range: float32) | `lidar` |
//! | frame | `/camera/image/compressed`, `/camera/calibration` | `foxglove.CompressedImage` (JPEG), `foxglove.CameraCalibration` | `camera` |
//! | pose | `/tf` | `foxglove.FrameTransforms`: `map` -> `lidar` (the pose), `lidar` -> `camera` (the extrinsic, only while `camera_valid`) | |
//! | layout | `/layout/scene` | `foxglove.SceneUpdate`: walls (line list), floor region (line loop), corners (spheres) | `map` |
//! | labels | `/camera/labels` | `foxglove.RawImage` (rgb8, a colour per wall id, floor gray, unknown black) | `camera` |
//! | alignment | `/alignment/status` | JSON (`jsonschema`) | |
//!
//! A scan is a point cloud, not a `LaserScan`, because RPLIDAR samples are
//! not equally spaced in angle. Points are `(r cos a, r sin a, 0)` with the
//! scan's counter-clockwise angles (docs/design.md §4.2). The map frame is
//! the outputs' world frame: poses, the camera pose and the layout are all
//! in it (§4.3), so `lidar -> camera` is `T_map_lidar^-1 T_map_camera`.

use std::borrow::Cow;

use foxglove::messages::{
    line_primitive, packed_element_field::NumericType, CameraCalibration, Color, CompressedImage,
    FrameTransform, FrameTransforms, LinePrimitive, PackedElementField, Point3, PointCloud, Pose,
    Quaternion, RawImage, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3,
};
use foxglove::Encode;
use image::codecs::jpeg::JpegEncoder;
use image::{imageops, ExtendedColorType, GrayImage, ImageBuffer, Rgb};
use layoutd_ipc::{
    AlignedPose, AlignmentStatus, FrameHeader, LabelsHeader, Layout, LidarSample, FOURCC_GREY,
    FOURCC_RGB3, FOURCC_YUYV, MAX_CORNERS, MAX_REGION_VERTICES, MAX_WALLS, SAMPLE_FLAG_NO_RETURN,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3 as V3};
use thiserror::Error;

use crate::raw::Message;
use crate::writer::SchemaDef;

/// Topic of the point clouds.
pub const TOPIC_POINTS: &str = "/lidar/points";
/// Topic of the JPEG images.
pub const TOPIC_IMAGE: &str = "/camera/image/compressed";
/// Topic of the camera calibration.
pub const TOPIC_CALIBRATION: &str = "/camera/calibration";
/// Topic of the transforms.
pub const TOPIC_TF: &str = "/tf";
/// Topic of the floor plan.
pub const TOPIC_SCENE: &str = "/layout/scene";
/// Topic of the segmentation image.
pub const TOPIC_LABELS: &str = "/camera/labels";
/// Topic of the alignment status (JSON).
pub const TOPIC_STATUS: &str = "/alignment/status";

/// Encoding failures (a frame that cannot be an image).
#[derive(Debug, Error)]
pub enum EncodeError {
    /// The frame's header does not match its payload, or its format is unknown.
    #[error("frame {sequence}: {reason}")]
    Frame {
        /// The frame's sequence number.
        sequence: u64,
        /// Why.
        reason: String,
    },
    /// JPEG encoding failed.
    #[error("frame {sequence}: JPEG: {source}")]
    Jpeg {
        /// The frame's sequence number.
        sequence: u64,
        /// Why.
        source: image::ImageError,
    },
    /// Protobuf encoding failed.
    #[error("{topic}: {reason}")]
    Protobuf {
        /// Topic.
        topic: &'static str,
        /// Why.
        reason: String,
    },
}

/// Pinhole intrinsics of the camera at `width` x `height` (the config's
/// `[daemon.intrinsics]`); scaled to the images actually sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length x, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// Skew.
    pub skew: f64,
    /// Width they are for.
    pub width: u32,
    /// Height they are for.
    pub height: u32,
}

impl Intrinsics {
    /// Scaled to `w` x `h` (OpenCV pixel centres at integers).
    pub fn scaled(&self, w: u32, h: u32) -> Self {
        let sx = f64::from(w) / f64::from(self.width.max(1));
        let sy = f64::from(h) / f64::from(self.height.max(1));
        Self {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            skew: self.skew * sx,
            width: w,
            height: h,
        }
    }
}

/// What the encoder makes.
#[derive(Debug, Clone, PartialEq)]
pub struct FoxgloveOptions {
    /// JPEG images at most this wide (scaled down keeping the aspect); None:
    /// the frame's own size.
    pub image_width: Option<u32>,
    /// JPEG quality, 1-100.
    pub jpeg_quality: u8,
    /// Intrinsics for `/camera/calibration` (none: no calibration channel).
    pub intrinsics: Option<Intrinsics>,
}

impl Default for FoxgloveOptions {
    fn default() -> Self {
        Self {
            image_width: Some(640),
            jpeg_quality: 80,
            intrinsics: None,
        }
    }
}

/// One encoded message.
#[derive(Debug, Clone, PartialEq)]
pub struct Encoded {
    /// Topic.
    pub topic: &'static str,
    /// Its schema.
    pub schema: SchemaDef,
    /// Message encoding (`protobuf` or `json`).
    pub encoding: &'static str,
    /// The message.
    pub data: Vec<u8>,
}

fn schema_of<T: Encode>() -> SchemaDef {
    match T::get_schema() {
        Some(s) => SchemaDef {
            name: s.name,
            encoding: s.encoding,
            data: s.data,
        },
        None => SchemaDef {
            name: String::new(),
            encoding: String::new(),
            data: Cow::Borrowed(&[]),
        },
    }
}

fn encode<T: Encode>(topic: &'static str, m: &T) -> Result<Encoded, EncodeError> {
    let mut data = Vec::with_capacity(m.encoded_len().unwrap_or(256));
    m.encode(&mut data).map_err(|e| EncodeError::Protobuf {
        topic,
        reason: e.to_string(),
    })?;
    Ok(Encoded {
        topic,
        schema: schema_of::<T>(),
        encoding: "protobuf",
        data,
    })
}

/// Every Foxglove channel of this encoding as (topic, schema, message
/// encoding), so that a live server can advertise them all before the
/// first message arrives.
pub fn channels() -> Vec<(&'static str, SchemaDef, &'static str)> {
    vec![
        (TOPIC_POINTS, schema_of::<PointCloud>(), "protobuf"),
        (TOPIC_IMAGE, schema_of::<CompressedImage>(), "protobuf"),
        (
            TOPIC_CALIBRATION,
            schema_of::<CameraCalibration>(),
            "protobuf",
        ),
        (TOPIC_TF, schema_of::<FrameTransforms>(), "protobuf"),
        (TOPIC_SCENE, schema_of::<SceneUpdate>(), "protobuf"),
        (TOPIC_LABELS, schema_of::<RawImage>(), "protobuf"),
        (TOPIC_STATUS, status_schema(), "json"),
    ]
}

/// Unix ns as a Foxglove timestamp.
pub fn timestamp(unix_ns: u64) -> Timestamp {
    let sec = (unix_ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32;
    Timestamp::new(sec, (unix_ns % 1_000_000_000) as u32)
}

/// The encoder. Stateless but for its options: every message encodes on
/// its own.
#[derive(Debug, Clone)]
pub struct FoxgloveEncoder {
    options: FoxgloveOptions,
}

impl FoxgloveEncoder {
    /// An encoder with these options.
    pub fn new(options: FoxgloveOptions) -> Self {
        Self { options }
    }

    /// Encodes `msg` (stamped `unix_ns`, its log time) into its Foxglove
    /// messages. Frames cost a JPEG encoding: the caller decides which
    /// frames to pass (keyframes only, for instance).
    pub fn encode(&self, msg: &Message, unix_ns: u64) -> Result<Vec<Encoded>, EncodeError> {
        let ts = timestamp(unix_ns);
        Ok(match msg {
            Message::Scan { samples, .. } => vec![encode(TOPIC_POINTS, &point_cloud(samples, ts))?],
            Message::Frame { header, pixels } => self.frame(header, pixels, ts)?,
            Message::Pose(p) => vec![encode(TOPIC_TF, &transforms(p, ts))?],
            Message::Layout(l) => vec![encode(TOPIC_SCENE, &scene(l, ts))?],
            Message::Labels { header, pixels } => {
                vec![encode(TOPIC_LABELS, &labels(header, pixels, ts))?]
            }
            Message::Alignment(s) => vec![Encoded {
                topic: TOPIC_STATUS,
                schema: status_schema(),
                encoding: "json",
                data: status_json(s).to_string().into_bytes(),
            }],
        })
    }

    fn frame(
        &self,
        h: &FrameHeader,
        pixels: &[u8],
        ts: Timestamp,
    ) -> Result<Vec<Encoded>, EncodeError> {
        let bad = |reason: String| EncodeError::Frame {
            sequence: h.sequence,
            reason,
        };
        let (w, ht, stride) = (h.width as usize, h.height as usize, h.stride as usize);
        let bpp = match h.fourcc {
            FOURCC_GREY => 1,
            FOURCC_YUYV => 2,
            FOURCC_RGB3 => 3,
            other => {
                return Err(bad(format!(
                    "pixel format {:?} is not GREY, YUYV or RGB3",
                    String::from_utf8_lossy(&other.to_le_bytes())
                )))
            }
        };
        if w == 0 || ht == 0 || stride < w * bpp || pixels.len() < stride * (ht - 1) + w * bpp {
            return Err(bad(format!(
                "{w}x{ht} stride {stride} does not fit its {} bytes",
                pixels.len()
            )));
        }
        let (out_w, out_h) = match self.options.image_width {
            Some(max) if (max as usize) < w && max > 0 => {
                let oh = ((ht as u64 * u64::from(max)) / w as u64).max(1) as u32;
                (max, oh)
            }
            _ => (w as u32, ht as u32),
        };
        let mut jpeg = Vec::new();
        let mut enc =
            JpegEncoder::new_with_quality(&mut jpeg, self.options.jpeg_quality.clamp(1, 100));
        let jpeg_err = |source| EncodeError::Jpeg {
            sequence: h.sequence,
            source,
        };
        if bpp == 3 {
            let mut rgb = Vec::with_capacity(w * ht * 3);
            for row in pixels.chunks(stride).take(ht) {
                rgb.extend_from_slice(&row[..3 * w]);
            }
            let img: ImageBuffer<Rgb<u8>, Vec<u8>> =
                ImageBuffer::from_raw(w as u32, ht as u32, rgb)
                    .ok_or_else(|| bad("RGB buffer size".into()))?;
            let img = if (out_w, out_h) != (w as u32, ht as u32) {
                imageops::thumbnail(&img, out_w, out_h)
            } else {
                img
            };
            enc.encode(img.as_raw(), out_w, out_h, ExtendedColorType::Rgb8)
                .map_err(jpeg_err)?;
        } else {
            let mut gray = Vec::with_capacity(w * ht);
            for row in pixels.chunks(stride).take(ht) {
                if bpp == 1 {
                    gray.extend_from_slice(&row[..w]);
                } else {
                    // YUYV: the luma (the daemon sees frames the same way).
                    gray.extend(row[..2 * w].iter().step_by(2));
                }
            }
            let img = GrayImage::from_raw(w as u32, ht as u32, gray)
                .ok_or_else(|| bad("gray buffer size".into()))?;
            let img = if (out_w, out_h) != (w as u32, ht as u32) {
                imageops::thumbnail(&img, out_w, out_h)
            } else {
                img
            };
            enc.encode(img.as_raw(), out_w, out_h, ExtendedColorType::L8)
                .map_err(jpeg_err)?;
        }
        let mut out = vec![encode(
            TOPIC_IMAGE,
            &CompressedImage {
                timestamp: Some(ts),
                frame_id: "camera".into(),
                data: jpeg.into(),
                format: "jpeg".into(),
            },
        )?];
        if let Some(k) = self.options.intrinsics {
            out.push(encode(
                TOPIC_CALIBRATION,
                &calibration(&k.scaled(out_w, out_h), ts),
            )?);
        }
        Ok(out)
    }
}

/// A scan as a point cloud in the LiDAR frame (no-return samples left out).
pub fn point_cloud(samples: &[LidarSample], ts: Timestamp) -> PointCloud {
    const STRIDE: u32 = 20;
    let mut data = Vec::with_capacity(samples.len() * STRIDE as usize);
    for s in samples {
        if s.flags & SAMPLE_FLAG_NO_RETURN != 0
            || s.range_m.is_nan()
            || s.range_m <= 0.0
            || !s.angle_rad.is_finite()
        {
            continue;
        }
        let (sin, cos) = s.angle_rad.sin_cos();
        for v in [
            s.range_m * cos,
            s.range_m * sin,
            0.0,
            f32::from(s.quality),
            s.range_m,
        ] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let field = |name: &str, offset: u32| PackedElementField {
        name: name.into(),
        offset,
        r#type: NumericType::Float32 as i32,
    };
    PointCloud {
        timestamp: Some(ts),
        frame_id: "lidar".into(),
        pose: Some(identity_pose()),
        point_stride: STRIDE,
        fields: vec![
            field("x", 0),
            field("y", 4),
            field("z", 8),
            field("intensity", 12),
            field("range", 16),
        ],
        data: data.into(),
    }
}

fn identity_pose() -> Pose {
    Pose {
        position: Some(Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

fn frame_transform(parent: &str, child: &str, t: &Isometry3<f64>, ts: Timestamp) -> FrameTransform {
    let p = t.translation.vector;
    let q = t.rotation;
    FrameTransform {
        timestamp: Some(ts),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(Vector3 {
            x: p.x,
            y: p.y,
            z: p.z,
        }),
        rotation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

/// The LiDAR pose in the map (a rotation about z) as an isometry.
pub fn lidar_in_map(p: &AlignedPose) -> Isometry3<f64> {
    let [x, y, theta] = p.lidar_pose;
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_axis_angle(&V3::z_axis(), theta),
    )
}

/// The camera pose in the map (OpenCV camera axes), when valid.
pub fn camera_in_map(p: &AlignedPose) -> Option<Isometry3<f64>> {
    if p.camera_valid == 0 {
        return None;
    }
    let [qx, qy, qz, qw] = p.camera_orientation;
    let q = nalgebra::Quaternion::new(qw, qx, qy, qz);
    if q.norm().is_nan() || q.norm() <= 0.5 {
        return None;
    }
    let [x, y, z] = p.camera_position;
    Some(Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// `map -> lidar`, and `lidar -> camera` while the camera pose is valid.
pub fn transforms(p: &AlignedPose, ts: Timestamp) -> FrameTransforms {
    let lidar = lidar_in_map(p);
    let mut transforms = vec![frame_transform("map", "lidar", &lidar, ts)];
    if let Some(cam) = camera_in_map(p) {
        transforms.push(frame_transform(
            "lidar",
            "camera",
            &(lidar.inverse() * cam),
            ts,
        ));
    }
    FrameTransforms { transforms }
}

/// The intrinsics as a Foxglove calibration (undistorted images).
pub fn calibration(k: &Intrinsics, ts: Timestamp) -> CameraCalibration {
    CameraCalibration {
        timestamp: Some(ts),
        frame_id: "camera".into(),
        width: k.width,
        height: k.height,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![k.fx, k.skew, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            k.fx, k.skew, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

fn color(r: f64, g: f64, b: f64) -> Color {
    Color { r, g, b, a: 1.0 }
}

fn point(xy: [f64; 2], z: f64) -> Point3 {
    Point3 {
        x: xy[0],
        y: xy[1],
        z,
    }
}

/// The floor plan as one scene entity `layout` in the map frame (replacing
/// the previous one): walls as a line list, the floor region as a line
/// loop, corners as spheres.
pub fn scene(l: &Layout, ts: Timestamp) -> SceneUpdate {
    let walls = &l.walls[..(l.wall_count as usize).min(MAX_WALLS)];
    let corners = &l.corners[..(l.corner_count as usize).min(MAX_CORNERS)];
    let region = &l.region[..(l.region_count as usize).min(MAX_REGION_VERTICES)];
    let mut lines = vec![LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        pose: Some(identity_pose()),
        thickness: 0.04,
        scale_invariant: false,
        points: walls
            .iter()
            .flat_map(|w| [point(w.a, 0.0), point(w.b, 0.0)])
            .collect(),
        color: Some(color(0.95, 0.45, 0.1)),
        colors: Vec::new(),
        indices: Vec::new(),
    }];
    if region.len() >= 3 {
        lines.push(LinePrimitive {
            r#type: line_primitive::Type::LineLoop as i32,
            pose: Some(identity_pose()),
            thickness: 2.0,
            scale_invariant: true,
            points: region.iter().map(|p| point(*p, 0.0)).collect(),
            color: Some(color(0.2, 0.7, 0.3)),
            colors: Vec::new(),
            indices: Vec::new(),
        });
    }
    let spheres = corners
        .iter()
        .map(|c| SpherePrimitive {
            pose: Some(Pose {
                position: Some(Vector3 {
                    x: c[0],
                    y: c[1],
                    z: 0.0,
                }),
                orientation: Some(Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                }),
            }),
            size: Some(Vector3 {
                x: 0.1,
                y: 0.1,
                z: 0.1,
            }),
            color: Some(color(0.2, 0.4, 0.95)),
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(ts),
            frame_id: "map".into(),
            id: "layout".into(),
            lifetime: None,
            frame_locked: false,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres,
            cylinders: Vec::new(),
            lines,
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }],
    }
}

/// The colour of a label: floor gray, unknown black, a wall id a colour of
/// its own.
pub fn label_color(label: u8) -> [u8; 3] {
    match label {
        0 => [128, 128, 128],
        255 => [0, 0, 0],
        254 => [40, 40, 40],
        id => {
            // A fixed spread of hues (golden-ratio steps).
            let h = (f64::from(id) * 0.618_033_988_75).fract() * 6.0;
            let x = (1.0 - (h % 2.0 - 1.0).abs()) * 255.0;
            let (r, g, b) = match h as u32 {
                0 => (255.0, x, 0.0),
                1 => (x, 255.0, 0.0),
                2 => (0.0, 255.0, x),
                3 => (0.0, x, 255.0),
                4 => (x, 0.0, 255.0),
                _ => (255.0, 0.0, x),
            };
            [r as u8, g as u8, b as u8]
        }
    }
}

/// The segmentation as an rgb8 image.
pub fn labels(h: &LabelsHeader, pixels: &[u8], ts: Timestamp) -> RawImage {
    let n = (h.width as usize * h.height as usize).min(pixels.len());
    let mut data = Vec::with_capacity(n * 3);
    for &l in &pixels[..n] {
        data.extend_from_slice(&label_color(l));
    }
    RawImage {
        timestamp: Some(ts),
        frame_id: "camera".into(),
        width: h.width,
        height: h.height,
        encoding: "rgb8".into(),
        step: h.width * 3,
        data: data.into(),
    }
}

/// The alignment status as JSON (`layoutd_ipc::codes::alignment_json`, as
/// `layoutctl echo --json` writes it).
pub fn status_json(s: &AlignmentStatus) -> serde_json::Value {
    layoutd_ipc::codes::alignment_json(s)
}

/// The JSON schema of [`status_json`].
pub fn status_schema() -> SchemaDef {
    const SCHEMA: &str = r#"{"title":"layoutd.AlignmentStatus","type":"object","properties":{"state":{"type":"string","enum":["searching","tracking","realigning","lost","confirming","invalid"]},"reason":{"type":"string"},"keyframe_id":{"type":"integer"},"stamp_ns":{"type":"integer"},"epoch":{"type":"integer"},"has_hypothesis":{"type":"boolean"},"d":{"type":["number","null"]},"phi":{"type":["number","null"]},"o":{"type":"array","items":{"type":["number","null"]}},"support":{"type":["number","null"]},"confidence":{"type":["number","null"]},"live_hypotheses":{"type":"integer"},"handedness":{"type":"string"},"stale_lidar":{"type":"boolean"},"stale_camera":{"type":"boolean"},"sigma3_rotation":{"type":["number","null"]},"sigma3_position":{"type":["number","null"]},"sigma3_height":{"type":["number","null"]},"keyframes_since_change":{"type":"integer"},"dropped_keyframes":{"type":"integer"},"layouts_skipped":{"type":"integer"},"labels_skipped":{"type":"integer"},"localization":{"type":"string"},"map_id":{"type":"string"}}}"#;
    SchemaDef {
        name: "layoutd.AlignmentStatus".into(),
        encoding: "jsonschema".into(),
        data: Cow::Borrowed(SCHEMA.as_bytes()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::Decode;

    #[test]
    fn a_pose_gives_the_lidar_and_while_valid_the_camera() {
        let mut p = AlignedPose {
            lidar_pose: [1.0, 2.0, std::f64::consts::FRAC_PI_2],
            ..Default::default()
        };
        let tf = transforms(&p, timestamp(5));
        assert_eq!(tf.transforms.len(), 1, "no camera while not valid");
        // The camera 0.1 m ahead of the LiDAR (map x + 0.1 when theta = 90 deg is map y).
        p.camera_valid = 1;
        p.camera_position = [1.0, 2.1, 0.5];
        p.camera_orientation = [0.0, 0.0, 0.0, 1.0];
        let tf = transforms(&p, timestamp(5));
        let t = tf.transforms[1].translation.expect("translation");
        assert!((t.x - 0.1).abs() < 1e-12 && t.y.abs() < 1e-12 && (t.z - 0.5).abs() < 1e-12);
        let e = encode(TOPIC_TF, &tf).expect("encodes");
        assert_eq!(e.schema.name, "foxglove.FrameTransforms");
        let back = FrameTransforms::decode(e.data.as_slice()).expect("decodes");
        assert_eq!(back, tf);
    }

    #[test]
    fn a_gray_frame_becomes_a_jpeg_of_the_configured_width() {
        let (w, h) = (64u32, 48u32);
        let pixels: Vec<u8> = (0..w * h).map(|i| (i % 251) as u8).collect();
        let header = FrameHeader {
            width: w,
            height: h,
            stride: w,
            fourcc: FOURCC_GREY,
            payload_len: u64::from(w * h),
            ..Default::default()
        };
        let enc = FoxgloveEncoder::new(FoxgloveOptions {
            image_width: Some(32),
            jpeg_quality: 90,
            intrinsics: Some(Intrinsics {
                fx: 50.0,
                fy: 50.0,
                cx: 31.5,
                cy: 23.5,
                skew: 0.0,
                width: w,
                height: h,
            }),
        });
        let out = enc
            .encode(&Message::Frame { header, pixels }, 1_000)
            .expect("encodes");
        assert_eq!(out[0].topic, TOPIC_IMAGE);
        let img = CompressedImage::decode(out[0].data.as_slice()).expect("decodes");
        let decoded = image::load_from_memory(&img.data).expect("a JPEG");
        assert_eq!((decoded.width(), decoded.height()), (32, 24));
        let cal = CameraCalibration::decode(out[1].data.as_slice()).expect("decodes");
        assert_eq!((cal.width, cal.height), (32, 24));
        assert!((cal.k[0] - 25.0).abs() < 1e-9 && (cal.k[2] - 15.5).abs() < 1e-9);
        // A payload shorter than its header says is an error, not a panic.
        let short = Message::Frame {
            header,
            pixels: vec![0; 10],
        };
        assert!(enc.encode(&short, 0).is_err());
    }
}
