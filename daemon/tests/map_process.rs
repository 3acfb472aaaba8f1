//! A map that survives a restart, across processes: a replay
//! process (the `replay-driver` code in lockstep) -> layoutd -> this test,
//! on the simulator's room.
//!
//! `restart_relocalises_and_exports`:
//! 1. The first layoutd maps the room's first keyframes; its poses are in
//!    a `session` frame. Over the map service (`ROOT/map`, what `layoutctl
//!    map` and `layoutctl localize` use) the map is exported for Nav2 and
//!    as floorplan.json; an independent reader (Python: PIL for the PGM,
//!    PyYAML for the YAML, in a venv) reads the Nav2 pair back and scores
//!    its free cells against floorplan.json's region at the export's
//!    resolution: F-score >= 99 %. (Skipped, saying so, where python3 or
//!    its venv module is absent.)
//! 2. SIGTERM: the state file is version 3 and holds the map with the first
//!    session's id.
//! 3. The second layoutd restores it and is replayed keyframes from the
//!    middle of the first run's path (an unknown start for it): poses are
//!    `localizing` in a new session frame first, then `localized` in the
//!    saved map's frame with its id within three keyframes, each localised
//!    pose within 10 cm / 2 deg of the simulator's truth in that frame.
//!    `map info` says so; `localize` without a usable pose is refused with
//!    a reason.
//!
//! `two_halves_end_in_one_map`: the paper's non-cluttered scene replayed
//! whole, and in two halves with a restart between them; the second half
//! localises in the first's map and the joined map's walls lie within 5 cm
//! of the uninterrupted run's (skipped, saying so, without `../shared`).
//!
//! Own `main` (`harness = false`) so that it is also the replay process.
//! Unique roots and folders; waits on messages, logs and exits with
//! deadlines, never on sleeps.

use std::fs;
use std::path::Path;
use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use layoutd_fusion::geometry::{wrap_angle, Se2};
use layoutd_ipc::transport::Ipc;
use layoutd_ipc::{
    AlignedPose, LocalizationState, MapCommand, MapExportFormat, MapRequest, MapResponse,
    CONTROL_FAILED, CONTROL_OK,
};
use layoutd_sim::{Scenario, Simulator};

mod python_support;
mod support;
use support::{DaemonConfig, Env, Proc};

/// The first run: the room's keyframes 1..=MAP_UNTIL.
const MAP_UNTIL: usize = 45;
/// The second run starts here (a place the first run passed) ...
const RESTART_AT: usize = 16;
/// ... and runs to here.
const RESTART_UNTIL: usize = 25;

fn room() -> Simulator {
    Simulator::new(Scenario::builtin("room").expect("builtin room")).expect("simulator")
}

fn request(
    ipc: &Ipc,
    command: MapCommand,
    pose: [f64; 3],
    format: MapExportFormat,
    path: &str,
) -> MapResponse {
    let client = ipc.map_client().expect("map client");
    let id = client.next_request_id();
    let req = MapRequest::new(command, id, pose, format, path).expect("request");
    let r = client
        .request(req, Duration::from_secs(10))
        .expect("the daemon answers the map service");
    assert_eq!(r.request_id, id);
    r
}

/// The pose, layout and status subscribers (made before the replay
/// starts, so that no pose is missed).
struct Subs {
    poses: layoutd_ipc::transport::PoseSubscriber,
    layouts: layoutd_ipc::transport::LayoutSubscriber,
    statuses: layoutd_ipc::transport::AlignmentSubscriber,
}

/// `layoutctl ARGS` against the test's daemon: its exit status and output.
fn layoutctl(env: &Env, args: &[&str]) -> (bool, String) {
    let out = Command::new(std::env::current_exe().expect("test exe"))
        .arg("--layoutctl")
        .arg("--config")
        .arg(env.config_path())
        .args(args)
        .output()
        .expect("layoutctl");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("layoutctl {}: {}", args.join(" "), text.trim());
    (out.status.success(), text)
}

/// The frame of the last layout received.
fn last_layout_frame(subs: &Subs) -> Option<(u64, u32)> {
    let mut last = None;
    while let Some(l) = subs.layouts.receive().expect("layout") {
        last = Some((l.payload().map_id, l.payload().localization));
    }
    last
}

