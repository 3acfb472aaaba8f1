//! From a decoded revolution to the published LiDAR scan message
//! (`layoutd_ipc::ScanHeader` + `[LidarSample]`): counter-clockwise angles in
//! [0, 2pi) (REP 103), metres, per-sample time offsets.

use layoutd_ipc::{
    LidarSample, ScanHeader, ScanMode, SAMPLE_FLAG_NO_RETURN, SAMPLE_FLAG_SYNC, SCHEMA_VERSION,
};

use super::protocol::{ans, ScanModeInfo};
use super::session::TimedRevolution;

/// The published mode code for a device mode (names as the A-series report them).
pub fn published_mode(mode: &ScanModeInfo) -> ScanMode {
    let n = mode.name.to_ascii_lowercase();
    match (n.as_str(), mode.answer_type) {
        ("standard", _) | (_, ans::MEASUREMENT) => ScanMode::Standard,
        ("express", _) | (_, ans::CAPSULED) => ScanMode::Express,
        ("sensitivity", _) => ScanMode::Sensitivity,
        ("stability", _) => ScanMode::Stability,
        ("boost", _) | (_, ans::CAPSULED_ULTRA) => ScanMode::Boost,
        (_, ans::DENSE_CAPSULED) => ScanMode::Dense,
        _ => ScanMode::Unknown,
    }
}

/// Builds the scan message of one revolution. Samples below `min_quality` are
/// kept (so angles stay complete) but flagged as no return with range 0.
pub fn to_scan_message(
    rev: &TimedRevolution,
    mode: &ScanModeInfo,
    device_id: u32,
    sequence: u64,
    min_quality: u8,
    out: &mut Vec<LidarSample>,
) -> ScanHeader {
    out.clear();
    let us = rev.us_per_sample;
    for n in &rev.revolution.nodes {
        let mut flags = 0u8;
        if n.node.sync {
            flags |= SAMPLE_FLAG_SYNC;
        }
        let valid = n.node.dist_q2 != 0 && n.node.quality >= min_quality;
        if !valid {
            flags |= SAMPLE_FLAG_NO_RETURN;
        }
        out.push(LidarSample {
            angle_rad: n.node.angle_ccw_rad(),
            range_m: if valid { n.node.range_m() } else { 0.0 },
            offset_ns: (n.index as f64 * us * 1e3).min(u32::MAX as f64) as u32,
            quality: n.node.quality,
            flags,
            _reserved: 0,
        });
    }
    ScanHeader {
        schema_version: SCHEMA_VERSION,
        device_id,
        sequence,
        stamp_start_ns: rev.stamp_start_ns,
        stamp_end_ns: rev.stamp_end_ns(),
        sample_count: out.len() as u32,
        scan_mode: published_mode(mode) as u32,
        lost_samples: rev.revolution.lost_samples,
        _reserved: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::super::decode::Node;
    use super::super::revolution::{IndexedNode, Revolution};
    use super::*;

    #[test]
    fn message() {
        let node = |a, d, q, sync| Node {
            angle_q6: a,
            dist_q2: d,
            quality: q,
            sync,
        };
        let rev = TimedRevolution {
            revolution: Revolution {
                nodes: vec![
                    IndexedNode {
                        node: node(0, 4000, 188, true),
                        index: 0,
                    },
                    IndexedNode {
                        node: node(90 * 64, 8000, 188, false),
                        index: 1,
                    },
                    IndexedNode {
                        node: node(180 * 64, 0, 0, false),
                        index: 4,
                    },
                    IndexedNode {
                        node: node(270 * 64, 4000, 10, false),
                        index: 5,
                    },
                ],
                lost_samples: 2,
                first_sample: 0,
            },
            stamp_start_ns: 1_000_000,
            decode: Default::default(),
            us_per_sample: 62.5,
        };
        let mode = ScanModeInfo {
            id: 3,
            name: "Sensitivity".into(),
            us_per_sample: 62.5,
            max_distance_m: 25.0,
            answer_type: ans::CAPSULED_ULTRA,
        };
        let mut s = Vec::new();
        let h = to_scan_message(&rev, &mode, 7, 42, 50, &mut s);
        assert_eq!(h.sample_count, 4);
        assert_eq!(h.lost_samples, 2);
        assert_eq!(h.scan_mode, ScanMode::Sensitivity as u32);
        assert_eq!(h.stamp_end_ns, 1_000_000 + 5 * 62_500);
        assert_eq!((h.device_id, h.sequence), (7, 42));
        assert_eq!(s[0].angle_rad, 0.0);
        assert_eq!(s[0].flags, SAMPLE_FLAG_SYNC);
        assert!(
            (s[1].angle_rad - 1.5 * std::f32::consts::PI).abs() < 1e-6,
            "CW 90 = CCW 270"
        );
        assert_eq!(s[1].range_m, 2.0);
        assert_eq!(s[2].flags, SAMPLE_FLAG_NO_RETURN);
        assert_eq!(s[3].flags, SAMPLE_FLAG_NO_RETURN, "below min quality");
        assert_eq!(s[3].range_m, 0.0);
        assert_eq!(s[3].offset_ns, 5 * 62_500);
    }
}
