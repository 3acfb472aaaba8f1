//! Fused localisation (docs/design.md §8) in the simulated 50 m corridor with
//! featureless parallel walls (`sim/scenarios/corridor.toml`).
//!
//! Two engines are fed the same simulated keyframes exactly as the offline
//! runner feeds them (scan -> `ScanTracker` -> `KeyframeEngine`): one
//! LiDAR-only (`planar.enabled = false`), one fused. Their keyframe poses
//! are compared with the simulator's truth: the drift along the corridor's
//! axis at the end, over the distance travelled. The corridor length is the
//! extent along the axis of the reconstructed walls across the axis (end
//! walls and alcove sides) against the truth's.
//!
//! The test runs the first [`KEYFRAMES`] keyframes (the weave, then about
//! 5 m of straight corridor where scan matching slides) at half image
//! resolution, LiDAR-only from the odometry's poses, to stay within tens of
//! seconds; the example
//! `cargo run --release -p layoutd-sim --example corridor_drift` runs the
//! whole 50 m at full resolution and reports the corridor length
//! (`CORRIDOR_DEBUG=1` prints what the fusion did per keyframe).
#![allow(dead_code)]

use layoutd_dataset::parse_scan;
use layoutd_fusion::engine::EngineParams;
use layoutd_fusion::eval::{corner_rmse, f_score, register_plans, truth_corners, truth_region};
use layoutd_fusion::geometry::{Se2, Segment2};
use layoutd_fusion::pipeline::{FrameRef, KeyframeStage, PoseSource, ScanStage, Selection};
use layoutd_sim::scenario::Scenario;
use layoutd_sim::simulator::Simulator;
use nalgebra::Vector2;

/// Keyframes of the test run.
pub const KEYFRAMES: usize = 70;

/// One engine's result against the truth.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Path length of the truth (m).
    pub travelled: f64,
    /// Signed end error along the corridor axis (m).
    pub axis_error: f64,
    /// End position error (m).
    pub end_error: f64,
    /// Largest |axis error| over the run (m).
    pub max_axis_error: f64,
    /// Extent along the axis of the reconstructed cross-axis walls (m).
    pub span: Option<f64>,
    /// Keyframes whose visual motion was fused.
    pub visual_fused: usize,
    /// RMS keyframe position error over the run (m).
    pub position_rmse: f64,
    /// Floor plan: RMSE of the wall intersections after registration (m).
    pub corner_rmse: Option<f64>,
    /// Floor plan: F-score of the floor region (within the truth's box).
    pub f_score: Option<f64>,
}

/// Both runs and the truth's cross-axis wall extent over the same walls.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// Keyframes run.
    pub keyframes: usize,
    /// LiDAR only.
    pub lidar: Outcome,
    /// Fused.
    pub fused: Outcome,
    /// The truth's extent of the cross-axis walls seen (m).
    pub span_truth: f64,
}

/// Extent along `axis` of the walls across it (within 15 degrees of the
/// normal, at least `min_len` long), in the world frame.
fn cross_span(walls: &[Segment2], axis: &Vector2<f64>, min_len: f64) -> Option<(f64, f64)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for w in walls {
        if w.length() < min_len || w.direction().dot(axis).abs() > 15f64.to_radians().sin() {
            continue;
        }
        let m = nalgebra::center(&w.a, &w.b).coords.dot(axis);
        lo = lo.min(m);
        hi = hi.max(m);
    }
    (hi > lo).then_some((lo, hi))
}

/// Runs the corridor, both engines; `keyframes: None` runs all of it,
/// `half_resolution` renders 960x540 images (the paper camera scaled).
pub fn compare(keyframes: Option<usize>, half_resolution: bool) -> Comparison {
    compare_scenario("corridor", keyframes, half_resolution, true)
}

