//! End to end across processes, on the simulator's room with a known
//! extrinsic: a replay process (the `replay-driver` code,
//! `layoutd_drivers::replay::Replayer`, in lockstep) -> layoutd (its own
//! process) -> this test as the subscriber.
//!
//! - `converges_across_processes`: a pose, a layout and a status arrive for
//!   every replayed keyframe, and the published alignment ends within the
//!   extrinsic tolerances (docs/design.md §9.3) of the simulator's truth (rotation 0.3 deg,
//!   camera position 2 cm, height 1 cm).
//! - `sigkill_then_restore`: layoutd is SIGKILLed mid-run (no shutdown save);
//!   the restarted daemon restores state.json as a prior and publishes it as
//!   confirmed (Tracking) after a few keyframes of the rest of the path, with
//!   the same epoch and the same hypothesis: no new alignment won; from the
//!   confirmation on it is within the tolerances (the saved motion-cue
//!   evidence is restored with it).
//! - `restore_in_process`: the same kill and restore with the engine in this
//!   process (deterministic), against an engine that ran through the same
//!   keyframes: the restart costs no accuracy.
//! - `live_equals_offline`: the contract between the daemon and the offline
//!   runner, which drive the same `fusion::pipeline`: on the same dataset,
//!   the daemon fed by the replay in lockstep publishes, keyframe by
//!   keyframe, the alignment state and epoch `run_dataset` records, and the
//!   same poses (up to the f32 the scans cross shared memory as).
//!
//! This binary has its own `main` (`harness = false`) so that it can also be
//! the replay process: `e2e_convergence --replay ROOT DATASET` (SIGKILLable,
//! like the real driver). The datasets are the room's first keyframes, written
//! here from `layoutd_sim::Simulator` in the paper's layout (the scans and
//! images `layoutctl sim` writes for the same keyframes). The replay is in
//! lockstep (layoutd acks each scan once consumed, `replay.lockstep = true`),
//! so nothing is dropped however loaded the machine is. Unique service roots
//! and state directories; nothing synchronises by sleeping: the test waits
//! for messages, log lines and process exits, each with a deadline.

use std::collections::BTreeMap;
use std::fs;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use layoutd::daemon::convert::engine_params;
use layoutd::offline::{run_dataset, RunOptions};
use layoutd_dataset::{load_keyframe, Dataset};
use layoutd_fusion::align::Hypothesis;
use layoutd_fusion::engine::{EngineState, KeyframeData, KeyframeEngine, ScanTracker};
use layoutd_fusion::vision::GrayView;
use layoutd_ipc::transport::Ipc;
use layoutd_ipc::{AlignmentState, AlignmentStatus, Handedness, SCHEMA_VERSION};
use layoutd_sim::{Scenario, Simulator};
use nalgebra::{Isometry3, Vector2};

mod support;
use support::{hypothesis, state_name, within, DaemonConfig, Env, Proc};

/// The extrinsic tolerances (docs/design.md §9.3): rotation (deg), camera position (m), height (m).
const TOLERANCE: [f64; 3] = [0.3, 0.02, 0.01];
/// Keyframes of the convergence run (the room's first 20). The usability
/// gate (docs/design.md §6.8) publishes the alignment once its own 3 sigma
/// is within the tolerances: measured offline at keyframe 13 of the room
/// (`gate_coverage --keyframes 30 room`), so 15 left too little margin.
const CONVERGE_KEYFRAMES: usize = 20;
/// The restore test: killed after this many keyframes (usable from keyframe
/// 13, see above) ...
const KILL_AFTER: usize = 16;
/// ...and restarted on the path's next keyframes up to this one.
const RESTORE_UNTIL: usize = 40;
/// The restored alignment must be confirmed within these keyframes of the
/// restart. The gate confirms a restored prior like any hypothesis: its
/// vertical's spread and its distinct turns come from new keyframes, and
/// the daemon saves the evidence at the epoch change (here 3 pairs at
/// keyframe 4), so the restart costs about what the first run took to be
/// usable (13 keyframes; measured here: in process the restored prior is
/// usable 14 keyframes after the restart, and so is the daemon after its
/// SIGKILL).
const CONFIRM_WITHIN: usize = 20;
/// The first keyframe whose pair can reach the aligner after a start: the
/// vertical starts when `change_frames` (3) frames agree (docs/design.md
/// §6.1), at keyframe 2, and the pair (1, 2) is the first with it.
const FIRST_PAIR_WITH_VERTICAL: u64 = 2;
/// How long a replay may take before the test calls it hung (a deadline
/// against a hang, not a speed check): the restart's 24 keyframes took more
/// than 90 s on the shared 2-core VM (21 of 24 had arrived at 90 s).
const REPLAY_DEADLINE: Duration = Duration::from_secs(240);

