//! Recording and replaying live sessions (`layoutctl record`, MCAP), across
//! real processes: the replay (the `replay-driver` code in lockstep) ->
//! layoutd -> `layoutctl record`, each its own process on a root of its own.
//!
//! - `recorded_session_replays_exactly`: the determinism contract.
//!   1. A live session (the simulator's room replayed in lockstep) recorded
//!      with `layoutctl record --frames all`; `layoutctl run --dataset
//!      rec.mcap` (its recorded config, no prior: the daemon had none) gives
//!      bit for bit the keyframe poses and alignment states this test
//!      received live (`keyframes.csv`, floats in shortest round-trip form),
//!      and the recording's raw poses are the ones received.
//!   2. The recording replayed (`replay-driver --dataset rec.mcap`, the MCAP
//!      source) into a fresh layoutd and recorded again: the same sensor
//!      messages (headers, samples and pixels; stamps moved by one shift),
//!      and the same poses and states as the first session.
//!   3. An independent reader, the Python `mcap` package with Foxglove's
//!      protobuf schemas (`mcap-protobuf-support`), in a venv: every
//!      channel, its schema and encoding, and its message count as this
//!      crate's reader counts them; every protobuf and JSON message decodes.
//!      Skipped with a message where python3 or its venv module is missing.
//! - `sigkilled_recorder_keeps_its_chunks`: scans published one by one,
//!   each waited for in the growing file (chunks closed every 0.1 s); the
//!   recorder SIGKILLed: the file reads up to its last complete chunk (every
//!   scan seen before the kill, bit for bit), the Python reader reads the
//!   same count, and `layoutctl record --repair` makes it a complete file.
//!
//! This binary has its own `main` (`harness = false`) so that it can also be
//! the replay process (`--replay ROOT DATASET`) and `layoutctl`
//! (`--layoutctl ARGS`). Nothing synchronises by sleeping: the test waits
//! for messages, log lines, file contents and process exits, each with a
//! deadline.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use layoutd::offline::{keyframe_row, KEYFRAMES_CSV_HEADER};
use layoutd_ipc::{AlignedPose, AlignmentStatus, Topic};
use layoutd_record::{End, Message, RecordingReader};
use layoutd_sim::{Scenario, Simulator};

mod python_support;
mod support;
use support::{DaemonConfig, Env, Proc};

/// Keyframes of the session (every replayed scan is one).
const KEYFRAMES: usize = 10;

fn room() -> Simulator {
    Simulator::new(Scenario::builtin("room").expect("builtin room")).expect("simulator")
}

fn test_env(name: &str) -> Env {
    let env = Env::new("record", name);
    env.write_config(&DaemonConfig {
        lockstep: true,
        keyframe_distance_m: 0.05,
        ..DaemonConfig::default()
    });
    env
}

/// Runs this binary as `layoutctl ARGS` (a child process).
fn layoutctl(args: &[&str]) -> Command {
    let mut c = Command::new(std::env::current_exe().expect("test exe"));
    c.arg("--layoutctl").args(args).env_remove("LAYOUTD_CONFIG");
    c
}

/// Starts `layoutctl --config CFG record --out OUT EXTRA...`, its stderr in
/// `log`, and waits until it listens.
fn recorder(env: &Env, out: &Path, extra: &[&str], log: &Path) -> Proc {
    let cfg = env.config_path();
    let mut args = vec![
        "--config",
        cfg.to_str().expect("utf-8 path"),
        "record",
        "--out",
        out.to_str().expect("utf-8 path"),
    ];
    args.extend_from_slice(extra);
    let child = layoutctl(&args)
        .stdout(Stdio::null())
        .stderr(fs::File::create(log).expect("log"))
        .spawn()
        .expect("spawn recorder");
    let p = Proc {
        child,
        name: "layoutctl record",
    };
    support::wait_log(log, "layoutctl: recording", Duration::from_secs(30));
    p
}

/// What the test received live: each keyframe's pose and its status.
struct Live {
    poses: BTreeMap<u64, AlignedPose>,
    statuses: BTreeMap<u64, AlignmentStatus>,
}

impl Live {
    fn rows(&self) -> Vec<String> {
        self.poses
            .iter()
            .map(|(id, p)| keyframe_row(p, &self.statuses[id]))
            .collect()
    }
}

