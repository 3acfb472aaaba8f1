//! Conversions between the config, the IPC messages and the engine's types.
//! Pure functions, so they are unit-tested without any IPC.

use layoutd_config::{Config, Handedness as ConfigHandedness};
use layoutd_dataset::Return;
use layoutd_fusion::align::{AlignmentState as EngineState, AlignmentStatus as EngineStatus};
use layoutd_fusion::align::{ConfirmReason as EngineReason, EpipolarTest, HandednessMode};
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::engine::{EngineParams, FloorPlan};
use layoutd_fusion::geometry::Se2;
use layoutd_ipc::{
    mono_to_unix_ns, AlignedPose, AlignmentState, AlignmentStatus, ConfirmReason, Handedness,
    LabelsHeader, Layout, LidarSample, LocalizationState, Wall, MAX_CORNERS, MAX_REGION_VERTICES,
    MAX_WALLS, SAMPLE_FLAG_NO_RETURN, SCHEMA_VERSION,
};
use nalgebra::{Isometry3, Matrix3, UnitQuaternion};

/// The engine's parameters from the config: the intrinsics (scaled to the
/// frames actually received, `frame_size`), the keyframe thresholds (the
/// odometry decides keyframes) and the alignment tuning. Segmentation is
/// rendered by the daemon itself ([`layoutd_fusion::engine::KeyframeEngine::render_labels`])
/// so that `daemon.publish.segmentation` can change live; the engine's own
/// rendering is off.
pub fn engine_params(config: &Config, frame_size: Option<(u32, u32)>) -> EngineParams {
    let d = &config.daemon;
    let i = d.intrinsics;
    let mut intr = Intrinsics {
        fx: i.fx,
        fy: i.fy,
        cx: i.cx,
        cy: i.cy,
        skew: i.skew,
        width: i.width,
        height: i.height,
    };
    if let Some((w, h)) = frame_size {
        if (w, h) != (intr.width, intr.height) {
            intr = intr.scaled(w, h);
        }
    }
    let mut p = EngineParams::new(intr);
    p.odometry.keyframe_distance = d.keyframe.distance_m;
    p.odometry.keyframe_angle = d.keyframe.rotation_rad;
    p.align.ransac_iterations = d.alignment.ransac_iterations as usize;
    p.align.max_hypotheses = d.alignment.max_hypotheses as usize;
    p.align.min_pair_rotation = d.alignment.min_pair_rotation_rad;
    p.align.epipolar = EpipolarTest::Sampson {
        max_px: d.alignment.epipolar_max_px,
    };
    p.align.epipolar_max_tilt = d.alignment.max_tilt_rad;
    p.align.usable_rotation_3sigma = d.alignment.usable_rotation_3sigma_rad;
    p.align.usable_position_3sigma = d.alignment.usable_position_3sigma_m;
    p.align.usable_height_3sigma = d.alignment.usable_height_3sigma_m;
    p.align.min_distinct_turns = d.alignment.min_distinct_turns as usize;
    p.align.handedness = match d.alignment.handedness {
        ConfigHandedness::Auto => HandednessMode::Auto,
        ConfigHandedness::Upright => HandednessMode::Upright,
        ConfigHandedness::Mirrored => HandednessMode::Mirrored,
    };
    p.refine_with_boundaries = d.alignment.refine_with_boundaries;
    p.planar.enabled = d.localization.fuse_camera;
    p.planar.graph.window = d.localization.window_keyframes;
    p.loops.enabled = d.localization.loop_closure;
    p.segmentation_size = None;
    p
}

/// Converts a published revolution to the engine's returns, skipping samples
/// flagged as no return (range 0). Angles are already CCW (REP 103).
pub fn returns_from_samples(samples: &[LidarSample], out: &mut Vec<Return>) {
    out.clear();
    out.extend(
        samples
            .iter()
            .filter(|s| s.flags & SAMPLE_FLAG_NO_RETURN == 0 && s.range_m > 0.0)
            .filter(|s| s.angle_rad.is_finite() && s.range_m.is_finite())
            .map(|s| Return {
                angle: f64::from(s.angle_rad),
                range: f64::from(s.range_m),
                quality: s.quality,
            }),
    );
}

/// The IPC state code of the engine's alignment state.
pub fn state_code(s: EngineState) -> AlignmentState {
    match s {
        EngineState::Searching => AlignmentState::Searching,
        EngineState::Tracking => AlignmentState::Tracking,
        EngineState::Realigning => AlignmentState::Realigning,
        EngineState::Lost => AlignmentState::Lost,
        EngineState::Confirming => AlignmentState::Confirming,
    }
}