// ------------------------------------------------------------------ replay child

// ------------------------------------------------------------------ data

fn room() -> Simulator {
    Simulator::new(Scenario::builtin("room").expect("builtin room")).expect("simulator")
}

/// Rotation (deg), horizontal camera position (m) and height (m) errors of a
/// hypothesis against the truth, as `layoutctl eval` scores them: the
/// hypothesis' camera pose in the un-mirrored LiDAR frame (floor at z = 0)
/// against `t_lidar_cam` (LiDAR centre at z = 0) and the true camera height.
fn errors(h: &Hypothesis, t_lidar_cam: &Isometry3<f64>, height: f64) -> [f64; 3] {
    let ours = h.camera_pose_in_lidar();
    let rot = (t_lidar_cam.rotation.inverse() * ours.rotation)
        .angle()
        .to_degrees();
    let pos = (t_lidar_cam.translation.vector.xy() - ours.translation.vector.xy()).norm();
    [rot, pos, (h.d - height).abs()]
}

/// The tilt part of the rotation error (deg): the angle between the true and
/// the estimated vertical seen from the camera (what `R_g` decides; the rest
/// of the rotation error is the heading `phi`).
fn tilt_error(h: &Hypothesis, t_lidar_cam: &Isometry3<f64>) -> f64 {
    let up = nalgebra::Vector3::z();
    let ours = h.camera_pose_in_lidar().rotation.inverse() * up;
    let truth = t_lidar_cam.rotation.inverse() * up;
    ours.angle(&truth).to_degrees()
}

/// Two hypotheses describe the same mounting (the daemon's test for a
/// restored prior winning again: d within 5 %, phi within 2 deg, o within 5 cm).
fn same_mounting(a: &Hypothesis, b: &Hypothesis) -> bool {
    a.mirrored == b.mirrored
        && (a.d - b.d).abs() <= 0.05 * a.d.abs().max(0.1)
        && layoutd_fusion::geometry::wrap_angle(a.phi - b.phi).abs() <= 2f64.to_radians()
        && (a.o - b.o).norm() <= 0.05
}

// ------------------------------------------------------------------ processes

/// This binary's environment (see `support::Env`) with its config.
fn test_env(name: &str) -> Env {
    let env = Env::new("e2e", name);
    env.write_config(&DaemonConfig {
        // Every replayed scan is a keyframe (the room's are 10-20 cm apart,
        // or turns of a few degrees on the room's corners), as in the
        // offline runner; lockstep so none is dropped; no stale sensor while
        // the test reads the last messages.
        lockstep: true,
        keyframe_distance_m: 0.05,
        keyframe_rotation_rad: Some(0.01),
        ..DaemonConfig::default()
    });
    env
}

/// What the subscriber saw of one replay.
#[derive(Default)]
struct Seen {
    poses: Vec<u64>,
    layouts: Vec<u64>,
    /// The last status of each keyframe id, in order.
    statuses: BTreeMap<u64, AlignmentStatus>,
}

/// Subscribes to pose, layout and alignment, then reads them until `count`
/// keyframes have all three (the status is published after the pose and the
/// layout of its keyframe) or the deadline passes.
fn collect(
    env: &Env,
    subs: &Subs,
    count: usize,
    replay: &mut Proc,
    n: u32,
    limit: Duration,
) -> Seen {
    let mut seen = Seen::default();
    let t0 = Instant::now();
    loop {
        let s = subs
            .statuses
            .receive_timeout(Duration::from_millis(200))
            .expect("receive status");
        while let Some(p) = subs.poses.receive().expect("receive pose") {
            let p = *p.payload();
            assert_eq!(p.schema_version, SCHEMA_VERSION);
            seen.poses.push(p.keyframe_id);
        }
        while let Some(l) = subs.layouts.receive().expect("receive layout") {
            seen.layouts.push(l.payload().keyframe_id);
        }
        if let Some(s) = s {
            let s = *s.payload();
            // The pose precedes the keyframe's status; the status at start-up
            // and stale-bit changes come without one.
            if seen.poses.contains(&s.keyframe_id) {
                seen.statuses.insert(s.keyframe_id, s);
            }
        }
        let complete = seen.poses.len() >= count
            && seen.statuses.len() >= count
            && seen.layouts.len() >= count;
        if complete {
            return seen;
        }
        if let Some(status) = replay.exited() {
            assert!(
                status.success(),
                "replay failed: {status:?}\n{}",
                env.log(n)
            );
        }
        assert!(
            t0.elapsed() < limit,
            "within {limit:?}: poses {:?}, layouts {:?}, statuses {:?}\n{}",
            seen.poses,
            seen.layouts,
            seen.statuses.keys().collect::<Vec<_>>(),
            env.log(n)
        );
    }
}

