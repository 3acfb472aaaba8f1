//! layoutd's messages as ROS 2 messages. Pure functions: no I/O, so the
//! tests check them directly.
//!
//! Stamps: layoutd stamps with CLOCK_MONOTONIC ns; ROS time is Unix time, so
//! every stamp is `monotonic + mono_to_unix_ns`, the offset the daemon
//! measured and published in its poses and status (docs/design.md §4.1).
//! Scans and frames carry no offset of their own: the bridge uses the last
//! one the daemon published ([`Clock`]).

use layoutd_ipc::{
    AlignedPose, AlignmentState, AlignmentStatus, FrameHeader, Layout, LidarSample, ScanHeader,
    FOURCC_GREY, FOURCC_RGB3, FOURCC_YUYV, SAMPLE_FLAG_NO_RETURN,
};

use layoutd_ipc::codes::{localization_name, reason_name, state_name};

use crate::msgs::*;

/// The monotonic -> Unix offset the bridge stamps with.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Clock {
    /// The daemon's last published `mono_to_unix_ns`, if any yet.
    pub daemon_offset_ns: Option<i64>,
}

impl Clock {
    /// The offset to use: the daemon's, else the bridge's own measurement
    /// (until the first pose or status arrives).
    pub fn offset_ns(&self) -> i64 {
        self.daemon_offset_ns
            .unwrap_or_else(layoutd_ipc::mono_to_unix_ns)
    }

    /// ROS time of a monotonic stamp.
    pub fn ros_time(&self, mono_ns: u64) -> Time {
        Time::from_unix_ns(mono_ns as i128 + self.offset_ns() as i128)
    }
}

/// ROS time of a monotonic stamp with an explicit offset.
pub fn ros_time(mono_ns: u64, offset_ns: i64) -> Time {
    Time::from_unix_ns(mono_ns as i128 + offset_ns as i128)
}

fn header(stamp: Time, frame: &str) -> Header {
    Header {
        stamp,
        frame_id: frame.to_string(),
    }
}

/// A revolution as a LaserScan with `n` equal steps over [0, 2 pi), `n` the
/// number of valid samples: each ray takes the sample nearest its angle
/// (when several fall on one ray, the nearest), a ray without one and a
/// sample without a return read +inf (REP 117: no return within range).
/// Intensities are the device's quality.
pub fn laser_scan(
    h: &ScanHeader,
    samples: &[LidarSample],
    clock: &Clock,
    frame: &str,
    range_min: f32,
    range_max: f32,
) -> LaserScan {
    let valid = &samples[..(h.sample_count as usize).min(samples.len())];
    let n = valid.len().max(1);
    let step = std::f64::consts::TAU / n as f64;
    let mut ranges = vec![f32::INFINITY; n];
    let mut intensities = vec![0.0f32; n];
    let mut best = vec![f64::INFINITY; n];
    for s in valid {
        let a = s.angle_rad as f64;
        if !a.is_finite() {
            continue;
        }
        let a = a.rem_euclid(std::f64::consts::TAU);
        let i = ((a / step).round() as usize) % n;
        let err = (a - i as f64 * step)
            .abs()
            .min((a - (i as f64 * step + std::f64::consts::TAU)).abs());
        if err >= best[i] {
            continue;
        }
        best[i] = err;
        let r = s.range_m;
        let no_return =
            s.flags & SAMPLE_FLAG_NO_RETURN != 0 || r.is_nan() || r <= 0.0 || r.is_infinite();
        ranges[i] = if no_return { f32::INFINITY } else { r };
        intensities[i] = s.quality as f32;
    }
    let duration_s = h.stamp_end_ns.saturating_sub(h.stamp_start_ns) as f64 * 1e-9;
    LaserScan {
        header: header(clock.ros_time(h.stamp_start_ns), frame),
        angle_min: 0.0,
        angle_max: (step * (n - 1) as f64) as f32,
        angle_increment: step as f32,
        time_increment: (duration_s / n as f64) as f32,
        scan_time: duration_s as f32,
        range_min,
        range_max,
        ranges,
        intensities,
    }
}