/// Reads poses until the replay ended: in lockstep it ends once layoutd
/// acknowledged its last scan, after that scan's pose (scans that moved too
/// little are no keyframe and have none).
fn poses(subs: &Subs, replay: &mut Proc, limit: Duration) -> Vec<AlignedPose> {
    let (sub, status) = (&subs.poses, &subs.statuses);
    let mut out = Vec::new();
    let t0 = Instant::now();
    loop {
        let _ = status
            .receive_timeout(Duration::from_millis(200))
            .expect("status");
        let ended = replay.exited();
        while let Some(p) = sub.receive().expect("pose") {
            out.push(*p.payload());
        }
        if let Some(s) = ended {
            assert!(s.success(), "replay failed: {s:?}");
            return out;
        }
        assert!(
            t0.elapsed() < limit,
            "the replay did not end within {limit:?} ({} poses)",
            out.len()
        );
    }
}

const READER: &str = r#"
import json, sys, yaml
from PIL import Image
d = sys.argv[1]
meta = yaml.safe_load(open(d + "/map.yaml"))
img = Image.open(d + "/" + meta["image"])
assert img.mode == "L", img.mode
w, h = img.size
res = float(meta["resolution"])
ox, oy = float(meta["origin"][0]), float(meta["origin"][1])
neg = int(meta["negate"])
free_t = float(meta["free_thresh"])
region = json.load(open(d + "/floorplan.json"))["region"]
def inside(x, y):
    c = False
    n = len(region)
    for i in range(n):
        ax, ay = region[i]
        bx, by = region[i - 1]
        if (ay > y) != (by > y) and x < (bx - ax) * (y - ay) / (by - ay) + ax:
            c = not c
    return c
px = img.load()
tp = fp = fn = 0
for row in range(h):
    y = oy + (h - 1 - row + 0.5) * res
    for col in range(w):
        x = ox + (col + 0.5) * res
        p = px[col, row]
        occ = (p / 255.0) if neg else ((255 - p) / 255.0)
        free = occ < free_t
        ins = inside(x, y)
        tp += free and ins
        fp += free and not ins
        fn += (not free) and ins
prec = tp / max(tp + fp, 1)
rec = tp / max(tp + fn, 1)
f = 2 * prec * rec / max(prec + rec, 1e-12)
print(f"size {w}x{h} res {res} free {tp + fp} region {tp + fn} precision {prec:.4f} recall {rec:.4f} F {f:.4f}")
"#;

/// The Nav2 pair read back by PIL and PyYAML; the F-score against the
/// region, or why it could not be checked here.
fn nav2_readback(env: &Env, dir: &Path) -> Result<f64, String> {
    if let Some(why) = python_support::python_missing() {
        return Err(why);
    }
    let venv = env.dir.join("venv");
    python_support::run_ok(
        Command::new("python3").arg("-m").arg("venv").arg(&venv),
        "python3 -m venv",
    );
    python_support::run_ok(
        Command::new(venv.join("bin/pip"))
            .args([
                "install",
                "--disable-pip-version-check",
                "--quiet",
                "pillow",
                "pyyaml",
            ])
            .env("PIP_CACHE_DIR", python_support::pip_cache()),
        "pip install pillow pyyaml",
    );
    let out = Command::new(venv.join("bin/python"))
        .arg("-c")
        .arg(READER)
        .arg(dir)
        .output()
        .expect("run the reader");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "the reader failed: {text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!("nav2 export read back: {}", text.trim());
    let f = text
        .rsplit("F ")
        .next()
        .and_then(|v| v.trim().parse::<f64>().ok())
        .expect("the reader prints F");
    Ok(f)
}