struct Subs {
    poses: layoutd_ipc::transport::PoseSubscriber,
    layouts: layoutd_ipc::transport::LayoutSubscriber,
    statuses: layoutd_ipc::transport::AlignmentSubscriber,
}

impl Subs {
    fn new(ipc: &Ipc) -> Self {
        Self {
            poses: ipc.pose_subscriber().expect("pose sub"),
            layouts: ipc.layout_subscriber().expect("layout sub"),
            statuses: ipc.alignment_subscriber().expect("status sub"),
        }
    }
}

/// Every keyframe 0..count has exactly one pose, a layout and a status.
fn assert_every_keyframe(seen: &Seen, count: usize) {
    let ids: Vec<u64> = (0..count as u64).collect();
    assert_eq!(seen.poses, ids, "one pose per keyframe, in order");
    assert_eq!(seen.layouts, ids, "one layout per keyframe, in order");
    assert_eq!(
        seen.statuses.keys().copied().collect::<Vec<_>>(),
        ids,
        "one status per keyframe"
    );
    for s in seen.statuses.values() {
        assert_eq!(s.dropped_keyframes, 0, "lockstep drops nothing");
    }
}

/// Prints the per-keyframe alignment against the truth; returns the errors.
fn report(
    title: &str,
    seen: &Seen,
    t_lidar_cam: &Isometry3<f64>,
    height: f64,
) -> Vec<Option<[f64; 3]>> {
    println!(
        "{title}: keyframe, state, epoch, live hypotheses, rotation deg / position cm / height mm (tilt deg)"
    );
    seen.statuses
        .values()
        .map(|s| {
            let e = hypothesis(s).map(|h| errors(&h, t_lidar_cam, height));
            match e {
                Some(e) => println!(
                    "  {:3} {:10} {} {} {:.3} / {:.1} / {:.1} ({:.3}){}",
                    s.keyframe_id,
                    state_name(s.state),
                    s.epoch,
                    s.live_hypotheses,
                    e[0],
                    e[1] * 100.0,
                    e[2] * 1000.0,
                    hypothesis(s).map_or(f64::NAN, |h| tilt_error(&h, t_lidar_cam)),
                    if within(&e, &TOLERANCE) {
                        ""
                    } else {
                        "  (outside)"
                    }
                ),
                None => println!(
                    "  {:3} {:10} {} {} -",
                    s.keyframe_id,
                    state_name(s.state),
                    s.epoch,
                    s.live_hypotheses
                ),
            }
            e
        })
        .collect()
}

// ------------------------------------------------------------------ tests

