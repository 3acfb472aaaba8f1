//! The simulator's keyframes through the whole engine, fed as the offline
//! runner and the daemon feed them (the same `fusion::pipeline`: its scan
//! stage per scan, its keyframe stage per keyframe, full-size frames), with
//! the alignment's errors against the simulator's truth. Shared by `bump_pipeline.rs` and
//! `examples/bump_bias.rs`.
#![allow(dead_code)]

use layoutd_dataset::parse_scan;
use layoutd_fusion::align::Hypothesis;
use layoutd_fusion::engine::{EngineParams, KeyframeEngine, KeyframeOutput};
use layoutd_fusion::pipeline::{FrameRef, Pipeline, PoseSource, Selection};
use layoutd_sim::simulator::{Extrinsic, Simulator};
use layoutd_sim::trajectory::Keyframe;
use layoutd_sim::Frame;
use nalgebra::{Matrix3, Vector3};

/// Engine parameters for a simulator run: the defaults, labels at a quarter
/// size (whether they exist is what the tests check).
///
/// The odometry keeps its own keyframe thresholds (0.1 m / 0.1 rad), as
/// `align_handedness.rs` runs it: its local map then holds the scans 10 cm
/// apart.
pub fn sim_params(sim: &Simulator) -> EngineParams {
    let k = sim.intrinsics();
    let mut params = EngineParams::new(k);
    params.segmentation_size = Some((k.width / 4, k.height / 4));
    params
}

/// What `run_engine` hands over for each keyframe.
pub struct Step<'a> {
    /// 0-based index of the simulator keyframe.
    pub index: usize,
    /// The simulator's keyframe.
    pub keyframe: &'a Keyframe,
    /// Its image.
    pub frame: &'a Frame,
    /// What the engine produced.
    pub output: &'a KeyframeOutput,
    /// The engine after the keyframe.
    pub engine: &'a KeyframeEngine,
    /// The truth at the keyframe's image.
    pub truth: &'a Extrinsic,
}

/// Runs every keyframe of `sim` through a fresh engine. With `true_poses`
/// the LiDAR poses are the simulator's (map frame) instead of the
/// odometry's, to tell the odometry's errors from the alignment's.
pub fn run_engine(
    sim: &Simulator,
    params: EngineParams,
    true_poses: bool,
    on_keyframe: impl FnMut(&Step<'_>),
) {
    run_engine_selecting(sim, params, true_poses, None, on_keyframe)
}

/// [`run_engine`], with `select = Some((distance_m, rotation_rad))` handing
/// the engine only the scans the odometry makes keyframes with those
/// thresholds, as the daemon does (its defaults are 0.15 m / 0.2 rad: about
/// every other keyframe of the simulator's).
pub fn run_engine_selecting(
    sim: &Simulator,
    params: EngineParams,
    true_poses: bool,
    select: Option<(f64, f64)>,
    mut on_keyframe: impl FnMut(&Step<'_>),
) {
    let selection = match select {
        Some(_) => Selection::Odometry,
        None => Selection::EveryScan,
    };
    let mut pipeline = Pipeline::new(params, None, selection);
    if let Some((distance, angle)) = select {
        pipeline.scans().set_keyframe_thresholds(distance, angle);
    }
    for (index, kf) in sim.keyframes().iter().enumerate() {
        let text = sim.scan_at(kf.scan_start_ns).to_dataset_text();
        let returns = parse_scan("sim", &text).expect("simulated scan parses");
        let tracked = pipeline
            .scans()
            .track(&returns, kf.frame_ns)
            .expect("scan registers");
        let Some(mut tracked) = tracked else {
            continue;
        };
        if true_poses {
            tracked.pose = sim.map_pose_at(kf.scan_start_ns);
        }
        let frame = sim.frame_at(kf.frame_ns);
        let image = FrameRef {
            pixels: &frame.pixels,
            width: frame.width,
            height: frame.height,
        };
        let report = pipeline
            .keyframes_mut()
            .process(&tracked, Some(image), false, |_| {});
        assert_eq!(report.pose.source, PoseSource::Fused, "keyframe");
        let p = report.pose;
        let output = KeyframeOutput {
            id: p.id,
            stamp_ns: p.stamp_ns,
            lidar_pose: p.lidar_pose,
            lidar_covariance: p.lidar_covariance,
            camera_pose: p.camera_pose,
            status: p.status,
            plan: report.plan.expect("a fused keyframe has a plan"),
            labels: report.labels.map(|l| l.data),
            tracks: p.tracks,
        };
        let truth = sim.extrinsic_at(kf.frame_ns);
        on_keyframe(&Step {
            index,
            keyframe: kf,
            frame: &frame,
            output: &output,
            engine: pipeline.keyframes().engine(),
            truth: &truth,
        });
    }
}

/// Errors of a hypothesis against the truth: rotation (deg), camera
/// position in the XY plane (m), height (m), all as absolute values.
/// `T_lidar_cam` is in the physical LiDAR frame, the un-mirrored frame the
/// hypothesis' camera pose is in.
pub fn alignment_error(h: &Hypothesis, truth: &Extrinsic) -> [f64; 3] {
    let ours = h.camera_pose_in_lidar();
    let t = &truth.t_lidar_cam;
    [
        (t.rotation.inverse() * ours.rotation).angle().to_degrees(),
        (t.translation.vector.xy() - ours.translation.vector.xy()).norm(),
        (h.d - truth.camera_height).abs(),
    ]
}

/// The true vertical (towards the floor) in the camera frame.
pub fn true_vertical(truth: &Extrinsic) -> Vector3<f64> {
    truth.t_lidar_cam.rotation.inverse() * Vector3::new(0.0, 0.0, -1.0)
}

/// The vertical (towards the floor) of a top-down rotation `R_g` (its third
/// row), in the camera frame.
pub fn r_g_vertical(r_g: &Matrix3<f64>) -> Vector3<f64> {
    r_g.row(2).transpose().normalize()
}

/// Signed errors of a hypothesis: yaw of its camera about the world's
/// vertical (deg, estimate minus truth), camera position (x, y, m) and
/// height (m, estimate minus truth).
pub fn signed_error(h: &Hypothesis, truth: &Extrinsic) -> (f64, [f64; 2], f64) {
    let ours = h.camera_pose_in_lidar();
    let t = &truth.t_lidar_cam;
    // Heading of the optical axis in the XY plane.
    let yaw = |r: &nalgebra::UnitQuaternion<f64>| {
        let z = r * Vector3::z();
        z.y.atan2(z.x)
    };
    let dyaw = layoutd_fusion::geometry::wrap_angle(yaw(&ours.rotation) - yaw(&t.rotation));
    let dp = ours.translation.vector.xy() - t.translation.vector.xy();
    (dyaw.to_degrees(), [dp.x, dp.y], h.d - truth.camera_height)
}