/// [`compare`] on any built-in scenario (the axis is the world's x axis).
/// Without `lidar_engine` the LiDAR-only poses are the odometry's (what a
/// LiDAR-only engine outputs for an upright LiDAR) and its plan is not
/// built, which halves the cost.
pub fn compare_scenario(
    name: &str,
    keyframes: Option<usize>,
    half_resolution: bool,
    lidar_engine: bool,
) -> Comparison {
    let mut scenario = Scenario::builtin(name).expect("built-in scenario");
    scenario.spec.trajectory.max_keyframes = keyframes;
    if half_resolution {
        scenario.spec.camera.scale_to(960, 540);
    }
    let sim = Simulator::new(scenario).expect("simulator");
    let k = sim.intrinsics();
    let mut base = EngineParams::new(k);
    base.segmentation_size = None;
    let mut lidar_params = base.clone();
    lidar_params.planar.enabled = false;
    let mut fused_params = base;
    fused_params.planar.enabled = true;

    // One scan stage feeding two keyframe stages (LiDAR-only and fused).
    let mut tracker = ScanStage::new(&fused_params, Selection::EveryScan);
    let mut engines = [
        lidar_engine.then(|| KeyframeStage::new(lidar_params, None)),
        Some(KeyframeStage::new(fused_params, None)),
    ];
    let w0 = sim.world_from_map();
    // The corridor runs along the world's x axis.
    let axis_map = Se2::new(0.0, 0.0, -w0.theta).rotation() * Vector2::x();
    let mut travelled = 0.0;
    let mut prev_truth: Option<Se2> = None;
    let mut last = [Se2::identity(); 2];
    let mut max_axis = [0.0f64; 2];
    let mut sq = [0.0f64; 2];
    let mut fused_count = [0usize; 2];
    let mut truth = Se2::identity();
    let n = sim.keyframes().len();
    for (id, kf) in sim.keyframes().iter().enumerate() {
        let text = sim.scan_at(kf.scan_start_ns).to_dataset_text();
        let returns = parse_scan("corridor", &text).expect("simulated scan parses");
        let tracked = tracker
            .track(&returns, kf.frame_ns)
            .expect("scan registers")
            .expect("every scan is a keyframe");
        let frame = sim.frame_at(kf.frame_ns);
        let image = FrameRef {
            pixels: &frame.pixels,
            width: frame.width,
            height: frame.height,
        };
        truth = w0.inverse().compose(&kf.pose);
        if let Some(p) = prev_truth {
            travelled += (truth.translation() - p.translation()).norm();
        }
        prev_truth = Some(truth);
        for (e, engine) in engines.iter_mut().enumerate() {
            let Some(engine) = engine else {
                // LiDAR-only without an engine: the odometry's pose.
                let p = tracked.pose;
                last[e] = p;
                let err = (p.translation() - truth.translation()).dot(&axis_map);
                max_axis[e] = max_axis[e].max(err.abs());
                sq[e] += (p.translation() - truth.translation()).norm_squared();
                continue;
            };
            let out = engine.process(&tracked, Some(image), false, |_| {}).pose;
            assert_eq!(out.source, PoseSource::Fused, "keyframe {id}");
            last[e] = out.lidar_pose;
            let err = (out.lidar_pose.translation() - truth.translation()).dot(&axis_map);
            max_axis[e] = max_axis[e].max(err.abs());
            sq[e] += (out.lidar_pose.translation() - truth.translation()).norm_squared();
            if e == 1 && std::env::var_os("CORRIDOR_DEBUG").is_some() {
                if let Some(s) = engine.engine().planar_step() {
                    println!(
                        "kf {id} h {:?} usable {} tracks {} err {:+.3} icp {:?} visual {:?} used {} chi2 {:?} older {}",
                        engine.alignment().map(|h| (h.d, h.phi, h.o.x, h.o.y)),
                        out.status.usable,
                        out.tracks,
                        err,
                        s.icp.map(|m| m.motion),
                        s.visual.as_ref().map(|v| v.as_ref().map(|v| (v.estimate.motion, v.inliers, v.floor_candidates))),
                        s.visual_used,
                        s.disagreement_chi2,
                        s.older_edges
                    );
                }
            }
            if engine.engine().planar_step().is_some_and(|s| s.visual_used) {
                fused_count[e] += 1;
            }
        }
    }
    // Walls in the world frame: the plan is in the map frame (upright LiDAR).
    let to_world = |s: &Segment2| s.transformed(&w0);
    let truth_walls: Vec<Segment2> = sim.world().plan().iter().map(|(_, s)| *s).collect();
    let x_axis = Vector2::x();
    let truth_map: Vec<Segment2> = truth_walls
        .iter()
        .map(|s| s.transformed(&w0.inverse()))
        .collect();
    let outcome = |e: usize, engine: &Option<KeyframeStage>| {
        let plan = engine
            .as_ref()
            .map(|en| en.engine().plan(false))
            .unwrap_or_default();
        let walls: Vec<Segment2> = plan.walls.iter().map(|w| to_world(&w.segment)).collect();
        let segs: Vec<Segment2> = plan.walls.iter().map(|w| w.segment).collect();
        let reg = register_plans(&segs, &truth_map);
        Outcome {
            position_rmse: (sq[e] / n.max(1) as f64).sqrt(),
            corner_rmse: reg
                .as_ref()
                .and_then(|t| corner_rmse(&plan.corners, &truth_corners(&truth_map), t)),
            f_score: reg
                .as_ref()
                .and_then(|t| f_score(&plan.region, &truth_region(&truth_map), t, 0.05, true)),
            travelled,
            axis_error: (last[e].translation() - truth.translation()).dot(&axis_map),
            end_error: (last[e].translation() - truth.translation()).norm(),
            max_axis_error: max_axis[e],
            span: cross_span(&walls, &x_axis, 0.3).map(|(lo, hi)| hi - lo),
            visual_fused: fused_count[e],
        }
    };
    // Truth: the cross-axis walls the LiDAR could have seen (within its
    // range of the path).
    let reach = sim.scenario().spec.lidar.max_range_m;
    let end_world = w0.compose(&truth);
    let seen: Vec<Segment2> = truth_walls
        .iter()
        .filter(|s| {
            let m = nalgebra::center(&s.a, &s.b);
            m.x <= end_world.x + reach && m.x >= 0.0 - 1e-9
        })
        .copied()
        .collect();
    let span_truth = cross_span(&seen, &x_axis, 0.3)
        .map(|(lo, hi)| hi - lo)
        .unwrap_or(0.0);
    Comparison {
        keyframes: n,
        lidar: outcome(0, &engines[0]),
        fused: outcome(1, &engines[1]),
        span_truth,
    }
}