/// Replay -> layoutd -> subscriber: every keyframe's outputs arrive, and
/// the published extrinsic converges to the truth within the tolerances.
fn converges_across_processes() {
    let env = test_env("converge");
    let sim = room();
    let truth = sim.extrinsic_at(0);
    let data = env.dir.join("room");
    support::write_room(&sim, &data, 1..=CONVERGE_KEYFRAMES);

    let ipc = env.ipc();
    let subs = Subs::new(&ipc);
    let mut daemon = env.layoutd(1);
    env.wait_log(1, "layoutd ready", Duration::from_secs(20));
    let mut replay = env.replay(&data);
    let seen = collect(
        &env,
        &subs,
        CONVERGE_KEYFRAMES,
        &mut replay,
        1,
        REPLAY_DEADLINE,
    );
    assert!(
        replay.wait_exit(Duration::from_secs(10)).success(),
        "replay finished"
    );
    assert_every_keyframe(&seen, CONVERGE_KEYFRAMES);
    let errs = report(
        "convergence",
        &seen,
        &truth.t_lidar_cam,
        truth.camera_height,
    );

    let last = seen.statuses.values().last().expect("statuses");
    assert_eq!(
        last.state,
        AlignmentState::Tracking as u32,
        "tracking at the end"
    );
    assert_eq!(
        last.handedness,
        Handedness::Upright as u32,
        "the room's LiDAR is upright"
    );
    let first = errs
        .iter()
        .position(|e| e.is_some_and(|e| within(&e, &TOLERANCE)))
        .expect("some keyframe within the tolerances");
    let end = errs.last().copied().flatten().expect("aligned at the end");
    println!(
        "first within tolerance at keyframe {first}; at the end {:.3} deg / {:.1} cm / {:.1} mm",
        end[0],
        end[1] * 100.0,
        end[2] * 1000.0
    );
    assert!(
        within(&end, &TOLERANCE),
        "the final alignment is outside {TOLERANCE:?}: {end:?}"
    );
    // Converged, not passing through: within the tolerances on each of the
    // last three keyframes.
    for e in errs.iter().rev().take(3) {
        let e = e.expect("aligned");
        assert!(within(&e, &TOLERANCE), "{e:?}");
    }
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit(Duration::from_secs(2)).success());

    // Nothing was lost or reordered between the processes: the offline
    // runner (the same engine, reading the files directly) publishes the
    // same alignment at every keyframe. The scans cross shared memory as f32,
    // hence a tolerance rather than equality.
    let offline = env.dir.join("offline");
    let opts = RunOptions {
        params: engine_params(&layoutd_config::Config::default(), None),
        segmentation: false,
        overlays: false,
        progress: false,
    };
    run_dataset(&data, &offline, &opts).expect("offline run");
    let a: serde_json::Value =
        serde_json::from_slice(&fs::read(offline.join("alignment.json")).expect("alignment.json"))
            .expect("json");
    let history = a["history"].as_array().expect("history");
    assert_eq!(history.len(), CONVERGE_KEYFRAMES);
    for (h, s) in history.iter().zip(seen.statuses.values()) {
        assert_eq!(
            h["state"].as_str().map(str::to_lowercase).as_deref(),
            Some(state_name(s.state)),
            "keyframe {}",
            s.keyframe_id
        );
        match (h["best"].as_array(), hypothesis(s)) {
            (None, None) => {}
            (Some(b), Some(live)) => {
                let d = b[0].as_f64().expect("d");
                let phi = b[1].as_f64().expect("phi");
                let o = Vector2::new(
                    b[2][0].as_f64().expect("o.x"),
                    b[2][1].as_f64().expect("o.y"),
                );
                assert!(
                    (live.d - d).abs() < 1e-3
                        && (live.phi - phi).abs() < 2e-4
                        && (live.o - o).norm() < 1e-3,
                    "keyframe {}: live {live:?}, offline {b:?}",
                    s.keyframe_id
                );
            }
            (b, live) => panic!("keyframe {}: offline {b:?}, live {live:?}", s.keyframe_id),
        }
    }
}

