//! Messages as JSON (one object per line in `layoutctl echo --json`) and as
//! one-line text. Frames and labels carry a payload checksum, never pixels.

use layoutd_ipc::codes::{localization_name, map_id_string, state_name};
use layoutd_ipc::{
    fnv1a64, AlignedPose, AlignmentStatus, FrameHeader, LabelsHeader, Layout, LidarSample,
    ScanHeader, ScanMode, MAX_CORNERS, MAX_REGION_VERTICES, MAX_WALLS,
};
use serde_json::{json, Value};

fn fourcc_str(code: u32) -> String {
    code.to_le_bytes()
        .iter()
        .map(|&b| if b.is_ascii_graphic() { b as char } else { '?' })
        .collect()
}

fn scan_mode_str(code: u32) -> &'static str {
    match ScanMode::from_code(code) {
        ScanMode::Unknown => "unknown",
        ScanMode::Standard => "standard",
        ScanMode::Express => "express",
        ScanMode::Boost => "boost",
        ScanMode::Sensitivity => "sensitivity",
        ScanMode::Stability => "stability",
        ScanMode::Dense => "dense",
        ScanMode::Replay => "replay",
    }
}

/// Checksum of a payload as printed: 16 hex digits of FNV-1a 64.
pub fn checksum_hex(bytes: &[u8]) -> String {
    format!("{:016x}", fnv1a64(bytes))
}

/// A scan with its samples as `[angle_rad, range_m, quality, flags, offset_ns]`.
pub fn scan(h: &ScanHeader, samples: &[LidarSample]) -> Value {
    json!({
        "topic": "scan",
        "schema_version": h.schema_version,
        "device_id": h.device_id,
        "sequence": h.sequence,
        "stamp_start_ns": h.stamp_start_ns,
        "stamp_end_ns": h.stamp_end_ns,
        "sample_count": h.sample_count,
        "scan_mode": scan_mode_str(h.scan_mode),
        "lost_samples": h.lost_samples,
        "samples": samples.iter().map(|s| json!([s.angle_rad, s.range_m, s.quality, s.flags, s.offset_ns])).collect::<Vec<_>>(),
    })
}

/// A frame header with the payload's length and checksum.
pub fn frame(h: &FrameHeader, payload: &[u8]) -> Value {
    let n = (h.payload_len as usize).min(payload.len());
    json!({
        "topic": "frame",
        "schema_version": h.schema_version,
        "device_id": h.device_id,
        "sequence": h.sequence,
        "stamp_ns": h.stamp_ns,
        "width": h.width,
        "height": h.height,
        "stride": h.stride,
        "fourcc": fourcc_str(h.fourcc),
        "dropped_frames": h.dropped_frames,
        "payload_len": h.payload_len,
        "fnv1a64": checksum_hex(&payload[..n]),
    })
}

/// A labels header with the payload's length and checksum.
pub fn labels(h: &LabelsHeader, payload: &[u8]) -> Value {
    let n = (h.width as usize * h.height as usize).min(payload.len());
    json!({
        "topic": "labels",
        "schema_version": h.schema_version,
        "keyframe_id": h.keyframe_id,
        "stamp_ns": h.stamp_ns,
        "epoch": h.epoch,
        "width": h.width,
        "height": h.height,
        "payload_len": n,
        "fnv1a64": checksum_hex(&payload[..n]),
    })
}

/// An aligned pose.
pub fn pose(p: &AlignedPose) -> Value {
    json!({
        "topic": "pose",
        "schema_version": p.schema_version,
        "alignment_state": state_name(p.alignment_state),
        "keyframe_id": p.keyframe_id,
        "stamp_ns": p.stamp_ns,
        "epoch": p.epoch,
        "lidar_pose": p.lidar_pose,
        "lidar_covariance": p.lidar_covariance,
        "camera_valid": p.camera_valid != 0,
        "camera_position": p.camera_position,
        "camera_orientation": p.camera_orientation,
        "mono_to_unix_ns": p.mono_to_unix_ns,
        "map_id": map_id_string(p.map_id),
        "localization": localization_name(p.localization),
    })
}

/// A layout (valid entries only).
pub fn layout(l: &Layout) -> Value {
    let walls = &l.walls[..(l.wall_count as usize).min(MAX_WALLS)];
    let corners = &l.corners[..(l.corner_count as usize).min(MAX_CORNERS)];
    let region = &l.region[..(l.region_count as usize).min(MAX_REGION_VERTICES)];
    json!({
        "topic": "layout",
        "schema_version": l.schema_version,
        "keyframe_id": l.keyframe_id,
        "stamp_ns": l.stamp_ns,
        "epoch": l.epoch,
        "map_id": map_id_string(l.map_id),
        "localization": localization_name(l.localization),
        "units": "m",
        "walls": walls.iter().map(|w| json!({"id": w.id, "support": w.support, "a": w.a, "b": w.b})).collect::<Vec<_>>(),
        "corners": corners,
        "region": region,
    })
}

/// An alignment status (the one spelling: `layoutd_ipc::codes`).
pub fn alignment(a: &AlignmentStatus) -> Value {
    layoutd_ipc::codes::alignment_json(a)
}

/// One human-readable line: the JSON's scalar fields, without big arrays.
pub fn text_line(v: &Value) -> String {
    let Some(obj) = v.as_object() else {
        return v.to_string();
    };
    let mut parts = Vec::new();
    for (k, val) in obj {
        match val {
            Value::Array(a) if a.len() > 9 => parts.push(format!("{k}=[{} items]", a.len())),
            Value::Array(a) if a.iter().any(|x| x.is_object() || x.is_array()) => {
                parts.push(format!("{k}=[{} items]", a.len()))
            }
            Value::String(s) => parts.push(format!("{k}={s}")),
            other => parts.push(format!("{k}={other}")),
        }
    }
    parts.join(" ")
}