/// Prints a comparison.
pub fn report(c: &Comparison) {
    for (name, o) in [("lidar-only", &c.lidar), ("fused", &c.fused)] {
        println!(
            "{name:>10}: {} keyframes, travelled {:.2} m, axis drift {:+.3} m ({:.2} %), \
             max |axis error| {:.3} m, end error {:.3} m, cross-wall span {} (truth {:.2} m), \
             visual fused on {} keyframes, position RMSE {:.3} m, plan corner RMSE {}, \
             F-score {}",
            c.keyframes,
            o.travelled,
            o.axis_error,
            100.0 * o.axis_error.abs() / o.travelled,
            o.max_axis_error,
            o.end_error,
            o.span
                .map(|s| format!(
                    "{s:.2} m ({:+.2} %)",
                    100.0 * (s - c.span_truth) / c.span_truth
                ))
                .unwrap_or_else(|| "none".into()),
            c.span_truth,
            o.visual_fused,
            o.position_rmse,
            o.corner_rmse
                .map(|v| format!("{v:.3} m"))
                .unwrap_or_else(|| "none".into()),
            o.f_score
                .map(|v| format!("{:.2} %", 100.0 * v))
                .unwrap_or_else(|| "none".into()),
        );
    }
}

#[test]
fn fused_poses_do_not_slide_along_the_corridor() {
    let c = compare_scenario("corridor", Some(KEYFRAMES), true, false);
    report(&c);
    let lidar = c.lidar.axis_error.abs() / c.lidar.travelled;
    let fused = c.fused.axis_error.abs() / c.fused.travelled;
    // The scenario must defeat scan matching along the axis. LiDAR-only
    // drifted 15.3 % here while the ICP residual was measured to the nearest
    // local-map point, which made every step creep back towards its initial
    // guess; measured to the fitted local line it drifts about 2.2 % (still
    // a corridor a fifth short over the whole 50 m), so the precondition is
    // 1.5 %, and the fused drift must be at most 1 % and a quarter of it.
    // (A fifth until the vertical needed three agreeing frames counted in
    // distinct lines, docs/design.md §6.1: the camera now joins 7 keyframes
    // later here, 46 fused keyframes of 70 instead of 53, and the drift over
    // these first 10 m went from 0.02 % to 0.44 %, against 2.18 % without.)
    assert!(
        lidar >= 0.015,
        "LiDAR-only drift {:.2} % (the scenario is not degenerate enough)",
        100.0 * lidar
    );
    assert!(fused <= 0.01, "fused drift {:.2} %", 100.0 * fused);
    assert!(
        fused <= lidar / 4.0,
        "fused drift {:.2} % against LiDAR-only {:.2} %",
        100.0 * fused,
        100.0 * lidar
    );
    assert!(
        c.fused.visual_fused > c.keyframes / 2,
        "{}",
        c.fused.visual_fused
    );
    assert_eq!(c.lidar.visual_fused, 0);
}

#[test]
fn fusion_does_not_degrade_a_well_constrained_room() {
    // Full resolution: the vertical vanishing point (hence the alignment)
    // needs it in this scene.
    let c = compare_scenario("room", Some(24), false, true);
    report(&c);
    // The camera does take part (the check is not vacuous) ...
    assert!(c.fused.visual_fused >= 10, "{}", c.fused.visual_fused);
    // ... and nothing gets worse.
    assert!(
        c.fused.position_rmse <= c.lidar.position_rmse + 0.002,
        "position RMSE {} vs LiDAR-only {}",
        c.fused.position_rmse,
        c.lidar.position_rmse
    );
    if let (Some(f), Some(l)) = (c.fused.corner_rmse, c.lidar.corner_rmse) {
        assert!(f <= l + 0.005, "corner RMSE {f} vs LiDAR-only {l}");
    }
    if let (Some(f), Some(l)) = (c.fused.f_score, c.lidar.f_score) {
        assert!(f >= l - 0.005, "F-score {f} vs LiDAR-only {l}");
    }
}