/// `sensor_msgs/PointField.FLOAT32`.
const POINT_FIELD_FLOAT32: u8 = 7;

/// A revolution as a PointCloud2 of its returns: x, y, z (0), intensity, float32 each.
pub fn point_cloud(
    h: &ScanHeader,
    samples: &[LidarSample],
    clock: &Clock,
    frame: &str,
) -> PointCloud2 {
    let valid = &samples[..(h.sample_count as usize).min(samples.len())];
    let mut data = Vec::with_capacity(valid.len() * 16);
    let mut count = 0u32;
    for s in valid {
        if s.flags & SAMPLE_FLAG_NO_RETURN != 0
            || s.range_m.is_nan()
            || s.range_m <= 0.0
            || s.range_m.is_infinite()
        {
            continue;
        }
        let (sin, cos) = s.angle_rad.sin_cos();
        for v in [s.range_m * cos, s.range_m * sin, 0.0, s.quality as f32] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        count += 1;
    }
    let field = |name: &str, offset| PointField {
        name: name.into(),
        offset,
        datatype: POINT_FIELD_FLOAT32,
        count: 1,
    };
    PointCloud2 {
        header: header(clock.ros_time(h.stamp_start_ns), frame),
        height: 1,
        width: count,
        fields: vec![
            field("x", 0),
            field("y", 4),
            field("z", 8),
            field("intensity", 12),
        ],
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * count,
        data,
        is_dense: true,
    }
}

/// The planar pose's 3x3 covariance (x, y, theta) in a 6x6 one (x, y, z,
/// rot x, rot y, rot z); z, roll and pitch are fixed by the floor: 0.
fn covariance6(c3: &[f64; 9]) -> Fixed<f64, 36> {
    let map = [0usize, 1, 5];
    let mut c = [0.0; 36];
    for (i, &r) in map.iter().enumerate() {
        for (j, &k) in map.iter().enumerate() {
            c[r * 6 + k] = c3[i * 3 + j];
        }
    }
    Fixed(c)
}

fn planar_pose(p: &AlignedPose) -> Pose {
    Pose {
        position: Point {
            x: p.lidar_pose[0],
            y: p.lidar_pose[1],
            z: 0.0,
        },
        orientation: Quaternion::yaw(p.lidar_pose[2]),
    }
}

/// The LiDAR's pose as `PoseWithCovarianceStamped` in the map frame.
pub fn pose_stamped(p: &AlignedPose, map: &str) -> PoseWithCovarianceStamped {
    PoseWithCovarianceStamped {
        header: header(ros_time(p.stamp_ns, p.mono_to_unix_ns), map),
        pose: PoseWithCovariance {
            pose: planar_pose(p),
            covariance: covariance6(&p.lidar_covariance),
        },
    }
}

/// The LiDAR's pose as `Odometry` map -> laser; the twist is not estimated
/// (its covariance's first element -1, the ROS convention for "unknown").
pub fn odometry(p: &AlignedPose, map: &str, laser: &str) -> Odometry {
    let mut twist_cov = [0.0; 36];
    twist_cov[0] = -1.0;
    Odometry {
        header: header(ros_time(p.stamp_ns, p.mono_to_unix_ns), map),
        child_frame_id: laser.to_string(),
        pose: PoseWithCovariance {
            pose: planar_pose(p),
            covariance: covariance6(&p.lidar_covariance),
        },
        twist: TwistWithCovariance {
            twist: Twist::default(),
            covariance: Fixed(twist_cov),
        },
    }
}

/// map -> laser as a TF message.
pub fn tf_map_laser(p: &AlignedPose, map: &str, laser: &str) -> TFMessage {
    let pose = planar_pose(p);
    TFMessage {
        transforms: vec![TransformStamped {
            header: header(ros_time(p.stamp_ns, p.mono_to_unix_ns), map),
            child_frame_id: laser.to_string(),
            transform: Transform {
                translation: pose.position,
                rotation: pose.orientation,
            },
        }],
    }
}