/// SIGKILL mid-run, restart: the saved alignment is restored as a prior and
/// published as confirmed after a few keyframes, same epoch, no new search winning.
fn sigkill_then_restore() {
    let env = test_env("restore");
    let sim = room();
    let truth = sim.extrinsic_at(0);
    let first_leg = env.dir.join("leg1");
    let second_leg = env.dir.join("leg2");
    support::write_room(&sim, &first_leg, 1..=KILL_AFTER);
    support::write_room(&sim, &second_leg, KILL_AFTER + 1..=RESTORE_UNTIL);

    let ipc = env.ipc();
    let subs = Subs::new(&ipc);
    let mut daemon = env.layoutd(1);
    env.wait_log(1, "layoutd ready", Duration::from_secs(20));
    let mut replay = env.replay(&first_leg);
    let seen = collect(&env, &subs, KILL_AFTER, &mut replay, 1, REPLAY_DEADLINE);
    assert_every_keyframe(&seen, KILL_AFTER);
    report(
        "before the kill",
        &seen,
        &truth.t_lidar_cam,
        truth.camera_height,
    );
    let before = *seen.statuses.values().last().expect("statuses");
    assert_eq!(
        before.state,
        AlignmentState::Tracking as u32,
        "aligned before the kill"
    );

    // SIGKILL: no shutdown save; what survives is the save at the epoch change.
    daemon.signal(libc::SIGKILL);
    let status = daemon.wait_exit(Duration::from_secs(5));
    assert!(!status.success(), "killed: {status:?}");
    assert!(!env.log(1).contains("state saved (shutdown)"));
    let saved: serde_json::Value =
        serde_json::from_slice(&fs::read(env.state_path()).expect("state.json survives"))
            .expect("state.json is JSON");
    let saved_epoch = saved["state"]["epoch"].as_u64().expect("saved epoch");
    let saved_h: Hypothesis =
        serde_json::from_value(saved["state"]["alignment"].clone()).expect("saved alignment");
    assert_eq!(saved_epoch, before.epoch, "the live epoch was saved");
    let saved_err = errors(&saved_h, &truth.t_lidar_cam, truth.camera_height);
    println!(
        "saved alignment: epoch {saved_epoch}, {:.3} deg / {:.1} cm / {:.1} mm",
        saved_err[0],
        saved_err[1] * 100.0,
        saved_err[2] * 1000.0
    );
    drop(replay);

    // Restart on the rest of the path.
    let mut daemon = env.layoutd(2);
    env.wait_log(
        2,
        "restored saved state as a prior",
        Duration::from_secs(20),
    );
    env.wait_log(2, "layoutd ready", Duration::from_secs(20));
    let count = RESTORE_UNTIL - KILL_AFTER;
    let mut replay = env.replay(&second_leg);
    let seen = collect(&env, &subs, count, &mut replay, 2, REPLAY_DEADLINE);
    assert!(replay.wait_exit(Duration::from_secs(10)).success());
    assert_every_keyframe(&seen, count);
    let errs = report(
        "after the restart",
        &seen,
        &truth.t_lidar_cam,
        truth.camera_height,
    );

    // The saved epoch on every status: no other hypothesis won (a new best
    // bumps the epoch), and no search added rivals: from keyframe 2 the
    // restored hypothesis is the only one. (Keyframe 2: the vertical, which
    // a pair needs, starts only when three frames agree, docs/design.md
    // §6.1; the first pair that has it is (1, 2).)
    for s in seen.statuses.values() {
        assert_eq!(
            s.epoch, saved_epoch,
            "epoch kept at keyframe {}",
            s.keyframe_id
        );
        if s.keyframe_id >= FIRST_PAIR_WITH_VERTICAL {
            assert!(
                hypothesis(s).is_some(),
                "the restored hypothesis is published"
            );
            assert_eq!(
                s.live_hypotheses, 1,
                "keyframe {}: only the restored hypothesis",
                s.keyframe_id
            );
        }
    }
    let confirmed = seen
        .statuses
        .values()
        .position(|s| s.state == AlignmentState::Tracking as u32)
        .expect("the restored alignment is confirmed");
    println!("restored alignment confirmed at keyframe {confirmed} after the restart");
    // Up to its confirmation it is the saved mounting (afterwards the
    // tracker refines it like any other).
    for s in seen
        .statuses
        .values()
        .take(confirmed + 1)
        .skip(FIRST_PAIR_WITH_VERTICAL as usize)
    {
        let h = hypothesis(s).expect("published");
        assert!(
            same_mounting(&h, &saved_h),
            "keyframe {}: {h:?} is not the restored {saved_h:?}",
            s.keyframe_id
        );
    }
    assert!(
        confirmed < CONFIRM_WITHIN,
        "confirmed only at keyframe {confirmed}"
    );
    assert!(
        seen.statuses
            .values()
            .skip(confirmed)
            .all(|s| s.state == AlignmentState::Tracking as u32),
        "stays confirmed"
    );
    let at = errs[confirmed].expect("aligned when confirmed");
    println!(
        "at the confirmation: {:.3} deg / {:.1} cm / {:.1} mm; at the end: {}",
        at[0],
        at[1] * 100.0,
        at[2] * 1000.0,
        errs.last()
            .copied()
            .flatten()
            .map(|e| format!(
                "{:.3} deg / {:.1} cm / {:.1} mm",
                e[0],
                e[1] * 100.0,
                e[2] * 1000.0
            ))
            .unwrap_or_default()
    );
    // The restored evidence keeps the accuracy: within the tolerances from
    // the confirmation on (before the alignment's motion-cue evidence was
    // saved, 0.75 deg / 3.1 cm at the confirmation and 6 cm at the end).
    for (k, e) in errs.iter().enumerate().skip(confirmed) {
        let e = e.expect("aligned");
        assert!(
            within(&e, &TOLERANCE),
            "keyframe {k} after the restart: {e:?} outside {TOLERANCE:?}"
        );
    }
    env.wait_log(2, "restored alignment confirmed", Duration::from_secs(2));
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit(Duration::from_secs(2)).success());
}

