//! `layoutd-viz` between real processes, read by a client that is not the
//! server's code.
//!
//! The replay (the `replay-driver` code, in lockstep so nothing is dropped)
//! feeds the simulator's room to a real layoutd (the daemon's code as the
//! `layoutd` binary runs it), both children of this test binary on a
//! service root of the test's own; the `layoutd-viz` binary serves them on
//! a free port it picks (`--port 0`, read from its `ready ws://...` line).
//! The client is a Python script (`tests/python/ws_client.py`) in a fresh
//! venv with `websockets`, `protobuf` and `pillow` from PyPI: it connects
//! (subprotocol `foxglove.sdk.v1`: the SDK's name of the protocol
//! `foxglove.websocket.v1`, which it no longer negotiates under the old
//! name), reads serverInfo and the advertisement, subscribes to every channel and decodes the protobuf
//! messages with the FileDescriptorSets the advertisement carries.
//!
//! - `a_foxglove_client_decodes_scans_transforms_and_images`: every channel
//!   is advertised with its schema; the decoded point clouds are scans
//!   layoutd's replay published (this test reads them from iceoryx2, as
//!   `layoutctl echo scan` does), point for point; the `map -> lidar`
//!   transforms are published poses (x, y, theta, the stamp plus the
//!   daemon's clock offset) and `lidar -> camera` comes exactly with the
//!   poses whose camera is valid; the images are JPEGs that decode to the
//!   configured width at the frames' aspect; the calibration check arrives
//!   once the alignment is valid; SIGTERM ends the viewer cleanly.
//! - `a_bad_bind_is_refused_with_its_key`: `--bind localhost:8765` is
//!   refused naming `viz.bind`, before anything starts.
//!
//! Skips with a message when python3 or its venv module is missing; fails
//! when pip cannot install the packages. Waits are on lines and conditions
//! with deadlines, never sleeps.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::{self, Receiver};
use std::sync::Arc;
use std::time::{Duration, Instant};

use layoutd_drivers::replay::{Pacing, ReplaySettings, Replayer};
use layoutd_ipc::transport::{Ipc, IpcOptions};
use layoutd_ipc::{AlignedPose, SAMPLE_FLAG_NO_RETURN};
use serde_json::Value;

/// Keyframes replayed, every scan a keyframe: the alignment becomes valid
/// (the validity gate, docs/design.md §6.8) from about the room's keyframe 13.
const KEYFRAMES: usize = 30;
/// `[viz] image_width` of the test.
const IMAGE_WIDTH: u32 = 320;
/// Deadline of each wait.
const LIMIT: Duration = Duration::from_secs(240);

// ---------------------------------------------------------------- children

/// A child killed when the test ends, however it ends.
struct Proc {
    child: Child,
    name: &'static str,
}

impl Proc {
    fn term(&self) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
    }

    fn wait_exit(&mut self, limit: Duration) -> std::process::ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("try_wait") {
                return s;
            }
            assert!(
                t0.elapsed() < limit,
                "{} did not exit in {limit:?}",
                self.name
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The lines of a child's pipe, echoed with a tag, for waiting on.
fn lines(pipe: impl Read + Send + 'static, tag: &'static str) -> Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(pipe).lines() {
            let Ok(line) = line else { break };
            eprintln!("[{tag}] {line}");
            // Keep draining: a full pipe would block the child's logging.
            let _ = tx.send(line);
        }
    });
    rx
}

fn wait_line(rx: &Receiver<String>, needle: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let left = limit.saturating_sub(t0.elapsed());
        match rx.recv_timeout(left) {
            Ok(l) if l.contains(needle) => return l,
            Ok(_) => {}
            Err(e) => panic!("no line with {needle:?} within {limit:?}: {e}"),
        }
    }
}

/// A test's root and folder, with the room's dataset and a config.
struct Env {
    root: String,
    dir: PathBuf,
}