/// Receives poses and statuses until every keyframe has both.
fn collect(env: &Env, ipc: &layoutd_ipc::transport::Ipc, replay: &mut Proc, n: u32) -> Live {
    let poses_sub = ipc.pose_subscriber().expect("pose sub");
    let status_sub = ipc.alignment_subscriber().expect("status sub");
    collect_on(env, &poses_sub, &status_sub, replay, n)
}

fn collect_on(
    env: &Env,
    poses_sub: &layoutd_ipc::transport::PoseSubscriber,
    status_sub: &layoutd_ipc::transport::AlignmentSubscriber,
    replay: &mut Proc,
    n: u32,
) -> Live {
    let mut live = Live {
        poses: BTreeMap::new(),
        statuses: BTreeMap::new(),
    };
    let t0 = Instant::now();
    while live.poses.len() < KEYFRAMES || live.statuses.len() < KEYFRAMES {
        let s = status_sub
            .receive_timeout(Duration::from_millis(200))
            .expect("receive status");
        while let Some(p) = poses_sub.receive().expect("receive pose") {
            live.poses.insert(p.payload().keyframe_id, *p.payload());
        }
        if let Some(s) = s {
            let s = *s.payload();
            // The status at start-up comes before any pose.
            if live.poses.contains_key(&s.keyframe_id) {
                live.statuses.insert(s.keyframe_id, s);
            }
        }
        if let Some(st) = replay.exited() {
            assert!(st.success(), "replay failed: {st:?}\n{}", env.log(n));
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "poses {:?}, statuses {:?}\n{}",
            live.poses.keys().collect::<Vec<_>>(),
            live.statuses.keys().collect::<Vec<_>>(),
            env.log(n)
        );
    }
    live
}

/// Stops a recorder with SIGINT and checks it finished cleanly.
fn stop_recorder(mut rec: Proc, log: &Path) {
    rec.signal(libc::SIGINT);
    let st = rec.wait_exit(Duration::from_secs(30));
    assert!(st.success(), "recorder: {st:?}\n{}", support::read_log(log));
}

/// Every raw message of a recording, and how it ended.
fn read_raw(path: &Path) -> (Vec<Message>, End, BTreeMap<String, u64>) {
    let mut r = RecordingReader::open(path).expect("open recording");
    let mut out = Vec::new();
    while let Some(m) = r.next_message().expect("read recording") {
        out.push(m.message);
    }
    // Count every channel (the Foxglove ones too).
    let mut all = RecordingReader::open(path).expect("open recording");
    while all.next_item().expect("read").is_some() {}
    (out, r.end().clone(), all.counts().clone())
}

fn sensors(msgs: &[Message], topic: Topic) -> Vec<&Message> {
    msgs.iter().filter(|m| m.topic() == topic).collect()
}

/// The sensor messages of two recordings are the same but for one shift of
/// every stamp.
fn assert_same_sensors(a: &[Message], b: &[Message]) {
    for topic in [Topic::Scan, Topic::Frame] {
        let (xa, xb) = (sensors(a, topic), sensors(b, topic));
        assert_eq!(xa.len(), xb.len(), "{topic:?}: as many messages");
        assert!(!xa.is_empty(), "{topic:?}: recorded");
        // One shift of the raw stamps (a scan's middle stamp rounds).
        let raw = |m: &Message| match m {
            Message::Scan { header, .. } => header.stamp_start_ns,
            other => other.stamp_ns(),
        };
        let shift = raw(xb[0]) as i128 - raw(xa[0]) as i128;
        for (k, (ma, mb)) in xa.iter().zip(&xb).enumerate() {
            match (ma, mb) {
                (
                    Message::Scan {
                        header: ha,
                        samples: sa,
                    },
                    Message::Scan {
                        header: hb,
                        samples: sb,
                    },
                ) => {
                    let mut hb2 = *hb;
                    hb2.stamp_start_ns = (hb.stamp_start_ns as i128 - shift) as u64;
                    hb2.stamp_end_ns = (hb.stamp_end_ns as i128 - shift) as u64;
                    assert_eq!(*ha, hb2, "scan {k}: the header, stamps shifted");
                    assert_eq!(
                        ma.to_bytes()[size_of::<layoutd_ipc::ScanHeader>()..],
                        mb.to_bytes()[size_of::<layoutd_ipc::ScanHeader>()..],
                        "scan {k}: the samples bit for bit ({} of them)",
                        sa.len().max(sb.len())
                    );
                }
                (
                    Message::Frame {
                        header: ha,
                        pixels: pa,
                    },
                    Message::Frame {
                        header: hb,
                        pixels: pb,
                    },
                ) => {
                    let mut hb2 = *hb;
                    hb2.stamp_ns = (hb.stamp_ns as i128 - shift) as u64;
                    assert_eq!(*ha, hb2, "frame {k}: the header, stamp shifted");
                    assert!(pa == pb, "frame {k}: the pixels");
                }
                _ => panic!("{topic:?} {k}: kinds differ"),
            }
        }
    }
}

