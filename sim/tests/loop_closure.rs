//! Loop closure (docs/design.md §8.4) on the simulator.
//!
//! One scan stage feeds two keyframe stages the same keyframes, exactly as
//! the offline runner does: one with loop closure, one without. So "with"
//! and "without" are the same run, the same scans and images, the same
//! odometry. The LiDAR's angle encoder is given a scale error
//! (`lidar.angle_scale_error`): scan matching then over-turns every turn, a
//! turn-gain bias, and a loop driven several times drifts.
//!
//! Measured against the simulator's truth: the end position error, the
//! largest position error, closures that are wrong (a loop edge whose
//! measured motion is more than 0.2 m or 3 deg from the true motion between
//! its keyframes), and doubled walls in the wall map (two walls within 5 deg,
//! 5-60 cm apart, overlapping by at least 0.5 m: one wall drawn twice).
//!
//! The tests here run 3 laps at 320x180; the 10-lap measurement is
//! `cargo run --release -p layoutd-sim --example loop_closure`.
#![allow(dead_code)]

use layoutd_dataset::parse_scan;
use layoutd_fusion::engine::EngineParams;
use layoutd_fusion::geometry::{wrap_angle, Se2, Segment2};
use layoutd_fusion::lidar::motion_between;
use layoutd_fusion::pipeline::{FrameRef, KeyframeStage, ScanStage, Selection};
use layoutd_fusion::planar::LoopOutcome;
use layoutd_sim::scenario::Scenario;
use layoutd_sim::simulator::Simulator;
use std::time::Instant;

/// The soak loop (one lap, start pose = end pose).
pub const SOAK_LOOP: &str = include_str!("../scenarios/soak_loop.toml");

/// Two identical rooms joined by a corridor (for false closures).
pub const TWIN_ROOMS: &str = include_str!("scenarios/twin_rooms.toml");

/// One engine's figures.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    /// End position error (m).
    pub end_error: f64,
    /// End heading error (rad).
    pub end_heading_error: f64,
    /// Largest position error over the run (m).
    pub max_error: f64,
    /// Walls in the wall map (at least 0.5 m long).
    pub walls: usize,
    /// Doubled wall pairs (see the module doc).
    pub doubled_walls: usize,
    /// Loop closures kept.
    pub closures: u64,
    /// Closures whose measurement was off the truth when made (0.2 m or
    /// 3 deg).
    pub false_closures: usize,
    /// Attempts rejected as ambiguous.
    pub ambiguous: u64,
    /// Map rebuilds.
    pub rebuilds: u64,
    /// Keyframes in the loop graph, and those whose scan it keeps.
    pub kept: (usize, usize),
    /// Wall time of the keyframes that closed a loop (graph, and the map
    /// rebuild where there was one), ms.
    pub closure_ms: Vec<f64>,
}

/// Both engines over one run.
#[derive(Debug, Clone, Default)]
pub struct LoopRun {
    /// Keyframes.
    pub keyframes: usize,
    /// Path length of the truth (m).
    pub travelled: f64,
    /// Without loop closure.
    pub without: Outcome,
    /// With loop closure.
    pub with: Outcome,
}

/// `text` (a scenario with one lap from its start back to it) driven `laps`
/// times with the LiDAR's angle scale error `angle_scale`, at `width` x
/// `width * 9/16` pixels.
pub fn run(name: &str, text: &str, laps: usize, angle_scale: f64, width: u32) -> LoopRun {
    run_tuned(name, text, laps, angle_scale, width, |_| {})
}