fn quat_mul(a: &Quaternion, b: &Quaternion) -> Quaternion {
    Quaternion {
        w: a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
        x: a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
        y: a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
        z: a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
    }
}

fn quat_conj(q: &Quaternion) -> Quaternion {
    Quaternion {
        x: -q.x,
        y: -q.y,
        z: -q.z,
        w: q.w,
    }
}

fn rotate(q: &Quaternion, v: &Point) -> Point {
    let p = Quaternion {
        x: v.x,
        y: v.y,
        z: v.z,
        w: 0.0,
    };
    let r = quat_mul(&quat_mul(q, &p), &quat_conj(q));
    Point {
        x: r.x,
        y: r.y,
        z: r.z,
    }
}

/// laser -> camera, the estimated extrinsic at a pose with a valid camera:
/// `T_laser_camera = T_map_laser^-1 T_map_camera` (the camera's height is
/// its z above the floor, the LiDAR's is taken as the floor's, §4.2).
/// None while the camera pose is not valid (the alignment is not usable).
pub fn tf_laser_camera(p: &AlignedPose, laser: &str, camera: &str) -> Option<TFMessage> {
    if p.camera_valid == 0 {
        return None;
    }
    let [qx, qy, qz, qw] = p.camera_orientation;
    let norm = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
    if !norm.is_finite() || norm < 1e-9 || !p.camera_position.iter().all(|v| v.is_finite()) {
        return None;
    }
    let q_c = Quaternion {
        x: qx / norm,
        y: qy / norm,
        z: qz / norm,
        w: qw / norm,
    };
    let laser_pose = planar_pose(p);
    let inv = quat_conj(&laser_pose.orientation);
    let d = Point {
        x: p.camera_position[0] - laser_pose.position.x,
        y: p.camera_position[1] - laser_pose.position.y,
        z: p.camera_position[2],
    };
    Some(TFMessage {
        transforms: vec![TransformStamped {
            header: header(ros_time(p.stamp_ns, p.mono_to_unix_ns), laser),
            child_frame_id: camera.to_string(),
            transform: Transform {
                translation: rotate(&inv, &d),
                rotation: quat_mul(&inv, &q_c),
            },
        }],
    })
}

/// The most cells an OccupancyGrid may have; a larger region is drawn at a
/// coarser resolution.
pub const MAX_GRID_CELLS: usize = 4_000_000;