fn restart_relocalises_and_exports() {
    let env = Env::new("map", "restart");
    env.write_config(&DaemonConfig {
        lockstep: true,
        keyframe_distance_m: 0.05,
        ..DaemonConfig::default()
    });
    let sim = room();
    let first = env.dir.join("first");
    let second = env.dir.join("second");
    support::write_room(&sim, &first, 1..=MAP_UNTIL);
    support::write_room(&sim, &second, RESTART_AT..=RESTART_UNTIL);
    let ipc = env.ipc();
    let subs = Subs {
        poses: ipc.pose_subscriber().expect("pose sub"),
        layouts: ipc.layout_subscriber().expect("layout sub"),
        statuses: ipc.alignment_subscriber().expect("status sub"),
    };

    // 1. Map, export, read back.
    let mut daemon = env.layoutd(1);
    env.wait_log(1, "layoutd ready", Duration::from_secs(20));
    let mut replay = env.replay(&first);
    let seen = poses(&subs, &mut replay, Duration::from_secs(240));
    assert!(seen.len() >= MAP_UNTIL * 3 / 4, "{} keyframes", seen.len());
    let session = seen[0].map_id;
    assert!(seen
        .iter()
        .all(|p| p.map_id == session && p.localization == LocalizationState::Session as u32));
    assert_eq!(
        last_layout_frame(&subs),
        Some((session, LocalizationState::Session as u32))
    );
    let info = request(&ipc, MapCommand::Info, [0.0; 3], MapExportFormat::Nav2, "");
    println!("first run: {}", info.message());
    assert_eq!((info.result, info.saved_map_id), (CONTROL_OK, session));
    assert!(
        info.map_walls >= 6 && info.map_keyframes == seen.len() as u64,
        "{}",
        info.message()
    );
    let out = env.dir.join("export");
    let out_s = out.to_str().expect("utf-8");
    for f in [MapExportFormat::Nav2, MapExportFormat::Floorplan] {
        let r = request(&ipc, MapCommand::Export, [0.0; 3], f, out_s);
        assert_eq!(r.result, CONTROL_OK, "{}", r.message());
    }
    let r = request(
        &ipc,
        MapCommand::Export,
        [0.0; 3],
        MapExportFormat::Nav2,
        "relative/dir",
    );
    assert_eq!(r.result, CONTROL_FAILED);
    assert!(r.message().contains("must be absolute"), "{}", r.message());
    let yaml = fs::read_to_string(out.join("map.yaml")).expect("map.yaml");
    for key in [
        "image:",
        "resolution:",
        "origin:",
        "negate:",
        "occupied_thresh:",
        "free_thresh:",
        "mode:",
    ] {
        assert!(yaml.contains(key), "{key} in {yaml}");
    }
    match nav2_readback(&env, &out) {
        Ok(f) => assert!(
            f >= 0.99,
            "F-score {f} of the Nav2 export against the region"
        ),
        Err(why) => eprintln!("SKIPPED the Nav2 read-back by Python: {why}"),
    }
    drop(replay);

    // 2. Shutdown: the map is in the state file.
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit(Duration::from_secs(20)).success());
    let saved: serde_json::Value =
        serde_json::from_slice(&fs::read(env.state_path()).expect("state.json")).expect("json");
    assert_eq!(saved["version"], 3);
    let map = &saved["state"]["map"];
    assert_eq!(map["map_id"], format!("{session:016x}"));
    assert_eq!(
        map["keyframes"].as_array().map_or(0, Vec::len),
        info.map_keyframes as usize,
        "one pose per keyframe"
    );

    // 3. Restart in the middle of the path: relocalised.
    let mut daemon = env.layoutd(2);
    env.wait_log(2, "layoutd ready", Duration::from_secs(20));
    assert!(env.log(2).contains("until relocalised in the restored map"));
    let mut replay = env.replay(&second);
    let seen = poses(&subs, &mut replay, Duration::from_secs(120));
    // The truth of the second run's keyframes in the first run's frame (the
    // first keyframe's LiDAR frame: the simulator's map frame).
    let truths: Vec<Se2> = sim.keyframes()[RESTART_AT - 1..RESTART_UNTIL]
        .iter()
        .map(|k| sim.map_pose_at(k.scan_start_ns))
        .collect();
    let first_localized = seen
        .iter()
        .position(|p| p.localization == LocalizationState::Localized as u32)
        .expect("localised at some keyframe");
    println!("second run: localised from keyframe {first_localized} on");
    assert!(first_localized <= 3, "localised within three keyframes");
    assert_eq!(seen[0].localization, LocalizationState::Localizing as u32);
    assert_ne!(seen[0].map_id, session, "a new session frame until then");
    for (k, p) in seen.iter().enumerate().skip(first_localized) {
        assert_eq!(
            p.localization,
            LocalizationState::Localized as u32,
            "keyframe {k}"
        );
        assert_eq!(p.map_id, session, "the saved map's frame");
        let got = Se2::new(p.lidar_pose[0], p.lidar_pose[1], p.lidar_pose[2]);
        // The nearest truth (scans that were no keyframe have no pose; a
        // wrong localisation is metres off any of them).
        let truth = *truths
            .iter()
            .min_by(|a, b| {
                let da = (a.x - got.x).hypot(a.y - got.y);
                let db = (b.x - got.x).hypot(b.y - got.y);
                da.total_cmp(&db)
            })
            .expect("truths");
        let d = (got.x - truth.x).hypot(got.y - truth.y);
        let a = wrap_angle(got.theta - truth.theta).abs().to_degrees();
        println!("keyframe {k}: {d:.3} m, {a:.2} deg from the truth");
        assert!(d <= 0.10 && a <= 2.0, "keyframe {k}: {d} m, {a} deg off");
    }
    let info = request(&ipc, MapCommand::Info, [0.0; 3], MapExportFormat::Nav2, "");
    println!("second run: {}", info.message());
    assert_eq!(info.map_id, session);
    assert_eq!(info.localization, LocalizationState::Localized as u32);
    assert!(info.message().contains("localized"), "{}", info.message());
    assert_eq!(
        last_layout_frame(&subs),
        Some((session, LocalizationState::Localized as u32)),
        "layouts are in the saved map's frame too"
    );
    // The command line, on the same service.
    let (ok, text) = layoutctl(&env, &["map", "info", "--json"]);
    assert!(
        ok && text.contains("\"localization\":\"localized\""),
        "{text}"
    );
    let svg = env.dir.join("svg");
    let (ok, text) = layoutctl(
        &env,
        &[
            "map",
            "export",
            "--format",
            "svg",
            "--out",
            svg.to_str().expect("utf-8"),
        ],
    );
    assert!(ok && svg.join("floorplan.svg").is_file(), "{text}");
    let (ok, text) = layoutctl(&env, &["localize", "--pose", "1,2"]);
    assert!(!ok && text.contains("expected x,y,theta"), "{text}");
    let (ok, text) = layoutctl(&env, &["localize", "--pose", "2.3,-0.1,1.57"]);
    assert!(ok && text.contains("localising near"), "{text}");
    let r = request(
        &ipc,
        MapCommand::Localize,
        [f64::NAN, 0.0, 0.0],
        MapExportFormat::Nav2,
        "",
    );
    assert_eq!(r.result, CONTROL_FAILED);
    assert!(r.message().contains("not finite"), "{}", r.message());
    drop(replay);
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit(Duration::from_secs(20)).success());
}