impl Env {
    fn new(name: &str) -> Env {
        let pid = std::process::id();
        let dir = std::env::temp_dir().join(format!("layoutd-viz-{name}-{pid}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("state")).expect("tmp dir");
        let env = Env {
            root: format!("layoutd-viz-test/{name}-{pid}"),
            dir,
        };
        let text = format!(
            "[ipc]\nroot = \"{}\"\n\n[log]\nlevel = \"info\"\n\n[replay]\nlockstep = true\n\n\
             [daemon]\nstate_dir = \"state\"\nstale_sensor_timeout_s = 60.0\n\n\
             [daemon.keyframe]\ndistance_m = 0.05\nrotation_rad = 0.01\n\n\
             [viz]\nport = 0\nimage_width = {IMAGE_WIDTH}\n",
            env.root
        );
        std::fs::write(env.config(), text).expect("config");
        env
    }

    fn config(&self) -> PathBuf {
        self.dir.join("layoutd.toml")
    }

    fn layoutd(&self) -> Proc {
        let log = std::fs::File::create(self.dir.join("layoutd.log")).expect("log");
        let child = Command::new(std::env::current_exe().expect("exe"))
            .arg("--layoutd")
            .arg(self.config())
            .env_remove("NOTIFY_SOCKET")
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("spawn layoutd");
        Proc {
            child,
            name: "layoutd",
        }
    }

    fn replay(&self) -> Proc {
        let child = Command::new(std::env::current_exe().expect("exe"))
            .arg("--replay")
            .arg(&self.root)
            .arg(self.dir.join("room"))
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn replay");
        Proc {
            child,
            name: "replay",
        }
    }

    fn viz(&self, extra: &[&str]) -> Command {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_layoutd-viz"));
        cmd.arg("--config")
            .arg(self.config())
            .args(extra)
            .env("RUST_LOG", "info")
            .env_remove("NOTIFY_SOCKET");
        cmd
    }
}

impl Drop for Env {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

fn write_room(dir: &Path, n: usize) {
    use layoutd_sim::{Scenario, Simulator};
    let sim = Simulator::new(Scenario::builtin("room").expect("room")).expect("simulator");
    std::fs::create_dir_all(dir.join("lidar")).expect("lidar dir");
    std::fs::create_dir_all(dir.join("images")).expect("images dir");
    for kf in sim
        .keyframes()
        .iter()
        .filter(|k| (1..=n).contains(&k.number))
    {
        let k = kf.number;
        let scan = sim.scan_at(kf.scan_start_ns);
        std::fs::write(dir.join(format!("lidar/{k}.txt")), scan.to_dataset_text()).expect("scan");
        let frame = sim.frame_at(kf.frame_ns);
        image::save_buffer(
            dir.join(format!("images/undist{k}.png")),
            &frame.pixels,
            frame.width,
            frame.height,
            image::ExtendedColorType::L8,
        )
        .expect("image");
    }
}

/// The child modes of this binary: the daemon's and the replay's code.
fn child_main(args: &[String]) -> Option<ExitCode> {
    match args.get(1).map(String::as_str) {
        Some("--layoutd") => {
            let path = PathBuf::from(&args[2]);
            let config = layoutd_config::check_file(&path).expect("config");
            let log = layoutd::daemon::logging::init(config.log.level);
            let overrides = layoutd::daemon::Overrides::default();
            Some(
                match layoutd::daemon::run(config, &path, &overrides, &log) {
                    Ok(()) => ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("layoutd: {e}");
                        ExitCode::FAILURE
                    }
                },
            )
        }
        Some("--replay") => {
            let ipc =
                Ipc::open_with(&args[2], &IpcOptions::new("viz-test-replay")).expect("replay ipc");
            let settings = ReplaySettings {
                dataset: PathBuf::from(&args[3]),
                pacing: Pacing::Lockstep {
                    timeout: Duration::from_secs(60),
                },
                interval: Duration::from_millis(200),
                on_malformed: layoutd_config::OnMalformed::Stop,
                looping: false,
                device_id: 0,
            };
            Some(
                match Replayer::new(&ipc, settings, Arc::new(AtomicBool::new(false))).run() {
                    Ok(_) => ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("replay: {e}");
                        ExitCode::FAILURE
                    }
                },
            )
        }
        _ => None,
    }
}

// ------------------------------------------------------------------ python

/// Why the Python client cannot run here, if it cannot.
fn python_missing() -> Option<String> {
    match Command::new("python3")
        .args(["-c", "import venv, ensurepip"])
        .output()
    {
        Err(e) => Some(format!("python3 cannot be run ({e})")),
        Ok(o) if !o.status.success() => {
            Some("python3 has no venv module (install python3-venv)".into())
        }
        Ok(_) => None,
    }
}

/// A venv with the client's packages (made once per target directory).
fn venv() -> PathBuf {
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("viz-ws-client-venv");
    let python = venv.join("bin/python");
    let ready = venv.join("installed");
    if !ready.exists() {
        let _ = std::fs::remove_dir_all(&venv);
        let ok = Command::new("python3")
            .arg("-m")
            .arg("venv")
            .arg(&venv)
            .status()
            .expect("venv")
            .success();
        assert!(ok, "python3 -m venv failed");
        let out = Command::new(venv.join("bin/pip"))
            .args([
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "websockets>=13,<18",
                "protobuf>=5,<8",
                "pillow>=10,<13",
            ])
            .env(
                "PIP_CACHE_DIR",
                Path::new(env!("CARGO_TARGET_TMPDIR")).join("python-cache/pip"),
            )
            .output()
            .expect("pip");
        assert!(
            out.status.success(),
            "pip install websockets protobuf pillow: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::write(&ready, "").expect("marker");
    }
    python
}

// ------------------------------------------------------------------- tests

/// What this test read from iceoryx2 while the client ran.
#[derive(Default)]
struct Published {
    /// Each scan's valid points as the encoder computes them (f32).
    scans: Vec<Vec<[f32; 2]>>,
    /// Poses by keyframe id.
    poses: BTreeMap<u64, AlignedPose>,
    /// The frames' size.
    frame_size: Option<(u32, u32)>,
}

fn scan_points(samples: &[layoutd_ipc::LidarSample]) -> Vec<[f32; 2]> {
    samples
        .iter()
        .filter(|s| {
            s.flags & SAMPLE_FLAG_NO_RETURN == 0
                && !s.range_m.is_nan()
                && s.range_m > 0.0
                && s.angle_rad.is_finite()
        })
        .map(|s| {
            let (sin, cos) = s.angle_rad.sin_cos();
            [s.range_m * cos, s.range_m * sin]
        })
        .collect()
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("a number")
}

fn a_foxglove_client_decodes_scans_transforms_and_images() {
    if let Some(why) = python_missing() {
        println!("skipped: {why}");
        return;
    }
    let python = venv();
    let env = Env::new("client");
    write_room(&env.dir.join("room"), KEYFRAMES);
    // What layoutd and the replay publish, read here as `layoutctl echo` does.
    let ipc = Ipc::open_with(&env.root, &IpcOptions::new("viz-test-reader")).expect("ipc");
    let scans = ipc.scan_subscriber().expect("scan subscriber");
    let poses = ipc.pose_subscriber().expect("pose subscriber");
    let frames = ipc.frame_subscriber().expect("frame subscriber");
    let _layoutd = env.layoutd();
    let mut viz = env
        .viz(&[])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn layoutd-viz");
    let viz_err = lines(viz.stderr.take().expect("stderr"), "viz");
    let mut viz = Proc {
        child: viz,
        name: "layoutd-viz",
    };
    let ready = wait_line(&viz_err, "ready ws://", LIMIT);
    let url = ready
        .split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .expect("the URL")
        .to_string();
    assert!(url.starts_with("ws://127.0.0.1:"), "loopback: {url}");
    assert!(!url.ends_with(":0"), "the port picked is logged: {url}");

    let summary = env.dir.join("summary.json");
    let mut client = Command::new(&python)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/ws_client.py"))
        .arg(&url)
        .arg("--out")
        .arg(&summary)
        .arg("--deadline")
        .arg(LIMIT.as_secs().to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn the python client");
    let client_out = lines(client.stdout.take().expect("stdout"), "client");
    let _client_err = lines(client.stderr.take().expect("stderr"), "client stderr");
    let mut client = Proc {
        child: client,
        name: "python client",
    };
    wait_line(&client_out, "ready", LIMIT);

    // The client listens: play the keyframes, and read what is published
    // until the client has written its summary.
    let mut replay = env.replay();
    let mut published = Published::default();
    let t0 = Instant::now();
    loop {
        // Waits on the scan service's announcements (not a sleep).
        while let Some(s) = scans
            .receive_timeout(Duration::from_millis(20))
            .expect("scan")
        {
            let n = (s.user_header().sample_count as usize).min(s.payload().len());
            published.scans.push(scan_points(&s.payload()[..n]));
        }
        while let Some(p) = poses.receive().expect("pose") {
            published
                .poses
                .insert(p.payload().keyframe_id, *p.payload());
        }
        while let Some(fr) = frames.receive().expect("frame") {
            let h = fr.user_header();
            published.frame_size = Some((h.width, h.height));
        }
        if client_out
            .try_recv()
            .is_ok_and(|l| l.contains("summary written"))
        {
            break;
        }
        assert!(
            t0.elapsed() < LIMIT,
            "the client wrote no summary in {LIMIT:?}"
        );
    }
    assert!(client.wait_exit(LIMIT).success(), "the client failed");
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).expect("json");
    // The SDK's server speaks the protocol as `foxglove.sdk.v1`; offered
    // the older name alone, it refuses (clients must offer the new name).
    assert_eq!(s["subprotocol"], "foxglove.sdk.v1");
    assert_eq!(s["legacy_only"], "refused: HTTP 400");
    assert_eq!(s["server_info"]["name"], "layoutd-viz");
    assert_eq!(s["server_info"]["metadata"]["root"], env.root.as_str());

    // Every channel, with its schema.
    let channels: BTreeMap<String, (String, String)> = s["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .map(|c| {
            (
                c["topic"].as_str().expect("topic").to_string(),
                (
                    c["schemaName"].as_str().expect("schema").to_string(),
                    c["encoding"].as_str().expect("encoding").to_string(),
                ),
            )
        })
        .collect();
    let expected = [
        ("/alignment/status", "layoutd.AlignmentStatus", "json"),
        ("/calibration/check", "foxglove.CompressedImage", "protobuf"),
        (
            "/camera/calibration",
            "foxglove.CameraCalibration",
            "protobuf",
        ),
        (
            "/camera/image/compressed",
            "foxglove.CompressedImage",
            "protobuf",
        ),
        ("/camera/labels", "foxglove.RawImage", "protobuf"),
        ("/layout/scene", "foxglove.SceneUpdate", "protobuf"),
        ("/lidar/points", "foxglove.PointCloud", "protobuf"),
        ("/tf", "foxglove.FrameTransforms", "protobuf"),
    ];
    let want: BTreeMap<String, (String, String)> = expected
        .iter()
        .map(|(t, n, e)| (t.to_string(), (n.to_string(), e.to_string())))
        .collect();
    assert_eq!(channels, want);
    assert_eq!(
        s["complete"], true,
        "the client did not get everything: {}",
        s["counts"]
    );

    // The point clouds are published scans, point for point.
    for scan in s["scans"].as_array().expect("scans") {
        assert_eq!(scan["frame_id"], "lidar");
        assert_eq!(scan["point_stride"], 20);
        assert_eq!(
            scan["fields"],
            serde_json::json!(["x", "y", "z", "intensity", "range"])
        );
        let pts: Vec<[f32; 2]> = scan["points"]
            .as_array()
            .expect("points")
            .iter()
            .map(|p| [f(&p[0]) as f32, f(&p[1]) as f32])
            .collect();
        assert!(pts.len() > 100, "a revolution has {} points", pts.len());
        assert!(
            published.scans.contains(&pts),
            "a decoded scan of {} points is none of the {} published",
            pts.len(),
            published.scans.len()
        );
    }

    // The transforms are published poses; lidar -> camera exactly while valid.
    let mut matched = 0;
    let mut with_camera = 0;
    for tf in s["tfs"].as_array().expect("tfs") {
        let ts = tf["transforms"].as_array().expect("transforms");
        let lidar = &ts[0];
        assert_eq!(lidar["parent"], "map");
        assert_eq!(lidar["child"], "lidar");
        let stamp = lidar["timestamp_ns"].as_u64().expect("stamp");
        let Some(p) = published
            .poses
            .values()
            .find(|p| p.stamp_ns.saturating_add_signed(p.mono_to_unix_ns) == stamp)
        else {
            panic!("a transform at {stamp} matches no published pose");
        };
        let t = &lidar["translation"];
        assert_eq!(
            (f(&t[0]), f(&t[1]), f(&t[2])),
            (p.lidar_pose[0], p.lidar_pose[1], 0.0)
        );
        let q = &lidar["rotation"];
        let theta = 2.0 * f(&q[2]).atan2(f(&q[3]));
        let d = (theta - p.lidar_pose[2]).rem_euclid(std::f64::consts::TAU);
        assert!(
            d < 1e-9 || std::f64::consts::TAU - d < 1e-9,
            "theta {theta} vs {}",
            p.lidar_pose[2]
        );
        assert_eq!(ts.len(), if p.camera_valid != 0 { 2 } else { 1 });
        if ts.len() == 2 {
            assert_eq!(ts[1]["parent"], "lidar");
            assert_eq!(ts[1]["child"], "camera");
            // The camera sits above the floor, near the LiDAR.
            let c = &ts[1]["translation"];
            assert!(
                f(&c[2]).abs() < 3.0 && f(&c[0]).hypot(f(&c[1])) < 3.0,
                "{c}"
            );
            with_camera += 1;
        }
        matched += 1;
    }
    assert!(
        matched >= 5 && with_camera >= 1,
        "{matched} poses, {with_camera} with the camera"
    );

    // The images: JPEGs of the configured width at the frames' aspect.
    let (fw, fh) = published.frame_size.expect("frames were published");
    let size = (
        IMAGE_WIDTH,
        (u64::from(fh) * u64::from(IMAGE_WIDTH) / u64::from(fw)) as u32,
    );
    for (what, list) in [("image", &s["images"]), ("calibration check", &s["checks"])] {
        let list = list.as_array().expect("images");
        assert!(!list.is_empty(), "no {what}");
        for img in list {
            assert_eq!(img["format"], "jpeg", "{what}");
            assert_eq!(img["frame_id"], "camera", "{what}");
            let got = (
                img["width"].as_u64().expect("w") as u32,
                img["height"].as_u64().expect("h") as u32,
            );
            assert_eq!(got, size, "{what} decodes to {got:?}");
        }
    }
    assert_eq!(
        s["checks"][0]["mode"], "RGB",
        "the check is drawn in colour"
    );
    assert_eq!(s["images"][0]["mode"], "L", "the frames are gray");
    let status = s["status"].as_array().expect("status");
    assert!(!status.is_empty() && status.iter().all(|st| st["state"].is_string()));

    // SIGTERM ends the viewer cleanly.
    viz.term();
    assert!(
        viz.wait_exit(LIMIT).success(),
        "layoutd-viz failed on SIGTERM"
    );
    wait_line(&viz_err, "exiting: received=", LIMIT);
    assert!(replay.wait_exit(LIMIT).success(), "the replay failed");
}

fn a_bad_bind_is_refused_with_its_key() {
    let env = Env::new("badbind");
    let out = env
        .viz(&["--bind", "localhost:8765"])
        .output()
        .expect("run layoutd-viz");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("viz.bind = \"localhost:8765\": must be an IP address without a port"),
        "{err}"
    );
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if let Some(code) = child_main(&args) {
        return code;
    }
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, fn()); 2] = [
        (
            "a_foxglove_client_decodes_scans_transforms_and_images",
            a_foxglove_client_decodes_scans_transforms_and_images,
        ),
        (
            "a_bad_bind_is_refused_with_its_key",
            a_bad_bind_is_refused_with_its_key,
        ),
    ];
    let mut failed = 0;
    let mut ran = 0;
    for (name, f) in tests {
        if filter.as_deref().is_some_and(|flt| !name.contains(flt)) {
            continue;
        }
        ran += 1;
        let t0 = Instant::now();
        let ok = std::panic::catch_unwind(f).is_ok();
        println!(
            "test {name} ... {} ({:.1} s)",
            if ok { "ok" } else { "FAILED" },
            t0.elapsed().as_secs_f64()
        );
        failed += usize::from(!ok);
    }
    println!("test result: {} passed; {failed} failed", ran - failed);
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