/// The floor region (a closed polygon) as an OccupancyGrid: cells whose
/// centre lies inside it free (0), cells a wall passes through occupied
/// (100), the rest unknown (-1). One cell of margin around the region.
pub fn occupancy_grid(l: &Layout, offset_ns: i64, map: &str, resolution: f64) -> OccupancyGrid {
    let region: Vec<[f64; 2]> = l.region[..(l.region_count as usize).min(l.region.len())]
        .iter()
        .copied()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .collect();
    let walls = &l.walls[..(l.wall_count as usize).min(l.walls.len())];
    let stamp = ros_time(l.stamp_ns, offset_ns);
    let mut xs: Vec<f64> = region.iter().map(|p| p[0]).collect();
    let mut ys: Vec<f64> = region.iter().map(|p| p[1]).collect();
    for w in walls {
        for p in [w.a, w.b] {
            if p[0].is_finite() && p[1].is_finite() {
                xs.push(p[0]);
                ys.push(p[1]);
            }
        }
    }
    let empty = OccupancyGrid {
        header: header(stamp, map),
        info: MapMetaData {
            map_load_time: stamp,
            resolution: resolution as f32,
            ..Default::default()
        },
        data: Vec::new(),
    };
    let (Some(x0), Some(x1), Some(y0), Some(y1)) = (
        xs.iter().copied().reduce(f64::min),
        xs.iter().copied().reduce(f64::max),
        ys.iter().copied().reduce(f64::min),
        ys.iter().copied().reduce(f64::max),
    ) else {
        return empty;
    };
    let mut res = resolution;
    let (mut w, mut h);
    loop {
        w = ((x1 - x0) / res).ceil() as usize + 3;
        h = ((y1 - y0) / res).ceil() as usize + 3;
        if w.saturating_mul(h) <= MAX_GRID_CELLS {
            break;
        }
        res *= 2.0;
    }
    let ox = x0 - res;
    let oy = y0 - res;
    let mut data = vec![-1i8; w * h];
    if region.len() >= 3 {
        for row in 0..h {
            let cy = oy + (row as f64 + 0.5) * res;
            for col in 0..w {
                let cx = ox + (col as f64 + 0.5) * res;
                if inside(&region, cx, cy) {
                    data[row * w + col] = 0;
                }
            }
        }
    }
    for wall in walls {
        let (a, b) = (wall.a, wall.b);
        if !(a.iter().chain(b.iter()).all(|v| v.is_finite())) {
            continue;
        }
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let steps = ((len / (res * 0.5)).ceil() as usize).max(1);
        for k in 0..=steps {
            let t = k as f64 / steps as f64;
            let x = a[0] + t * (b[0] - a[0]);
            let y = a[1] + t * (b[1] - a[1]);
            let col = ((x - ox) / res).floor();
            let row = ((y - oy) / res).floor();
            if col >= 0.0 && row >= 0.0 && (col as usize) < w && (row as usize) < h {
                data[row as usize * w + col as usize] = 100;
            }
        }
    }
    OccupancyGrid {
        header: header(stamp, map),
        info: MapMetaData {
            map_load_time: stamp,
            resolution: res as f32,
            width: w as u32,
            height: h as u32,
            origin: Pose {
                position: Point {
                    x: ox,
                    y: oy,
                    z: 0.0,
                },
                orientation: Quaternion::default(),
            },
        },
        data,
    }
}

/// Even-odd rule.
fn inside(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut c = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (pi, pj) = (poly[i], poly[j]);
        if (pi[1] > y) != (pj[1] > y) && x < (pj[0] - pi[0]) * (y - pi[1]) / (pj[1] - pi[1]) + pi[0]
        {
            c = !c;
        }
        j = i;
    }
    c
}

/// Walls (a LINE_LIST) and corners (a SPHERE_LIST), after a DELETEALL so a
/// viewer drops what the previous layout showed.
pub fn wall_markers(l: &Layout, offset_ns: i64, map: &str) -> MarkerArray {
    let stamp = ros_time(l.stamp_ns, offset_ns);
    let walls = &l.walls[..(l.wall_count as usize).min(l.walls.len())];
    let corners = &l.corners[..(l.corner_count as usize).min(l.corners.len())];
    let point = |p: [f64; 2]| Point {
        x: p[0],
        y: p[1],
        z: 0.0,
    };
    let marker = |ns: &str, kind: i32, size: f64, color: ColorRGBA, points: Vec<Point>| Marker {
        header: header(stamp, map),
        ns: ns.to_string(),
        id: 0,
        r#type: kind,
        action: Marker::ADD,
        scale: Point {
            x: size,
            y: size,
            z: size,
        },
        color,
        points,
        ..Default::default()
    };
    MarkerArray {
        markers: vec![
            Marker {
                header: header(stamp, map),
                action: Marker::DELETEALL,
                ..Default::default()
            },
            marker(
                "walls",
                Marker::LINE_LIST,
                0.05,
                ColorRGBA {
                    r: 0.1,
                    g: 0.4,
                    b: 0.9,
                    a: 1.0,
                },
                walls
                    .iter()
                    .flat_map(|w| [point(w.a), point(w.b)])
                    .collect(),
            ),
            marker(
                "corners",
                Marker::SPHERE_LIST,
                0.12,
                ColorRGBA {
                    r: 0.9,
                    g: 0.3,
                    b: 0.1,
                    a: 1.0,
                },
                corners.iter().map(|c| point(*c)).collect(),
            ),
        ],
    }
}