/// Keyframes of the paper's non-cluttered scene (`../shared`), or `None`.
fn noncluttered_scene() -> Option<std::path::PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/lidar-camera-dataset/noncluttered-scene");
    dir.join("lidar").is_dir().then_some(dir)
}

/// A dataset folder at `to` holding keyframes `range` of `from` (symbolic
/// links to its scans and images, numbered as there).
fn dataset_part(from: &Path, to: &Path, range: std::ops::RangeInclusive<usize>) {
    for sub in ["lidar", "images"] {
        fs::create_dir_all(to.join(sub)).expect("dataset part");
    }
    for n in range {
        std::os::unix::fs::symlink(
            from.join(format!("lidar/{n}.txt")),
            to.join(format!("lidar/{n}.txt")),
        )
        .expect("link scan");
        let image = from.join(format!("images/undist{n}.jpg"));
        if image.is_file() {
            std::os::unix::fs::symlink(&image, to.join(format!("images/undist{n}.jpg")))
                .expect("link image");
        }
    }
}

/// The map in a state file.
fn saved_map(env: &Env) -> layoutd_fusion::map::SavedMap {
    let saved: serde_json::Value =
        serde_json::from_slice(&fs::read(env.state_path()).expect("state.json")).expect("json");
    serde_json::from_value(saved["state"]["map"].clone()).expect("a saved map")
}