/// The IPC reason code of the engine's confirmation reason.
pub fn reason_code(r: Option<EngineReason>) -> ConfirmReason {
    match r {
        None => ConfirmReason::None,
        Some(EngineReason::TooFewPairs) => ConfirmReason::TooFewPairs,
        Some(EngineReason::TooFewDistinctTurns) => ConfirmReason::TooFewDistinctTurns,
        Some(EngineReason::HandednessUndecided) => ConfirmReason::HandednessUndecided,
        Some(EngineReason::RotationSigma) => ConfirmReason::RotationSigma,
        Some(EngineReason::PositionSigma) => ConfirmReason::PositionSigma,
        Some(EngineReason::HeightSigma) => ConfirmReason::HeightSigma,
        Some(EngineReason::FitChanged) => ConfirmReason::FitChanged,
    }
}

/// The frame poses and layouts are published in: a map id and whether the
/// daemon is localised in a saved map. Until a saved map is relocalised in,
/// the frame is the session's own, with a fresh random id at every start,
/// so an application sees a restart as a change of frame, not as motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MapFrame {
    /// Id of the map the frame belongs to (never 0).
    pub map_id: u64,
    /// Which kind of frame it is.
    pub localization: LocalizationState,
}

impl MapFrame {
    /// A new session frame with a random id.
    pub fn new_session() -> Self {
        Self {
            map_id: rand::random::<u64>().max(1),
            localization: LocalizationState::Session,
        }
    }
}

/// What the daemon adds to the engine's status.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StatusExtras {
    /// Keyframe counter of the daemon.
    pub keyframe_id: u64,
    /// Stamp, ns.
    pub stamp_ns: u64,
    /// Added to the engine's epoch (the epoch of a restored state), so epochs
    /// keep increasing across restarts.
    pub epoch_offset: u64,
    /// Candidates dropped because the engine fell behind.
    pub dropped_keyframes: u64,
    /// `STALE_*` bits.
    pub stale_sensors: u32,
    /// The frame poses are in; `None` before the daemon has one (tests).
    pub frame: Option<MapFrame>,
    /// Layout updates skipped to keep the pose path on time.
    pub layouts_skipped: u64,
    /// Label images skipped to keep the pose path on time.
    pub labels_skipped: u64,
}

/// Maps the engine's alignment status to the IPC struct.
pub fn status_message(s: &EngineStatus, x: &StatusExtras) -> AlignmentStatus {
    let mut m = AlignmentStatus {
        schema_version: SCHEMA_VERSION,
        state: state_code(s.state) as u32,
        keyframe_id: x.keyframe_id,
        stamp_ns: x.stamp_ns,
        epoch: s.epoch + x.epoch_offset,
        keyframes_since_change: s.keyframes_since_change,
        dropped_keyframes: x.dropped_keyframes,
        support: s.support,
        confidence: s.confidence,
        live_hypotheses: s.hypotheses as u32,
        stale_sensors: x.stale_sensors,
        handedness: Handedness::Unknown as u32,
        sigma3_rotation: s.sigma3.map_or(f64::NAN, |u| u.rotation),
        sigma3_position: s.sigma3.map_or(f64::NAN, |u| u.position),
        sigma3_height: s.sigma3.map_or(f64::NAN, |u| u.height),
        mono_to_unix_ns: mono_to_unix_ns(),
        reason: reason_code(s.confirm_reason) as u32,
        localization: x.frame.map_or(0, |f| f.localization as u32),
        map_id: x.frame.map_or(0, |f| f.map_id),
        layouts_skipped: x.layouts_skipped,
        labels_skipped: x.labels_skipped,
        ..Default::default()
    };
    if let Some(h) = &s.best {
        m.has_hypothesis = 1;
        m.d = h.d;
        m.phi = h.phi;
        m.o = [h.o.x, h.o.y];
        m.r_g = row_major(&h.r_g);
        m.handedness = if h.mirrored {
            Handedness::Mirrored as u32
        } else {
            Handedness::Upright as u32
        };
    }
    m
}

fn row_major(m: &Matrix3<f64>) -> [f64; 9] {
    let mut out = [0.0; 9];
    for r in 0..3 {
        for c in 0..3 {
            out[r * 3 + c] = m[(r, c)];
        }
    }
    out
}