/// The same keyframes in process, deterministic and fast: the room's keyframes
/// 1..=RESTORE_UNTIL through one engine, against an engine killed after
/// KILL_AFTER whose state (as the daemon saves it at the last epoch change,
/// through the state file) is restored as a prior for the rest. The restart
/// must not cost accuracy: after its confirmation the restored alignment is
/// within the tolerances (with margin), and not much worse than the engine
/// that ran through.
fn restore_in_process() {
    let env = test_env("inproc");
    let sim = room();
    let truth = sim.extrinsic_at(0);
    let data = env.dir.join("room");
    support::write_room(&sim, &data, 1..=RESTORE_UNTIL);
    let ds = Dataset::open(&data).expect("dataset");
    let mut params = engine_params(&layoutd_config::Config::default(), None);
    params.odometry.keyframe_distance = 0.0;
    params.odometry.keyframe_angle = 0.0;
    params.segmentation_size = None;

    // Runs `files` through an engine; returns the statuses and the state at
    // the last epoch change within the first KILL_AFTER keyframes (what the
    // daemon's "alignment changed" save holds when it is killed there: the
    // engine is deterministic, so the run through serves as the killed one).
    let run = |engine: &mut KeyframeEngine,
               tracker: &mut ScanTracker,
               files: &[layoutd_dataset::KeyframeFiles]| {
        let mut out = Vec::new();
        let mut saved = None;
        let mut epoch = engine.status().epoch;
        for (id, f) in files.iter().enumerate() {
            let kf = load_keyframe(f).expect("keyframe");
            let t = tracker.track(&kf.returns).expect("tracked");
            let (w, h) = (kf.image.width() as usize, kf.image.height() as usize);
            let image = GrayView::new(kf.image.as_raw(), w, h, w).expect("image");
            let o = engine
                .process(&KeyframeData {
                    id: id as u64,
                    stamp_ns: f.index,
                    pose: t.update.pose,
                    pose_information: t.update.pose_information,
                    points: &t.points,
                    image,
                })
                .expect("processed");
            if o.status.epoch != epoch && id < KILL_AFTER {
                epoch = o.status.epoch;
                saved = Some(engine.state());
            }
            out.push(o.status);
        }
        (out, saved)
    };
    let (through, saved) = {
        let mut e = KeyframeEngine::new(params.clone());
        let mut t = ScanTracker::new(&params);
        run(&mut e, &mut t, &ds.keyframes)
    };
    let saved = saved.expect("an alignment was saved before the kill");
    let path = env.state_path();
    layoutd::state::save_atomic(&path, &saved).expect("save");
    let restored = match layoutd::state::load::<EngineState>(&path) {
        layoutd::state::LoadOutcome::Loaded(s) => s,
        other => panic!("state not restored: {other:?}"),
    };
    // The file round-trips (to the last digit or so: serde_json's default
    // float parsing is not exact to the ulp).
    let (a, b) = (
        restored.alignment.as_ref().expect("alignment restored"),
        saved.alignment.as_ref().expect("alignment saved"),
    );
    assert!(
        (a.d - b.d).abs() < 1e-12 && (a.o - b.o).norm() < 1e-12 && (a.r_g - b.r_g).norm() < 1e-12
    );
    let (ea, eb) = (
        restored
            .alignment_evidence
            .as_ref()
            .expect("evidence restored"),
        saved.alignment_evidence.as_ref().expect("evidence saved"),
    );
    assert_eq!(ea.normal.pairs, eb.normal.pairs);
    assert!((ea.normal.n - eb.normal.n).norm() <= 1e-12 * eb.normal.n.norm());
    let se = errors(a, &truth.t_lidar_cam, truth.camera_height);
    println!(
        "saved: {:.3} / {:.1} / {:.1} ({:.3}), evidence of {} pairs",
        se[0],
        se[1] * 100.0,
        se[2] * 1000.0,
        tilt_error(a, &truth.t_lidar_cam),
        ea.normal.pairs
    );
    let mut second = KeyframeEngine::with_prior(params.clone(), &restored);
    // A restart starts the odometry afresh too.
    let mut t2 = ScanTracker::new(second.params());
    let (after, _) = run(&mut second, &mut t2, &ds.keyframes[KILL_AFTER..]);

    let err = |s: &layoutd_fusion::align::AlignmentStatus| {
        s.best
            .as_ref()
            .map(|h| errors(h, &truth.t_lidar_cam, truth.camera_height))
    };
    println!("in process: keyframe, through: state deg / cm / mm, restarted: state deg / cm / mm");
    let fmt = |s: &layoutd_fusion::align::AlignmentStatus| match err(s) {
        Some(e) => format!(
            "{:10} {:.3} / {:.1} / {:.1} ({:.3}){}",
            format!("{:?}", s.state),
            e[0],
            e[1] * 100.0,
            e[2] * 1000.0,
            s.best
                .as_ref()
                .map_or(f64::NAN, |h| tilt_error(h, &truth.t_lidar_cam)),
            // Why not usable yet, and the gate's 3 sigma (deg / cm / mm).
            match (s.confirm_reason, s.sigma3) {
                (Some(r), Some(u)) => format!(
                    " [{}: 3 sigma {:.3} / {:.1} / {:.1}, {} turns]",
                    r.describe(),
                    u.rotation.to_degrees(),
                    u.position * 100.0,
                    u.height * 1000.0,
                    s.distinct_turns
                ),
                (Some(r), None) => format!(" [{}]", r.describe()),
                _ => String::new(),
            }
        ),
        None => format!("{:10} -", format!("{:?}", s.state)),
    };
    for (k, a) in after.iter().enumerate() {
        println!(
            "  {:3}  {}   {}",
            KILL_AFTER + k,
            fmt(&through[KILL_AFTER + k]),
            fmt(a)
        );
    }
    let confirmed = after
        .iter()
        .position(|s| s.state == layoutd_fusion::align::AlignmentState::Tracking)
        .expect("the restored alignment is confirmed");
    assert!(confirmed < CONFIRM_WITHIN, "confirmed at {confirmed}");
    for (k, s) in after.iter().enumerate().skip(confirmed) {
        assert_eq!(
            s.epoch, 1,
            "the restored hypothesis stays the only best (a new one bumps the epoch)"
        );
        let e = err(s).expect("aligned");
        let t = err(&through[KILL_AFTER + k]).expect("aligned");
        assert!(
            within(&e, &TOLERANCE),
            "keyframe {} after the restart: {e:?} outside {TOLERANCE:?}",
            KILL_AFTER + k
        );
        // And no worse than without the restart, beyond noise.
        assert!(
            e[0] <= t[0] + 0.1 && e[1] <= t[1] + 0.01 && e[2] <= t[2] + 0.005,
            "keyframe {}: restarted {e:?}, without the restart {t:?}",
            KILL_AFTER + k
        );
    }

    // The camera was turned and shifted on the robot while it was off: the
    // restored prior (guiding the KLT until a pair contradicts it) is never
    // used, a new search wins and describes the camera.
    let mut moved = restored.clone();
    if let Some(h) = moved.alignment.as_mut() {
        h.phi += 8f64.to_radians();
        h.o += Vector2::new(0.06, -0.04);
    }
    moved.alignment_evidence = None;
    let stale = moved.alignment.clone().expect("alignment");
    let mut third = KeyframeEngine::with_prior(params.clone(), &moved);
    let mut t3 = ScanTracker::new(third.params());
    let (st, _) = run(&mut third, &mut t3, &ds.keyframes[KILL_AFTER..]);
    for (k, s) in st.iter().enumerate() {
        if let (true, Some(b)) = (s.usable, &s.best) {
            assert!(
                !same_mounting(b, &stale),
                "keyframe {}: the moved camera's stale prior is used",
                KILL_AFTER + k
            );
        }
    }
    let last = st.last().expect("statuses");
    let e = err(last).expect("aligned at the end");
    println!(
        "moved while off: {:?} at the end, epoch {}, {:.3} deg / {:.1} cm / {:.1} mm",
        last.state,
        last.epoch,
        e[0],
        e[1] * 100.0,
        e[2] * 1000.0
    );
    // The new search describes the camera; the gate may still be
    // confirming it this close to the end (it needs its own turns and
    // 3 sigma, docs/design.md §6.8): never the stale prior (above).
    assert!(
        matches!(
            last.state,
            layoutd_fusion::align::AlignmentState::Tracking
                | layoutd_fusion::align::AlignmentState::Confirming
        ),
        "{:?}",
        last.state
    );
    assert!(
        e[0] < 0.5 && e[1] < 0.03 && e[2] < 0.02,
        "the new search at the end: {e:?}"
    );
}