/// [`run`] with the engines' parameters changed by `tune`.
pub fn run_tuned(
    name: &str,
    text: &str,
    laps: usize,
    angle_scale: f64,
    width: u32,
    tune: impl Fn(&mut EngineParams),
) -> LoopRun {
    let mut scenario = Scenario::from_toml_str(name, text).expect("scenario parses");
    if let Some(w) = scenario.spec.trajectory.waypoints.clone() {
        let mut all = w.clone();
        for _ in 1..laps {
            all.extend_from_slice(&w[1..]);
        }
        scenario.spec.trajectory.waypoints = Some(all);
    }
    scenario.spec.lidar.angle_scale_error = angle_scale;
    scenario.spec.camera.scale_to(width, width * 9 / 16);
    let sim = Simulator::new(scenario).expect("simulator");
    let mut base = EngineParams::new(sim.intrinsics());
    base.segmentation_size = None;
    tune(&mut base);
    let mut without = base.clone();
    without.loops.enabled = false;
    let with = base;

    let mut tracker = ScanStage::new(&with, Selection::EveryScan);
    let mut engines = [
        KeyframeStage::new(without, None),
        KeyframeStage::new(with, None),
    ];
    let w0 = sim.world_from_map();
    let mut truth: Vec<Se2> = Vec::new();
    let mut last = [Se2::identity(); 2];
    let mut max_error = [0.0f64; 2];
    let mut closure_ms: [Vec<f64>; 2] = Default::default();
    let mut false_closures = [0usize; 2];
    let mut travelled = 0.0;
    for kf in sim.keyframes() {
        let text = sim.scan_at(kf.scan_start_ns).to_dataset_text();
        let returns = parse_scan(name, &text).expect("simulated scan parses");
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
        let t = w0.inverse().compose(&kf.pose);
        if let Some(p) = truth.last() {
            travelled += (t.translation() - p.translation()).norm();
        }
        truth.push(t);
        for (e, engine) in engines.iter_mut().enumerate() {
            let started = Instant::now();
            let mut pose_at = started;
            let out = engine.process(&tracked, Some(image), false, |_| pose_at = Instant::now());
            if matches!(engine.engine().loop_outcome(), LoopOutcome::Closed { .. }) {
                closure_ms[e].push(pose_at.elapsed().as_secs_f64() * 1e3);
                // Judged when made: a pruning later composes an edge whose
                // end it removes with the odometry between, drift and all.
                let graph = engine.engine().loops().graph();
                if let Some(l) = graph.loops().last() {
                    let (a, b) = (graph.id(l.from) as usize, graph.id(l.to) as usize);
                    let true_motion = motion_between(&truth[a], &truth[b]);
                    let m = l.measurement.motion;
                    if (m.translation() - true_motion.translation()).norm() > 0.2
                        || wrap_angle(m.theta - true_motion.theta).abs() > 3f64.to_radians()
                    {
                        false_closures[e] += 1;
                    }
                }
            }
            last[e] = out.pose.lidar_pose;
            let err = (out.pose.lidar_pose.translation() - t.translation()).norm();
            max_error[e] = max_error[e].max(err);
        }
    }
    let end = *truth.last().expect("keyframes");
    let outcome = |e: usize, engine: &KeyframeStage| {
        let walls: Vec<Segment2> = engine
            .engine()
            .state()
            .walls
            .iter()
            .map(|(_, s)| *s)
            .filter(|s| s.length() >= 0.5)
            .collect();
        let loops = engine.engine().loops();
        let stats = loops.stats();
        Outcome {
            end_error: (last[e].translation() - end.translation()).norm(),
            end_heading_error: wrap_angle(last[e].theta - end.theta).abs(),
            max_error: max_error[e],
            walls: walls.len(),
            doubled_walls: doubled(&walls),
            closures: stats.closed,
            false_closures: false_closures[e],
            ambiguous: stats.ambiguous,
            rebuilds: stats.rebuilds,
            kept: (loops.len(), loops.scans_kept()),
            closure_ms: closure_ms[e].clone(),
        }
    };
    LoopRun {
        keyframes: truth.len(),
        travelled,
        without: outcome(0, &engines[0]),
        with: outcome(1, &engines[1]),
    }
}