/// The bridge's own counts, reported beside the alignment status.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BridgeCounts {
    /// layoutd messages lost before the bridge read them (sequence gaps).
    pub lost: u64,
    /// Messages put while no Zenoh subscriber matched (a cut link).
    pub unmatched: u64,
    /// Messages left out by the rate limits.
    pub rate_limited: u64,
    /// Messages published.
    pub published: u64,
}

/// The alignment status as the JSON object `layoutctl status --json` prints
/// under `status`: the same function (`layoutd_ipc::codes::alignment_json`).
pub fn status_json(a: &AlignmentStatus) -> serde_json::Value {
    layoutd_ipc::codes::alignment_json(a)
}

/// The alignment status as a DiagnosticArray: level OK while tracking, WARN
/// while searching, confirming or realigning, ERROR when lost; every field of
/// the status as a key/value (including `mono_to_unix_ns`, the clock offset
/// the stamps use), then the bridge's counts.
pub fn diagnostics(s: &AlignmentStatus, counts: &BridgeCounts, robot: &str) -> DiagnosticArray {
    let level = match AlignmentState::from_code(s.state) {
        Some(AlignmentState::Tracking) => 0,
        Some(AlignmentState::Lost) | None => 2,
        _ => 1,
    };
    let kv = |k: &str, v: String| KeyValue {
        key: k.to_string(),
        value: v,
    };
    let values = vec![
        kv("state", state_name(s.state).into()),
        kv("reason", reason_name(s.reason).into()),
        kv("keyframe_id", s.keyframe_id.to_string()),
        kv("epoch", s.epoch.to_string()),
        kv(
            "keyframes_since_change",
            s.keyframes_since_change.to_string(),
        ),
        kv("has_hypothesis", (s.has_hypothesis != 0).to_string()),
        kv("d", s.d.to_string()),
        kv("phi", s.phi.to_string()),
        kv("o_x", s.o[0].to_string()),
        kv("o_y", s.o[1].to_string()),
        kv("support", s.support.to_string()),
        kv("confidence", s.confidence.to_string()),
        kv("live_hypotheses", s.live_hypotheses.to_string()),
        kv("handedness", s.handedness.to_string()),
        kv("stale_sensors", s.stale_sensors.to_string()),
        kv("sigma3_rotation", s.sigma3_rotation.to_string()),
        kv("sigma3_position", s.sigma3_position.to_string()),
        kv("sigma3_height", s.sigma3_height.to_string()),
        kv("localization", localization_name(s.localization).into()),
        kv("map_id", s.map_id.to_string()),
        kv("mono_to_unix_ns", s.mono_to_unix_ns.to_string()),
        kv("dropped_keyframes", s.dropped_keyframes.to_string()),
        kv("layouts_skipped", s.layouts_skipped.to_string()),
        kv("labels_skipped", s.labels_skipped.to_string()),
        kv("bridge_lost", counts.lost.to_string()),
        kv("bridge_unmatched", counts.unmatched.to_string()),
        kv("bridge_rate_limited", counts.rate_limited.to_string()),
        kv("bridge_published", counts.published.to_string()),
    ];
    DiagnosticArray {
        header: header(ros_time(s.stamp_ns, s.mono_to_unix_ns), ""),
        status: vec![DiagnosticStatus {
            level,
            name: "layoutd: alignment".into(),
            message: state_name(s.state).into(),
            hardware_id: robot.to_string(),
            values,
        }],
    }
}