/// Stops a daemon and checks it exited cleanly.
fn stop(mut daemon: Proc) {
    daemon.signal(libc::SIGTERM);
    assert!(daemon.wait_exit(Duration::from_secs(30)).success());
}

/// For each wall of `reference` at least 0.5 m long: the counterpart in
/// `other` (within 5 deg, its middle within 0.25 m of the line, overlapping
/// it) and the largest distance of the overlap's endpoints, on either wall,
/// from the other wall's line; `None` without a counterpart.
fn wall_offsets(
    reference: &[(u32, layoutd_fusion::geometry::Segment2)],
    other: &[(u32, layoutd_fusion::geometry::Segment2)],
) -> Vec<(f64, Option<f64>)> {
    use layoutd_fusion::geometry::Segment2;
    let line_distance = |s: &Segment2, p: nalgebra::Point2<f64>| {
        let d = s.direction();
        (d.x * (p.y - s.a.y) - d.y * (p.x - s.a.x)).abs()
    };
    reference
        .iter()
        .map(|(_, r)| r)
        .filter(|r| r.length() >= 0.5)
        .map(|r| {
            let d = r.direction();
            let best = other
                .iter()
                .map(|(_, o)| o)
                .filter(|o| o.direction().dot(&d).abs() >= 5f64.to_radians().cos())
                .filter(|o| line_distance(r, nalgebra::center(&o.a, &o.b)) <= 0.25)
                .filter_map(|o| {
                    // The overlap along the reference's line.
                    let t = |p: nalgebra::Point2<f64>| d.dot(&(p - r.a));
                    let (o0, o1) = (t(o.a).min(t(o.b)), t(o.a).max(t(o.b)));
                    let (lo, hi) = (o0.max(0.0), o1.min(r.length()));
                    (hi - lo >= 0.1).then(|| {
                        let at = |s: f64| r.a + d * s;
                        let on_ref = [at(lo), at(hi)];
                        let worst_ref = on_ref
                            .iter()
                            .map(|p| line_distance(o, *p))
                            .fold(0.0, f64::max);
                        let worst_other = [o.a, o.b]
                            .iter()
                            .filter(|p| (lo - 1e-9..=hi + 1e-9).contains(&t(**p)))
                            .map(|p| line_distance(r, *p))
                            .fold(0.0, f64::max);
                        worst_ref.max(worst_other)
                    })
                })
                .min_by(f64::total_cmp);
            (r.length(), best)
        })
        .collect()
}