/// `keyframes.csv` rows with the stamp column (the second) taken out.
fn without_stamps(rows: &[String]) -> Vec<String> {
    rows.iter()
        .map(|r| {
            let mut f: Vec<&str> = r.split(',').collect();
            f.remove(1);
            f.join(",")
        })
        .collect()
}

fn offline_rows(env: &Env, rec: &Path, out: &Path) -> Vec<String> {
    let o = layoutctl(&[
        "run",
        "--dataset",
        rec.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ])
    .current_dir(&env.dir)
    .output()
    .expect("layoutctl run");
    assert!(
        o.status.success(),
        "layoutctl run: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let csv = fs::read_to_string(out.join("keyframes.csv")).expect("keyframes.csv");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some(KEYFRAMES_CSV_HEADER));
    lines.map(str::to_string).collect()
}

fn recorded_session_replays_exactly() {
    let env = test_env("contract");
    let data = env.dir.join("room");
    support::write_room(&room(), &data, 1..=KEYFRAMES);
    let ipc = env.ipc();

    // 1. The live session, recorded.
    let poses_sub = ipc.pose_subscriber().expect("pose sub");
    let status_sub = ipc.alignment_subscriber().expect("status sub");
    let _daemon = env.layoutd(1);
    env.wait_log(1, "layoutd ready", Duration::from_secs(30));
    let rec1 = env.dir.join("rec1.mcap");
    let log1 = env.dir.join("record-1.log");
    let recorder1 = recorder(&env, &rec1, &["--frames", "all"], &log1);
    let mut replay = env.replay(&data);
    let live = collect_on(&env, &poses_sub, &status_sub, &mut replay, 1);
    assert!(replay.wait_exit(Duration::from_secs(30)).success());
    stop_recorder(recorder1, &log1);
    drop(_daemon);

    let (raw1, end1, counts1) = read_raw(&rec1);
    assert_eq!(end1, End::Complete);
    let recorded_poses: Vec<AlignedPose> = raw1
        .iter()
        .filter_map(|m| match m {
            Message::Pose(p) => Some(*p),
            _ => None,
        })
        .collect();
    assert_eq!(
        recorded_poses,
        live.poses.values().copied().collect::<Vec<_>>(),
        "the recording's poses are the ones published live"
    );
    let live_rows = live.rows();
    let off1 = offline_rows(&env, &rec1, &env.dir.join("offline1"));
    assert_eq!(off1.len(), KEYFRAMES, "one offline keyframe per live one");
    for (k, (a, b)) in live_rows.iter().zip(&off1).enumerate() {
        assert_eq!(
            a, b,
            "keyframe {k}: live (left) and offline from the recording (right)"
        );
    }
    let tracking = live
        .statuses
        .values()
        .filter(|s| s.state == layoutd_ipc::AlignmentState::Tracking as u32)
        .count();
    println!(
        "live == offline from rec1.mcap, bit for bit, on {KEYFRAMES} keyframes ({tracking} tracking)"
    );

    // 2. The recording replayed into a fresh daemon, recorded again.
    let _ = fs::remove_file(env.state_path());
    let _daemon = env.layoutd(2);
    env.wait_log(2, "layoutd ready", Duration::from_secs(30));
    let rec2 = env.dir.join("rec2.mcap");
    let log2 = env.dir.join("record-2.log");
    let recorder2 = recorder(&env, &rec2, &["--frames", "all"], &log2);
    let mut replay = env.replay(&rec1);
    let live2 = collect(&env, &ipc, &mut replay, 2);
    assert!(replay.wait_exit(Duration::from_secs(30)).success());
    stop_recorder(recorder2, &log2);
    let (raw2, end2, _) = read_raw(&rec2);
    assert_eq!(end2, End::Complete);
    assert_same_sensors(&raw1, &raw2);
    assert_eq!(
        without_stamps(&live2.rows()),
        without_stamps(&live_rows),
        "the replayed recording gives the live session's poses and states"
    );
    println!("rec1 replayed and recorded again: the same sensor messages and the same poses");

    // 3. The independent reader.
    python_check_complete(&env, &rec1, &counts1);
}

/// A venv with the Python MCAP reader, or why there is none.
fn mcap_venv(env: &Env) -> Option<python_support::Venv> {
    if let Some(why) = python_support::python_missing() {
        println!("SKIPPED the Python MCAP reader: {why}");
        return None;
    }
    // One venv for the runs (kept under the target directory): created
    // and installed when it cannot import the packages.
    let _ = env;
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mcap-venv");
    let venv = python_support::Venv { dir: dir.clone() };
    let ready = Command::new(venv.bin("python"))
        .args(["-c", "import mcap, mcap_protobuf"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ready {
        let _ = fs::remove_dir_all(&dir);
        python_support::run_ok(
            Command::new("python3").arg("-m").arg("venv").arg(&dir),
            "python3 -m venv",
        );
        python_support::run_ok(
            Command::new(venv.bin("pip"))
                .args([
                    "install",
                    "--disable-pip-version-check",
                    "--quiet",
                    "mcap",
                    "mcap-protobuf-support",
                ])
                .env("PIP_CACHE_DIR", python_support::pip_cache()),
            "pip install mcap mcap-protobuf-support",
        );
    }
    Some(venv)
}

fn check_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_check.py")
}

fn python_report(venv: &python_support::Venv, mode: &str, file: &Path) -> serde_json::Value {
    let o = Command::new(venv.bin("python"))
        .arg(check_script())
        .arg(mode)
        .arg(file)
        .output()
        .expect("python");
    assert!(
        o.status.success(),
        "mcap_check.py {mode}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("JSON from mcap_check.py")
}

fn python_counts(v: &serde_json::Value) -> BTreeMap<String, u64> {
    v["channels"]
        .as_object()
        .expect("channels")
        .iter()
        .map(|(t, c)| (t.clone(), c["count"].as_u64().expect("count")))
        .collect()
}

fn python_check_complete(env: &Env, rec: &Path, ours: &BTreeMap<String, u64>) {
    let Some(venv) = mcap_venv(env) else { return };
    let v = python_report(&venv, "complete", rec);
    assert_eq!(&python_counts(&v), ours, "every channel and its count");
    let schema = |t: &str| {
        v["channels"][t]["schema"]
            .as_str()
            .unwrap_or("")
            .to_string()
    };
    let expected = [
        ("/lidar/points", "foxglove.PointCloud"),
        ("/tf", "foxglove.FrameTransforms"),
        ("/camera/image/compressed", "foxglove.CompressedImage"),
        ("/camera/calibration", "foxglove.CameraCalibration"),
        ("/layout/scene", "foxglove.SceneUpdate"),
        ("/alignment/status", "layoutd.AlignmentStatus"),
        ("/layoutd/scan", "layoutd.v2.ScanHeader+LidarSample[]"),
        ("/layoutd/frame", "layoutd.v2.FrameHeader+u8[]"),
        ("/layoutd/pose", "layoutd.v2.AlignedPose"),
        ("/layoutd/layout", "layoutd.v2.Layout"),
        ("/layoutd/alignment", "layoutd.v2.AlignmentStatus"),
    ];
    for (topic, name) in expected {
        assert_eq!(schema(topic), name, "{topic}'s schema");
    }
    assert_eq!(ours["/lidar/points"], ours["/layoutd/scan"]);
    assert_eq!(ours["/tf"], KEYFRAMES as u64);
    let decoded = v["decoded"].as_u64().expect("decoded");
    let foxglove: u64 = ours
        .iter()
        .filter(|(t, _)| !t.starts_with("/layoutd/"))
        .map(|(_, n)| n)
        .sum();
    assert_eq!(decoded, foxglove, "every Foxglove message decodes");
    let meta: Vec<&str> = v["metadata"]
        .as_array()
        .expect("metadata")
        .iter()
        .filter_map(|m| m.as_str())
        .collect();
    for name in [
        "layoutd.versions",
        "layoutd.config",
        "layoutd.clock",
        "layoutd.summary",
    ] {
        assert!(meta.contains(&name), "metadata {name} in {meta:?}");
    }
    println!(
        "Python mcap + mcap-protobuf-support: {} channels, {decoded} Foxglove messages decoded",
        ours.len()
    );
}

fn sigkilled_recorder_keeps_its_chunks() {
    let env = test_env("sigkill");
    let ipc = env.ipc();
    let scans = ipc.scan_publisher().expect("scan publisher");
    let rec = env.dir.join("cut.mcap");
    let log = env.dir.join("record.log");
    let mut recorder = recorder(
        &env,
        &rec,
        &["--topics", "scan", "--flush-interval", "0.1"],
        &log,
    );
    let sim = room();
    let mut published: Vec<Vec<u8>> = Vec::new();
    const WAITED: u64 = 12;
    let publish = |k: u64| {
        let kf = sim.keyframes()[k as usize % sim.keyframes().len()];
        let scan = sim.scan_at(kf.scan_start_ns);
        let returns: Vec<layoutd_dataset::Return> = scan
            .samples
            .iter()
            .map(|s| layoutd_dataset::Return {
                angle: s.angle,
                range: s.range,
                quality: s.quality,
            })
            .collect();
        let keyframe = layoutd_dataset::Keyframe {
            index: k,
            returns,
            image: image::GrayImage::new(1, 1),
        };
        layoutd_drivers::replay::publish_scan(&scans, &keyframe, k, 1_000_000 * (k + 1), 0)
            .expect("publish");
    };
    let recorded = |path: &Path| -> Vec<Vec<u8>> {
        let mut r = RecordingReader::open(path).expect("open");
        let mut v = Vec::new();
        while let Some(m) = r.next_message().expect("a growing file reads") {
            v.push(m.message.to_bytes());
        }
        v
    };
    for k in 0..WAITED {
        publish(k);
        let t0 = Instant::now();
        loop {
            let got = recorded(&rec);
            if got.len() as u64 > k {
                if published.len() as u64 <= k {
                    published.push(got[k as usize].clone());
                }
                break;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "scan {k} not in the file within 30 s\n{}",
                support::read_log(&log)
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    // One more, then the kill: it may or may not have reached the file.
    publish(WAITED);
    recorder.signal(libc::SIGKILL);
    recorder.wait_exit(Duration::from_secs(10));

    let got = recorded(&rec);
    assert!(
        got.len() as u64 >= WAITED,
        "{} of {WAITED} scans",
        got.len()
    );
    assert_eq!(got[..WAITED as usize], published[..], "bit for bit");
    let mut r = RecordingReader::open(&rec).expect("open");
    while r.next_message().expect("read").is_some() {}
    assert!(
        matches!(r.end(), End::Truncated { .. }),
        "a killed recorder's file has no footer: {:?}",
        r.end()
    );
    let fixed = env.dir.join("fixed.mcap");
    let o = layoutctl(&[
        "record",
        "--repair",
        rec.to_str().expect("utf-8"),
        "--out",
        fixed.to_str().expect("utf-8"),
    ])
    .output()
    .expect("layoutctl record --repair");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (again, end, counts) = read_raw(&fixed);
    assert_eq!(end, End::Complete);
    assert_eq!(
        again.iter().map(Message::to_bytes).collect::<Vec<_>>(),
        got,
        "the repaired file holds what the cut one did"
    );
    println!(
        "SIGKILLed after {WAITED} scans: {} read back, repaired into a complete file",
        got.len()
    );
    if let Some(venv) = mcap_venv(&env) {
        let cut = python_report(&venv, "cut", &rec);
        let mut ours = RecordingReader::open(&rec).expect("open");
        while ours.next_item().expect("read").is_some() {}
        assert_eq!(
            &python_counts(&cut),
            ours.counts(),
            "the Python reader reads the cut file as far ({:?})",
            cut["error"]
        );
        let full = python_report(&venv, "complete", &fixed);
        assert_eq!(python_counts(&full), counts);
        println!("Python reads the cut file to the same point and the repaired one whole");
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("--replay") => return support::replay_child(&args[2..], "record-replay"),
        Some("--layoutctl") => {
            let mut a = vec!["layoutctl".to_string()];
            a.extend(args[2..].iter().cloned());
            return layoutctl::main_from(a);
        }
        _ => {}
    }
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, fn()); 2] = [
        (
            "recorded_session_replays_exactly",
            recorded_session_replays_exactly,
        ),
        (
            "sigkilled_recorder_keeps_its_chunks",
            sigkilled_recorder_keeps_its_chunks,
        ),
    ];
    support::run_tests(&tests, filter.as_deref())
}