/// Why a frame cannot be compressed.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// A pixel format the bridge does not convert.
    #[error("frame {sequence}: pixel format {fourcc:#010x} is not GREY, YUYV or RGB3")]
    Format {
        /// The frame's sequence.
        sequence: u64,
        /// Its FourCC.
        fourcc: u32,
    },
    /// Header and payload disagree.
    #[error(
        "frame {sequence}: {width}x{height} stride {stride} needs {need} bytes, payload has {have}"
    )]
    Size {
        /// The frame's sequence.
        sequence: u64,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Stride.
        stride: u32,
        /// Bytes needed.
        need: u64,
        /// Bytes there.
        have: u64,
    },
    /// The JPEG encoder failed.
    #[error("frame {sequence}: JPEG encoding: {source}")]
    Jpeg {
        /// The frame's sequence.
        sequence: u64,
        /// The encoder's error.
        source: image::ImageError,
    },
}

/// A camera frame, scaled by `scale` (nearest pixel) and JPEG-compressed.
pub fn compressed_image(
    h: &FrameHeader,
    payload: &[u8],
    clock: &Clock,
    frame: &str,
    scale: f64,
    quality: u8,
) -> Result<CompressedImage, FrameError> {
    let bpp: u64 = match h.fourcc {
        FOURCC_GREY => 1,
        FOURCC_YUYV => 2,
        FOURCC_RGB3 => 3,
        f => {
            return Err(FrameError::Format {
                sequence: h.sequence,
                fourcc: f,
            })
        }
    };
    let need = h.stride as u64 * h.height.saturating_sub(1) as u64 + h.width as u64 * bpp;
    if h.width == 0
        || h.height == 0
        || (h.stride as u64) < h.width as u64 * bpp
        || (payload.len() as u64) < need
    {
        return Err(FrameError::Size {
            sequence: h.sequence,
            width: h.width,
            height: h.height,
            stride: h.stride,
            need,
            have: payload.len() as u64,
        });
    }
    let ow = ((h.width as f64 * scale).round() as u32).max(1);
    let oh = ((h.height as f64 * scale).round() as u32).max(1);
    let gray = h.fourcc != FOURCC_RGB3;
    let mut out = Vec::with_capacity((ow * oh * if gray { 1 } else { 3 }) as usize);
    for y in 0..oh {
        let sy = ((y as u64 * h.height as u64) / oh as u64) as usize;
        let row = &payload[sy * h.stride as usize..];
        for x in 0..ow {
            let sx = ((x as u64 * h.width as u64) / ow as u64) as usize;
            match h.fourcc {
                FOURCC_GREY => out.push(row[sx]),
                // YUYV: the luma of every pixel is its first byte of two.
                FOURCC_YUYV => out.push(row[sx * 2]),
                _ => out.extend_from_slice(&row[sx * 3..sx * 3 + 3]),
            }
        }
    }
    let mut jpeg = Vec::new();
    let color = if gray {
        image::ExtendedColorType::L8
    } else {
        image::ExtendedColorType::Rgb8
    };
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, quality.clamp(1, 100))
        .encode(&out, ow, oh, color)
        .map_err(|source| FrameError::Jpeg {
            sequence: h.sequence,
            source,
        })?;
    Ok(CompressedImage {
        header: header(clock.ros_time(h.stamp_ns), frame),
        format: "jpeg".into(),
        data: jpeg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(angle: f32, range: f32) -> LidarSample {
        LidarSample {
            angle_rad: angle,
            range_m: range,
            quality: 40,
            ..Default::default()
        }
    }

    #[test]
    fn scans_resample_to_equal_steps() {
        let n = 8;
        let step = std::f32::consts::TAU / n as f32;
        // Jittered angles, one missing ray, one without a return.
        let mut s: Vec<LidarSample> = (0..n)
            .filter(|&i| i != 3)
            .map(|i| sample(i as f32 * step + 0.01, 1.0 + i as f32))
            .collect();
        s.push(LidarSample {
            flags: SAMPLE_FLAG_NO_RETURN,
            ..sample(3.0 * step - 0.4 * step, 0.0)
        });
        let h = ScanHeader {
            sample_count: s.len() as u32,
            stamp_start_ns: 1_000,
            stamp_end_ns: 1_000 + 100_000_000,
            ..Default::default()
        };
        let clock = Clock {
            daemon_offset_ns: Some(1_700_000_000_000_000_000),
        };
        let scan = laser_scan(&h, &s, &clock, "base_laser", 0.15, 25.0);
        assert_eq!(scan.ranges.len(), n);
        assert!((scan.angle_increment - step).abs() < 1e-6);
        assert_eq!(scan.ranges[0], 1.0);
        assert_eq!(scan.ranges[2], 3.0);
        assert!(scan.ranges[3].is_infinite());
        assert_eq!(scan.ranges[7], 8.0);
        assert_eq!(
            scan.header.stamp,
            Time {
                sec: 1_700_000_000,
                nanosec: 1_000
            }
        );
        assert!((scan.scan_time - 0.1).abs() < 1e-6);
    }

    #[test]
    fn pose_covariance_lands_on_x_y_yaw() {
        let p = AlignedPose {
            lidar_pose: [1.0, 2.0, std::f64::consts::FRAC_PI_2],
            lidar_covariance: [1., 2., 3., 4., 5., 6., 7., 8., 9.],
            ..Default::default()
        };
        let m = pose_stamped(&p, "map");
        let c = m.pose.covariance.0;
        assert_eq!(
            (c[0], c[1], c[5], c[6], c[30], c[35]),
            (1., 2., 3., 4., 7., 9.)
        );
        assert!((m.pose.pose.orientation.z - (0.5f64).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn extrinsic_is_the_camera_in_the_laser_frame() {
        // Laser at (1, 0) facing +y; camera 1 m ahead of it, 0.5 m up, same yaw.
        let theta = std::f64::consts::FRAC_PI_2;
        let q = Quaternion::yaw(theta);
        let p = AlignedPose {
            lidar_pose: [1.0, 0.0, theta],
            camera_position: [1.0, 1.0, 0.5],
            camera_orientation: [q.x, q.y, q.z, q.w],
            camera_valid: 1,
            ..Default::default()
        };
        let tf = tf_laser_camera(&p, "base_laser", "camera").unwrap();
        let t = tf.transforms[0].transform;
        assert!((t.translation.x - 1.0).abs() < 1e-12, "{t:?}");
        assert!(t.translation.y.abs() < 1e-12 && (t.translation.z - 0.5).abs() < 1e-12);
        assert!((t.rotation.w.abs() - 1.0).abs() < 1e-12);
        assert!(tf_laser_camera(&AlignedPose::default(), "a", "b").is_none());
    }

    #[test]
    fn grid_marks_floor_and_walls() {
        let mut l = Layout::default();
        let square = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        l.region[..4].copy_from_slice(&square);
        l.region_count = 4;
        l.walls[0].a = [0.0, 0.0];
        l.walls[0].b = [2.0, 0.0];
        l.wall_count = 1;
        let g = occupancy_grid(&l, 0, "map", 0.1);
        let (w, h) = (g.info.width as usize, g.info.height as usize);
        assert_eq!(g.data.len(), w * h);
        let at = |x: f64, y: f64| {
            let col = ((x - g.info.origin.position.x) / 0.1) as usize;
            let row = ((y - g.info.origin.position.y) / 0.1) as usize;
            g.data[row * w + col]
        };
        assert_eq!(at(1.0, 1.0), 0);
        assert_eq!(at(1.0, 0.01), 100);
        assert_eq!(at(-0.05, 1.0), -1);
    }

    #[test]
    fn frames_downscale_and_encode() {
        let h = FrameHeader {
            width: 64,
            height: 48,
            stride: 64,
            fourcc: FOURCC_GREY,
            ..Default::default()
        };
        let px: Vec<u8> = (0..64 * 48).map(|i| (i % 256) as u8).collect();
        let img = compressed_image(&h, &px, &Clock::default(), "camera", 0.5, 80).unwrap();
        assert_eq!(&img.data[..2], &[0xff, 0xd8]);
        let bad = compressed_image(&h, &px[..100], &Clock::default(), "camera", 0.5, 80);
        assert!(matches!(bad, Err(FrameError::Size { .. })));
    }
}