/// The paper's non-cluttered scene replayed whole, and in two halves with a
/// restart between them (the second layoutd restores the first's map and
/// relocalises in it): one map in one frame, each wall within 5 cm of its
/// counterpart in the uninterrupted run (same frame, no registration).
fn two_halves_end_in_one_map() {
    let Some(scene) = noncluttered_scene() else {
        eprintln!(
            "SKIPPED two_halves_end_in_one_map: the paper's dataset \
             (../shared/data/lidar-camera-dataset/noncluttered-scene) is absent"
        );
        return;
    };
    let n = fs::read_dir(scene.join("lidar")).expect("lidar/").count();
    let half = n / 2;
    let config = DaemonConfig {
        lockstep: true,
        // The dataset's scans are about 7 cm apart: the smallest spacing
        // keeps most of them.
        keyframe_distance_m: 0.05,
        keyframe_rotation_rad: Some(0.05),
        ..DaemonConfig::default()
    };

    // Uninterrupted.
    let whole = Env::new("map", "whole");
    whole.write_config(&config);
    let all = whole.dir.join("all");
    dataset_part(&scene, &all, 1..=n);
    let daemon = whole.layoutd(1);
    whole.wait_log(1, "layoutd ready", Duration::from_secs(20));
    let mut replay = whole.replay(&all);
    assert!(replay.wait_exit(Duration::from_secs(900)).success());
    stop(daemon);
    let reference = saved_map(&whole);

    // Two halves, a restart between.
    let env = Env::new("map", "halves");
    env.write_config(&config);
    let (first, second) = (env.dir.join("first"), env.dir.join("second"));
    dataset_part(&scene, &first, 1..=half);
    dataset_part(&scene, &second, half + 1..=n);
    let ipc = env.ipc();
    let subs = Subs {
        poses: ipc.pose_subscriber().expect("pose sub"),
        layouts: ipc.layout_subscriber().expect("layout sub"),
        statuses: ipc.alignment_subscriber().expect("status sub"),
    };
    let daemon = env.layoutd(1);
    env.wait_log(1, "layoutd ready", Duration::from_secs(20));
    let mut replay = env.replay(&first);
    let _ = poses(&subs, &mut replay, Duration::from_secs(900));
    stop(daemon);
    let map_id = saved_map(&env).map_id;
    let daemon = env.layoutd(2);
    env.wait_log(2, "layoutd ready", Duration::from_secs(20));
    let mut replay = env.replay(&second);
    let seen = poses(&subs, &mut replay, Duration::from_secs(900));
    stop(daemon);
    let localized = seen
        .iter()
        .position(|p| p.localization == LocalizationState::Localized as u32);
    println!(
        "two halves: {} keyframes, then {}; the second localised from its keyframe {localized:?} on",
        half,
        n - half
    );
    let first_localized = localized.expect("the second half localises in the first's map");
    assert!(seen[first_localized..]
        .iter()
        .all(|p| p.map_id == map_id && p.localization == LocalizationState::Localized as u32));
    let joined = saved_map(&env);
    assert_eq!(joined.map_id, map_id, "one map");

    let offsets = wall_offsets(&reference.walls, &joined.walls);
    if std::env::var_os("HALVES_DEBUG").is_some() {
        for (id, w) in &reference.walls {
            println!(
                "reference wall {id}: {:.3},{:.3} -> {:.3},{:.3}",
                w.a.x, w.a.y, w.b.x, w.b.y
            );
        }
        for (id, w) in &joined.walls {
            println!(
                "joined wall {id}: {:.3},{:.3} -> {:.3},{:.3}",
                w.a.x, w.a.y, w.b.x, w.b.y
            );
        }
        println!("{offsets:?}");
    }
    let matched: Vec<f64> = offsets.iter().filter_map(|(_, d)| *d).collect();
    let length: f64 = offsets.iter().map(|(l, _)| l).sum();
    let unmatched: f64 = offsets
        .iter()
        .filter(|(_, d)| d.is_none())
        .map(|(l, _)| l)
        .sum();
    let worst = matched.iter().copied().fold(0.0, f64::max);
    let mut sorted = matched.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0.0);
    let within: f64 = offsets
        .iter()
        .filter(|(_, d)| d.is_some_and(|d| d <= 0.05))
        .map(|(l, _)| l)
        .sum();
    println!(
        "walls of the uninterrupted run (>= 0.5 m): {} ({length:.1} m); with a counterpart in the \
         two-halves map: {} (median offset {median:.3} m, worst {worst:.3} m); within 5 cm: \
         {:.1} m ({:.0} %); without a counterpart: {:.1} m",
        offsets.len(),
        matched.len(),
        within,
        100.0 * within / length.max(1e-9),
        unmatched.abs(),
    );
    assert!(first_localized <= 3, "localised within three keyframes");
    // Every wall within 5 cm (docs/results.md §15): the restored walls are
    // refitted with what the second half saw, and the second half tracks
    // against the map it grows (docs/design.md §10.4).
    assert!(median <= 0.01, "median wall offset {median:.3} m");
    assert!(worst <= 0.05, "worst wall offset {worst:.3} m");
    assert!(
        unmatched <= 0.05 * length,
        "{unmatched:.1} m of {length:.1} m of walls have no counterpart"
    );
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--replay") {
        return support::replay_child(&args[2..], "map-replay");
    }
    // `layoutctl` (its own crate, so no CARGO_BIN_EXE here): this binary
    // runs its code as a process of its own.
    if args.get(1).map(String::as_str) == Some("--layoutctl") {
        return layoutctl::main_from(
            std::iter::once("layoutctl".to_string()).chain(args[2..].iter().cloned()),
        );
    }
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, fn()); 2] = [
        (
            "restart_relocalises_and_exports",
            restart_relocalises_and_exports,
        ),
        ("two_halves_end_in_one_map", two_halves_end_in_one_map),
    ];
    support::run_tests(&tests, filter.as_deref())
}