/// The aligned pose of a keyframe. The camera pose is published only while
/// the alignment is usable (Tracking): while confirming or realigning, poses
/// continue from the LiDAR alone (`camera_valid = 0`). `mono_to_unix_ns` is
/// measured now (publish time).
#[allow(clippy::too_many_arguments)]
pub fn pose_message(
    keyframe_id: u64,
    stamp_ns: u64,
    epoch: u64,
    state: AlignmentState,
    frame: MapFrame,
    lidar_pose: &Se2,
    lidar_covariance: &Matrix3<f64>,
    camera_pose: Option<&Isometry3<f64>>,
) -> AlignedPose {
    let mut m = AlignedPose {
        schema_version: SCHEMA_VERSION,
        alignment_state: state as u32,
        keyframe_id,
        stamp_ns,
        epoch,
        lidar_pose: [lidar_pose.x, lidar_pose.y, lidar_pose.theta],
        lidar_covariance: row_major(lidar_covariance),
        camera_orientation: [0.0, 0.0, 0.0, 1.0],
        mono_to_unix_ns: mono_to_unix_ns(),
        map_id: frame.map_id,
        localization: frame.localization as u32,
        ..Default::default()
    };
    if let Some(t) = camera_pose {
        let p = t.translation.vector;
        m.camera_position = [p.x, p.y, p.z];
        let q: &UnitQuaternion<f64> = &t.rotation;
        m.camera_orientation = [q.i, q.j, q.k, q.w];
        m.camera_valid = 1;
    }
    m
}

/// Fills a (loaned, default-initialised) layout message from the floor plan,
/// capped to the message's arrays. Returns true when something was cut.
pub fn fill_layout(
    m: &mut Layout,
    plan: &FloorPlan,
    keyframe_id: u64,
    stamp_ns: u64,
    epoch: u64,
    frame: MapFrame,
) -> bool {
    m.schema_version = SCHEMA_VERSION;
    m.map_id = frame.map_id;
    m.localization = frame.localization as u32;
    m.keyframe_id = keyframe_id;
    m.stamp_ns = stamp_ns;
    m.epoch = epoch;
    let nw = plan.walls.len().min(MAX_WALLS);
    for (dst, w) in m.walls.iter_mut().zip(&plan.walls[..nw]) {
        *dst = Wall {
            id: w.id,
            support: w.support,
            a: [w.segment.a.x, w.segment.a.y],
            b: [w.segment.b.x, w.segment.b.y],
        };
    }
    m.wall_count = nw as u32;
    let nc = plan.corners.len().min(MAX_CORNERS);
    for (dst, c) in m.corners.iter_mut().zip(&plan.corners[..nc]) {
        *dst = [c.x, c.y];
    }
    m.corner_count = nc as u32;
    let nr = plan.region.len().min(MAX_REGION_VERTICES);
    for (dst, c) in m.region.iter_mut().zip(&plan.region[..nr]) {
        *dst = [c.x, c.y];
    }
    m.region_count = nr as u32;
    nw < plan.walls.len() || nc < plan.corners.len() || nr < plan.region.len()
}