/// Pairs of walls that are one wall drawn twice (see the module doc).
pub fn doubled(walls: &[Segment2]) -> usize {
    let mut n = 0;
    for (i, a) in walls.iter().enumerate() {
        for b in &walls[i + 1..] {
            let (da, db) = (a.direction(), b.direction());
            if da.dot(&db).abs() < 5f64.to_radians().cos() {
                continue;
            }
            let normal = nalgebra::Vector2::new(-da.y, da.x);
            let mid = nalgebra::center(&b.a, &b.b);
            let offset = normal.dot(&(mid - a.a)).abs();
            if !(0.05..=0.6).contains(&offset) {
                continue;
            }
            let (a0, a1) = (0.0f64, a.length());
            let pb = [da.dot(&(b.a - a.a)), da.dot(&(b.b - a.a))];
            let (b0, b1) = (pb[0].min(pb[1]), pb[0].max(pb[1]));
            if a1.min(b1) - a0.max(b0) >= 0.5 {
                n += 1;
            }
        }
    }
    n
}

/// Prints a run.
pub fn report(r: &LoopRun) {
    println!("{} keyframes, travelled {:.1} m", r.keyframes, r.travelled);
    for (name, o) in [("without", &r.without), ("with", &r.with)] {
        let mut ms = o.closure_ms.clone();
        ms.sort_by(f64::total_cmp);
        let pct = |q: f64| {
            ms.get(((ms.len() as f64 - 1.0) * q).round() as usize)
                .copied()
                .unwrap_or(0.0)
        };
        println!(
            "{name:>8} loop closure: end error {:.3} m / {:.2} deg, max error {:.3} m, \
             walls {} ({} doubled), closures {} ({} false, {} ambiguous attempts), rebuilds {}, \
             scans kept {} of {}, closing keyframe median {:.1} ms, max {:.1} ms",
            o.end_error,
            o.end_heading_error.to_degrees(),
            o.max_error,
            o.walls,
            o.doubled_walls,
            o.closures,
            o.false_closures,
            o.ambiguous,
            o.rebuilds,
            o.kept.1,
            o.kept.0,
            pct(0.5),
            pct(1.0),
        );
    }
}

#[test]
fn loop_closure_undoes_a_turn_gain_drift() {
    let r = run("soak_loop", SOAK_LOOP, 3, 0.004, 320);
    report(&r);
    assert!(
        r.without.end_error >= 0.15,
        "the bias must drift the run without closures: {:.3} m",
        r.without.end_error
    );
    assert!(r.with.closures > 0, "no closure");
    assert_eq!(r.with.false_closures, 0, "false closures");
    assert!(
        r.with.end_error <= 0.05,
        "end error with loop closure {:.3} m (without {:.3} m)",
        r.with.end_error,
        r.without.end_error
    );
    assert_eq!(r.with.doubled_walls, 0, "the wall map doubled");
}

/// The same drive with a graph far smaller than the run, so it is pruned to
/// its places and recent keyframes again and again (docs/design.md §8.4):
/// the closures go on and still undo the drift.
#[test]
fn a_pruned_graph_goes_on_closing() {
    let r = run_tuned("soak_loop", SOAK_LOOP, 3, 0.004, 320, |p| {
        p.loops.max_keyframes = 200;
        p.loops.keep_recent = 60;
    });
    report(&r);
    let (nodes, scans) = r.with.kept;
    assert!(nodes <= 200, "{nodes} nodes kept of {}", r.keyframes);
    assert!(
        nodes < r.keyframes / 2,
        "{nodes} nodes kept of {}",
        r.keyframes
    );
    assert!(r.with.closures > 0, "no closure");
    assert_eq!(r.with.false_closures, 0, "false closures");
    assert!(
        r.with.end_error <= 0.05,
        "end error with a pruned graph {:.3} m (without closures {:.3} m; {scans} scans kept)",
        r.with.end_error,
        r.without.end_error
    );
    assert_eq!(r.with.doubled_walls, 0, "the wall map doubled");
}

#[test]
fn twin_rooms_do_not_close_into_each_other() {
    let r = run("twin_rooms", TWIN_ROOMS, 1, 0.002, 320);
    report(&r);
    assert!(r.with.closures > 0, "each room closes on itself");
    assert_eq!(r.with.false_closures, 0, "false closures");
}