/// Live == offline: the daemon (replay in lockstep -> layoutd) and
/// `run_dataset` on the same dataset give every keyframe the same alignment
/// state and epoch, and the same pose. The poses agree to 1 mm / 0.1 mrad
/// rather than bit for bit because the replay publishes the scans as f32.
fn live_equals_offline() {
    const KEYFRAMES: usize = 12;
    let env = test_env("contract");
    let data = env.dir.join("room");
    support::write_room(&room(), &data, 1..=KEYFRAMES);

    let ipc = env.ipc();
    let subs = Subs::new(&ipc);
    let mut daemon = env.layoutd(1);
    env.wait_log(1, "layoutd ready", Duration::from_secs(20));
    let mut replay = env.replay(&data);
    let mut poses: BTreeMap<u64, layoutd_ipc::AlignedPose> = BTreeMap::new();
    let t0 = Instant::now();
    while poses.len() < KEYFRAMES {
        if let Some(p) = subs
            .poses
            .receive_timeout(Duration::from_millis(200))
            .expect("receive pose")
        {
            let p = *p.payload();
            poses.insert(p.keyframe_id, p);
        }
        assert!(
            t0.elapsed() < REPLAY_DEADLINE,
            "poses {:?}\n{}",
            poses.keys().collect::<Vec<_>>(),
            env.log(1)
        );
    }
    assert!(
        replay.wait_exit(Duration::from_secs(10)).success(),
        "replay finished"
    );
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit(Duration::from_secs(2)).success());

    let offline = env.dir.join("offline");
    let opts = RunOptions {
        params: engine_params(&layoutd_config::Config::default(), None),
        segmentation: false,
        overlays: false,
        progress: false,
    };
    run_dataset(&data, &offline, &opts).expect("offline run");
    let csv = fs::read_to_string(offline.join("trajectory.csv")).expect("trajectory.csv");
    let rows: Vec<Vec<String>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    assert_eq!(rows.len(), KEYFRAMES, "one offline pose per keyframe");
    let (mut worst_m, mut worst_rad) = (0f64, 0f64);
    for (id, (row, (kid, live))) in rows.iter().zip(&poses).enumerate() {
        assert_eq!(*kid, id as u64, "keyframe ids in order");
        let num = |i: usize| row[i].parse::<f64>().expect("number");
        assert_eq!(
            row[4].to_lowercase(),
            state_name(live.alignment_state),
            "keyframe {id}: the alignment state"
        );
        assert_eq!(
            row[5].parse::<u64>().expect("epoch"),
            live.epoch,
            "keyframe {id}: the epoch"
        );
        let dm = (num(1) - live.lidar_pose[0]).hypot(num(2) - live.lidar_pose[1]);
        let dr = layoutd_fusion::geometry::wrap_angle(num(3) - live.lidar_pose[2]).abs();
        worst_m = worst_m.max(dm);
        worst_rad = worst_rad.max(dr);
        assert!(
            dm < 1e-3 && dr < 1e-4,
            "keyframe {id}: offline {row:?}, live {:?}",
            live.lidar_pose
        );
    }
    println!(
        "live == offline on {KEYFRAMES} keyframes: states and epochs equal, poses within \
         {:.2e} m / {:.2e} rad",
        worst_m, worst_rad
    );
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--replay") {
        return support::replay_child(&args[2..], "e2e-replay");
    }
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, fn()); 4] = [
        ("converges_across_processes", converges_across_processes),
        ("sigkill_then_restore", sigkill_then_restore),
        ("restore_in_process", restore_in_process),
        ("live_equals_offline", live_equals_offline),
    ];
    support::run_tests(&tests, filter.as_deref())
}