/// The header of a label image.
pub fn labels_header(keyframe_id: u64, stamp_ns: u64, epoch: u64, w: u32, h: u32) -> LabelsHeader {
    LabelsHeader {
        schema_version: SCHEMA_VERSION,
        _reserved: 0,
        keyframe_id,
        stamp_ns,
        epoch,
        width: w,
        height: h,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use layoutd_fusion::engine::PlanWall;
    use layoutd_fusion::geometry::Segment2;
    use nalgebra::Point2;

    #[test]
    fn no_return_samples_are_skipped() {
        let s = [
            LidarSample {
                angle_rad: 0.5,
                range_m: 2.0,
                quality: 40,
                ..Default::default()
            },
            LidarSample {
                angle_rad: 0.6,
                range_m: 0.0,
                flags: SAMPLE_FLAG_NO_RETURN,
                ..Default::default()
            },
            LidarSample {
                angle_rad: 0.7,
                range_m: 3.0,
                flags: SAMPLE_FLAG_NO_RETURN,
                ..Default::default()
            },
        ];
        let mut out = Vec::new();
        returns_from_samples(&s, &mut out);
        assert_eq!(out.len(), 1);
        assert!((out[0].angle - 0.5).abs() < 1e-7 && (out[0].range - 2.0).abs() < 1e-7);
        assert_eq!(out[0].quality, 40);
    }

    #[test]
    fn config_maps_to_engine_params() {
        let mut c = Config::default();
        c.daemon.keyframe.distance_m = 0.12;
        c.daemon.keyframe.rotation_rad = 0.3;
        c.daemon.alignment.ransac_iterations = 40;
        c.daemon.alignment.handedness = ConfigHandedness::Mirrored;
        c.daemon.alignment.epipolar_max_px = 2.5;
        c.daemon.alignment.max_tilt_rad = 0.01;
        let p = engine_params(&c, Some((960, 540)));
        assert_eq!(p.align.epipolar, EpipolarTest::Sampson { max_px: 2.5 });
        assert_eq!(p.align.epipolar_max_tilt, 0.01);
        assert_eq!(p.odometry.keyframe_distance, 0.12);
        assert_eq!(p.odometry.keyframe_angle, 0.3);
        assert_eq!(p.align.ransac_iterations, 40);
        assert_eq!(p.align.handedness, HandednessMode::Mirrored);
        assert_eq!((p.intrinsics.width, p.intrinsics.height), (960, 540));
        assert!((p.intrinsics.fx - 1064.2 / 2.0).abs() < 1e-9);
        assert!(p.segmentation_size.is_none());
    }

    #[test]
    fn layout_is_capped_to_the_arrays() {
        let wall = |i: u32| PlanWall {
            id: i,
            segment: Segment2::new(
                Point2::new(0.0, f64::from(i)),
                Point2::new(1.0, f64::from(i)),
            ),
            support: 3,
        };
        let plan = FloorPlan {
            walls: (1..=(MAX_WALLS as u32 + 10)).map(wall).collect(),
            corners: vec![Point2::new(1.0, 2.0)],
            region: vec![
                Point2::new(0.0, 0.0),
                Point2::new(1.0, 0.0),
                Point2::new(1.0, 1.0),
            ],
        };
        let mut m = Layout::default();
        let frame = MapFrame::new_session();
        assert!(fill_layout(&mut m, &plan, 7, 99, 2, frame));
        assert_eq!(m.map_id, frame.map_id);
        assert_ne!(m.map_id, 0);
        assert_eq!(m.localization, LocalizationState::Session as u32);
        assert_eq!(m.wall_count as usize, MAX_WALLS);
        assert_eq!(m.walls[4].id, 5);
        assert_eq!(m.walls[4].a, [0.0, 5.0]);
        assert_eq!((m.corner_count, m.region_count), (1, 3));
        assert_eq!((m.keyframe_id, m.stamp_ns, m.epoch), (7, 99, 2));
        let small = FloorPlan {
            walls: vec![wall(1)],
            ..plan
        };
        let mut m = Layout::default();
        assert!(!fill_layout(&mut m, &small, 1, 1, 0, frame));
    }

    #[test]
    fn status_maps_state_best_and_extras() {
        let s = EngineStatus {
            state: EngineState::Realigning,
            epoch: 2,
            hypotheses: 3,
            ..Default::default()
        };
        let x = StatusExtras {
            keyframe_id: 10,
            epoch_offset: 5,
            dropped_keyframes: 4,
            stale_sensors: layoutd_ipc::STALE_CAMERA,
            ..Default::default()
        };
        let m = status_message(&s, &x);
        assert_eq!(m.state, AlignmentState::Realigning as u32);
        assert_eq!((m.epoch, m.dropped_keyframes, m.live_hypotheses), (7, 4, 3));
        assert_eq!(m.has_hypothesis, 0);
        assert_eq!(m.stale_sensors, layoutd_ipc::STALE_CAMERA);
        assert!(m.sigma3_rotation.is_nan() && m.sigma3_height.is_nan());
        assert_eq!(m.reason, ConfirmReason::None as u32);
        assert!(m.mono_to_unix_ns > 0);
        assert_eq!((m.map_id, m.layouts_skipped), (0, 0));
    }

    #[test]
    fn poses_carry_the_frame_and_the_clock_offset() {
        let frame = MapFrame::new_session();
        let m = pose_message(
            3,
            10,
            1,
            AlignmentState::Tracking,
            frame,
            &Se2::identity(),
            &Matrix3::identity(),
            None,
        );
        assert_eq!(m.map_id, frame.map_id);
        assert_eq!(
            LocalizationState::from_code(m.localization),
            Some(LocalizationState::Session)
        );
        assert!(m.mono_to_unix_ns > 0);
        assert_eq!(m.camera_valid, 0);
        // A restart is a new session frame.
        assert_ne!(MapFrame::new_session().map_id, frame.map_id);
    }

    #[test]
    fn confirming_maps_with_its_reason_and_sigma() {
        let s = EngineStatus {
            state: EngineState::Confirming,
            confirm_reason: Some(EngineReason::HeightSigma),
            sigma3: Some(layoutd_fusion::align::Uncertainty3 {
                rotation: 0.004,
                position: 0.015,
                height: 0.02,
                heading: 0.003,
                vertical: 0.002,
                evidence_vertical: 0.002,
                variance_factor: 1.2,
            }),
            ..Default::default()
        };
        let m = status_message(&s, &StatusExtras::default());
        assert_eq!(
            AlignmentState::from_code(m.state),
            Some(AlignmentState::Confirming)
        );
        assert_eq!(
            ConfirmReason::from_code(m.reason),
            Some(ConfirmReason::HeightSigma)
        );
        assert_eq!(
            (m.sigma3_rotation, m.sigma3_position, m.sigma3_height),
            (0.004, 0.015, 0.02)
        );
    }
}
