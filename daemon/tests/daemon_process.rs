//! layoutd as a real process, fed by a real sensor process.
//!
//! This test binary has its own `main` (`harness = false`) so that it can
//! also be the sensor publisher: `daemon_process --feeder ROOT START_NS SPEED`
//! streams the simulator's room (scans and 480x270 gray frames) over
//! iceoryx2 like the drivers do, and the tests start it as a child process
//! that can be SIGKILLed. Every test uses its own service root and state
//! directory. Nothing synchronises by sleeping: the tests wait for messages,
//! log lines or process exits, each with a deadline.

use std::fs;
use std::path::PathBuf;
use std::process::{Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

mod support;

use support::{DaemonConfig, Env, Proc};

use layoutd_ipc::transport::{FrameGeometry, Ipc, IpcOptions};
use layoutd_ipc::{
    AlignedPose, AlignmentStatus, ControlCommand, FrameHeader, LidarSample, ScanHeader, ScanMode,
    CONTROL_OK, FOURCC_GREY, SAMPLE_FLAG_NO_RETURN, SCHEMA_VERSION, STALE_LIDAR,
};
use layoutd_sim::scenario::IntrinsicsSpec;
use layoutd_sim::{Scenario, Simulator};

/// Sensor stamps are `BASE_NS + simulated time`.
const BASE_NS: u64 = 1_000_000_000_000;
/// Frame size of the feeder (the paper's camera at a quarter size).
const W: u32 = 480;
const H: u32 = 270;
/// Simulated time runs this much faster than real time.
const SPEED: f64 = 3.0;
/// The daemon's stale-sensor timeout in these tests.
const STALE_S: f64 = 0.5;

// ------------------------------------------------------------------ feeder

fn feeder(args: &[String]) -> ExitCode {
    let (Some(root), Some(start), Some(speed)) = (args.first(), args.get(1), args.get(2)) else {
        eprintln!("usage: --feeder ROOT START_NS SPEED");
        return ExitCode::from(2);
    };
    let start_ns: u64 = start.parse().expect("START_NS is an integer");
    let speed: f64 = speed.parse().expect("SPEED is a number");
    let mut scenario = Scenario::builtin("room").expect("builtin room");
    let k = layoutd_fusion::camera::Intrinsics::paper_dataset().scaled(W, H);
    scenario.spec.camera.intrinsics = Some(IntrinsicsSpec {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        skew: k.skew,
        width: W,
        height: H,
    });
    scenario.spec.camera.supersample = 1;
    let sim = Simulator::new(scenario).expect("simulator");
    let ipc = Ipc::open_with(root, &IpcOptions::new("test-feeder")).expect("ipc");
    let scans = ipc.scan_publisher().expect("scan publisher");
    let frames = ipc
        .frame_publisher(FrameGeometry {
            width: W,
            height: H,
            bytes_per_pixel: 1,
        })
        .expect("frame publisher");
    let rev = sim.revolution_ns();
    let end = sim.duration_ns();
    let t0 = Instant::now();
    for k in 0u64.. {
        // The robot stands still at the end of its path.
        let t = (start_ns + k * rev).min(end);
        let scan = sim.scan_at(t);
        let mid = scan.start_ns / 2 + scan.end_ns / 2;
        let frame = sim.frame_at(mid);
        let fh = FrameHeader {
            schema_version: SCHEMA_VERSION,
            sequence: k,
            stamp_ns: BASE_NS + mid,
            width: W,
            height: H,
            stride: W,
            fourcc: FOURCC_GREY,
            payload_len: u64::from(W * H),
            ..Default::default()
        };
        frames.publish_copy(&fh, &frame.pixels).expect("frame sent");
        let n = scan.samples.len();
        let mut loan = scans.loan(n).expect("scan loan");
        *loan.header_mut() = ScanHeader {
            schema_version: SCHEMA_VERSION,
            sequence: k,
            stamp_start_ns: BASE_NS + scan.start_ns,
            stamp_end_ns: BASE_NS + scan.end_ns,
            sample_count: n as u32,
            scan_mode: ScanMode::Replay as u32,
            ..Default::default()
        };
        loan.write_from_fn(|i| {
            let s = &scan.samples[i];
            LidarSample {
                angle_rad: s.angle as f32,
                range_m: s.range as f32,
                offset_ns: s.t_ns.saturating_sub(scan.start_ns) as u32,
                quality: s.quality,
                flags: if s.range > 0.0 {
                    0
                } else {
                    SAMPLE_FLAG_NO_RETURN
                },
                _reserved: 0,
            }
        })
        .send()
        .expect("scan sent");
        // Pace the stream like a sensor (this is the producer's rate, not a
        // synchronisation).
        let due = t0 + Duration::from_secs_f64((k + 1) as f64 * rev as f64 * 1e-9 / speed);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
    }
    ExitCode::SUCCESS
}

// ------------------------------------------------------------------ helpers

/// This binary's environment (see `support::Env`): no lockstep (the
/// feeder paces itself), the stale-sensor timeout of the tests below.
fn test_env(name: &str) -> Env {
    let env = Env::new("dp", name);
    write_config(&env, STALE_S);
    env
}

fn write_config(env: &Env, stale_s: f64) {
    // The intrinsics stay the paper's 1920x1080 camera: the daemon scales
    // them to the 480x270 frames it receives.
    env.write_config(&DaemonConfig {
        stale_sensor_timeout_s: stale_s,
        keyframe_distance_m: 0.15,
        // These tests check that every keyframe's layout is published; on a
        // stalled machine a backlog would skip some (docs/design.md §2.3).
        yield_on_backlog: false,
        ..DaemonConfig::default()
    });
}

/// Starts the `n`-th layoutd with `env` set in its environment.
fn layoutd_with(env: &Env, n: u32, vars: &[(&str, &str)]) -> Proc {
    let log = fs::File::create(env.log_path(n)).expect("log file");
    // Through `sh -c 'exec'` so WATCHDOG_PID can name the daemon's own pid
    // (systemd sets it; sd-notify ignores WATCHDOG_USEC without it).
    let mut cmd = Command::new("/bin/sh");
    cmd.arg("-c")
        .arg(if vars.iter().any(|(k, _)| *k == "WATCHDOG_USEC") {
            "WATCHDOG_PID=$$ exec \"$0\" \"$@\""
        } else {
            "exec \"$0\" \"$@\""
        })
        .arg(env!("CARGO_BIN_EXE_layoutd"))
        .arg("--config")
        .arg(env.config_path())
        .env_remove("RUST_LOG")
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .env_remove("WATCHDOG_PID");
    for (k, v) in vars {
        cmd.env(k, v);
    }
    let child = cmd
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("spawn layoutd");
    Proc {
        child,
        name: "layoutd",
    }
}

/// Starts the feeder process (this binary, `--feeder`).
fn spawn_feeder(env: &Env, start_ns: u64) -> Proc {
    let child = Command::new(std::env::current_exe().expect("test exe"))
        .args([
            "--feeder",
            &env.root,
            &start_ns.to_string(),
            &SPEED.to_string(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn feeder");
    Proc {
        child,
        name: "feeder",
    }
}

/// Receives from `sub` until `pred` holds or the deadline passes.
macro_rules! wait_for {
    ($sub:expr, $limit:expr, |$m:ident| $pred:expr) => {{
        let limit: Duration = $limit;
        let t0 = Instant::now();
        loop {
            let left = limit.saturating_sub(t0.elapsed());
            assert!(!left.is_zero(), "no matching message within {limit:?}");
            if let Some(sample) = $sub.receive_timeout(left).expect("receive") {
                let $m = *sample.payload();
                if $pred {
                    break ($m, t0.elapsed());
                }
            }
        }
    }};
}

// ------------------------------------------------------------------ tests

/// Keyframes flow end to end; control round trips; SIGTERM saves the state
/// within 2 s; a restart restores it.
fn pipeline_control_shutdown_restart() {
    let env = test_env("pipeline");
    let ipc = env.ipc();
    let poses = ipc.pose_subscriber().expect("pose sub");
    let layouts = ipc.layout_subscriber().expect("layout sub");
    let statuses = ipc.alignment_subscriber().expect("status sub");
    let mut daemon = env.layoutd(1);
    let _feeder = spawn_feeder(&env, 0);

    // Count keyframes: every pose has its layout and its status.
    let mut pose_ids = Vec::new();
    let t0 = Instant::now();
    while pose_ids.len() < 6 {
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "only {} keyframes:\n{}",
            pose_ids.len(),
            env.log(1)
        );
        if let Some(p) = poses
            .receive_timeout(Duration::from_millis(200))
            .expect("recv")
        {
            let p: AlignedPose = *p.payload();
            assert_eq!(p.schema_version, SCHEMA_VERSION);
            assert!(p.stamp_ns >= BASE_NS, "stamps are the sensors'");
            pose_ids.push(p.keyframe_id);
        }
    }
    // The status follows the pose and the layout of each keyframe.
    let last_id = *pose_ids.last().expect("poses");
    let mut status_ids = Vec::new();
    let t1 = Instant::now();
    while status_ids.last().is_none_or(|id| id < &last_id) {
        assert!(
            t1.elapsed() < Duration::from_secs(5),
            "statuses {status_ids:?}, poses {pose_ids:?}"
        );
        if let Some(s) = statuses
            .receive_timeout(Duration::from_millis(200))
            .expect("recv")
        {
            status_ids.push(s.payload().keyframe_id);
        }
    }
    let mut layout_ids = Vec::new();
    while let Some(l) = layouts.receive().expect("recv") {
        layout_ids.push(l.payload().keyframe_id);
    }
    for w in pose_ids.windows(2) {
        assert!(w[1] > w[0], "keyframe ids increase: {pose_ids:?}");
    }
    // Queues keep the newest: the layout's 2, the status' 8, the pose's 16.
    assert!(!layout_ids.is_empty(), "layouts published");
    for id in &layout_ids {
        assert!(
            pose_ids.contains(id) || *id > last_id,
            "layout {id} has a pose: {pose_ids:?}"
        );
    }
    assert!(
        layout_ids.contains(&last_id),
        "layout of the last keyframe: {layout_ids:?}"
    );
    for id in pose_ids.iter().rev().take(4) {
        assert!(
            status_ids.contains(id),
            "a status per keyframe: poses {pose_ids:?}, statuses {status_ids:?}"
        );
    }

    // Control round trips.
    let control = ipc.control_client().expect("control client");
    let r = control
        .request(ControlCommand::Status, Duration::from_secs(2))
        .expect("status");
    assert_eq!(r.result, CONTROL_OK);
    assert!(r.message().contains("state "), "{}", r.message());
    assert!(r.status.keyframe_id >= *pose_ids.last().expect("poses"));
    let r = control
        .request(ControlCommand::SaveState, Duration::from_secs(2))
        .expect("save");
    assert_eq!(r.result, CONTROL_OK, "{}", r.message());
    let saved: serde_json::Value =
        serde_json::from_slice(&fs::read(env.state_path()).expect("state.json written"))
            .expect("json");
    assert_eq!(saved["format"], "layoutd-state");
    let r = control
        .request(ControlCommand::Realign, Duration::from_secs(2))
        .expect("realign");
    assert_eq!(r.result, CONTROL_OK, "{}", r.message());
    assert!(r.message().contains("re-alignment"), "{}", r.message());
    env.wait_log(1, "re-alignment requested", Duration::from_secs(2));

    // SIGTERM: a clean exit within 2 s, the state saved.
    fs::remove_file(env.state_path()).expect("remove state");
    daemon.signal(libc::SIGTERM);
    let (status, took) = daemon.wait_exit_timed(Duration::from_secs(2));
    assert!(status.success(), "exit {status:?}:\n{}", env.log(1));
    assert!(took < Duration::from_secs(2), "took {took:?}");
    let saved: serde_json::Value = serde_json::from_slice(
        &fs::read(env.state_path()).expect("state.json written at shutdown"),
    )
    .expect("json");
    assert_eq!(saved["format"], "layoutd-state");
    let walls = saved["state"]["walls"].as_array().map_or(0, Vec::len);
    assert!(env.log(1).contains("state saved (shutdown)"));

    // A restart restores it as a prior.
    let mut daemon = env.layoutd(2);
    env.wait_log(
        2,
        "restored saved state as a prior",
        Duration::from_secs(10),
    );
    assert!(
        env.log(2).contains(&format!("walls={walls}")),
        "{}",
        env.log(2)
    );
    let (s, _) = wait_for!(statuses, Duration::from_secs(10), |m| m.keyframe_id < 3);
    let _: AlignmentStatus = s;
    daemon.signal(libc::SIGTERM);
    let (status, _) = daemon.wait_exit_timed(Duration::from_secs(2));
    assert!(status.success());
}

/// SIGKILL of the sensor process: the daemon stays up, reports the LiDAR
/// stale within about a second of the timeout, and resumes with a new one.
fn stale_sensor_and_resume() {
    let env = test_env("stale");
    let ipc = env.ipc();
    let poses = ipc.pose_subscriber().expect("pose sub");
    let statuses = ipc.alignment_subscriber().expect("status sub");
    let mut daemon = env.layoutd(1);
    let mut feeder = spawn_feeder(&env, 0);
    // Flowing: a keyframe and a status without stale bits.
    let (p, _) = wait_for!(poses, Duration::from_secs(40), |m| m.keyframe_id >= 2);
    wait_for!(statuses, Duration::from_secs(5), |m| m.stale_sensors == 0
        && m.keyframe_id >= 1);

    feeder.signal(libc::SIGKILL);
    let _ = feeder.wait_exit_timed(Duration::from_secs(2));
    let (s, after) = wait_for!(statuses, Duration::from_secs(5), |m| m.stale_sensors
        & STALE_LIDAR
        != 0);
    assert!(
        after <= Duration::from_secs_f64(STALE_S + 1.0),
        "stale reported after {after:?} (timeout {STALE_S} s)"
    );
    assert_eq!(s.state, layoutd_ipc::AlignmentState::Lost as u32);
    assert!(
        daemon.alive(),
        "layoutd survives its sensor:\n{}",
        env.log(1)
    );
    env.wait_log(1, "LiDAR stale", Duration::from_secs(2));

    // A new sensor process takes over; the stale bits clear and keyframes go on.
    let mut last = p;
    while let Some(m) = poses.receive().expect("recv") {
        last = *m.payload();
    }
    let _feeder2 = spawn_feeder(&env, last.stamp_ns - BASE_NS);
    wait_for!(statuses, Duration::from_secs(20), |m| m.stale_sensors == 0);
    wait_for!(poses, Duration::from_secs(20), |m| m.keyframe_id
        > last.keyframe_id);
    env.wait_log(1, "LiDAR data resumed", Duration::from_secs(2));
    assert!(daemon.alive());
    daemon.signal(libc::SIGTERM);
    let (status, _) = daemon.wait_exit_timed(Duration::from_secs(2));
    assert!(status.success());
}

/// A corrupt state file is set aside (renamed, content kept); SIGHUP with a
/// bad file is refused and a good one applied.
fn corrupt_state_and_reload() {
    let env = test_env("corrupt");
    let garbage = b"{\"format\": \"layoutd-state\", \"version\": 1, \"sta";
    fs::write(env.state_path(), garbage).expect("write");
    let ipc = env.ipc();
    let statuses = ipc.alignment_subscriber().expect("status sub");
    let mut daemon = env.layoutd(1);
    // Up: its first status arrives (history 1 or live).
    wait_for!(statuses, Duration::from_secs(10), |m| m.schema_version
        == SCHEMA_VERSION);
    env.wait_log(1, "set aside as", Duration::from_secs(2));
    let aside: Vec<PathBuf> = fs::read_dir(env.state_path().parent().expect("dir"))
        .expect("dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().contains("state.json.rejected-"))
        .collect();
    assert_eq!(aside.len(), 1, "{aside:?}");
    assert_eq!(fs::read(&aside[0]).expect("kept"), garbage, "content kept");
    assert!(!env.state_path().exists());

    // SIGHUP with a bad value: refused, the daemon stays.
    fs::write(
        env.config_path(),
        format!("[ipc]\nroot = \"{}\"\n[daemon]\nstate_dir = \"state\"\nstale_sensor_timeout_s = 1000.0\n", env.root),
    )
    .expect("config");
    daemon.signal(libc::SIGHUP);
    env.wait_log(1, "config reload refused", Duration::from_secs(5));
    assert!(
        env.log(1).contains("stale_sensor_timeout_s"),
        "{}",
        env.log(1)
    );
    assert!(daemon.alive());
    // A good one: the live key is applied, a restart-only one warned about.
    fs::write(
        env.config_path(),
        format!(
            "[ipc]\nroot = \"{}\"\n[daemon]\nstate_dir = \"state\"\nstale_sensor_timeout_s = 0.7\n[daemon.queues]\nkeyframes = 9\n[daemon.alignment]\nransac_iterations = 40\n",
            env.root
        ),
    )
    .expect("config");
    daemon.signal(libc::SIGHUP);
    env.wait_log(1, "config reloaded", Duration::from_secs(5));
    let log = env.log(1);
    assert!(
        log.contains("daemon.queues.keyframes")
            && log.contains("not applied until layoutd restarts"),
        "{log}"
    );
    // The alignment's tuning reaches the running engine.
    env.wait_log(1, "alignment tuning reloaded", Duration::from_secs(5));
    assert!(
        env.log(1).contains("ransac_iterations=40"),
        "{}",
        env.log(1)
    );
    // An empty file (truncated, half-written): refused with a clear line,
    // the running config kept (no second "config reloaded", no reset).
    fs::write(env.config_path(), "\n# nothing here\n").expect("config");
    daemon.signal(libc::SIGHUP);
    env.wait_log(1, "the file is empty", Duration::from_secs(5));
    let log = env.log(1);
    assert_eq!(log.matches("config reloaded").count(), 1, "{log}");
    assert!(daemon.alive());
    // Log files carry no colour codes when stderr is not a terminal.
    assert!(!log.contains('\x1b'), "ANSI codes in a log file: {log:?}");
    daemon.signal(libc::SIGINT);
    let (status, _) = daemon.wait_exit_timed(Duration::from_secs(2));
    assert!(status.success());
    assert!(
        env.state_path().exists(),
        "a fresh state written at shutdown"
    );
}

/// One daemon per root: a second `layoutd` on the same
/// root and state directory refuses to start and names the first's pid; the
/// lock dies with its holder, so a SIGKILLed daemon is restarted at once.
fn one_daemon_per_root() {
    let env = test_env("single");
    let mut first = env.layoutd(1);
    env.wait_log(1, "layoutd ready", Duration::from_secs(10));
    let mut second = env.layoutd(2);
    let status = second.wait_exit(Duration::from_secs(10));
    assert_eq!(status.code(), Some(1), "{}", env.log(2));
    let log = env.log(2);
    assert!(
        log.contains("refusing to start")
            && log.contains(&format!("already taken by pid {}", first.pid())),
        "{log}"
    );
    assert!(!log.contains("layoutd ready"), "{log}");
    assert!(first.alive());
    // The first's state file is its own: the refused one wrote nothing.
    first.signal(libc::SIGKILL);
    first.wait_exit(Duration::from_secs(5));
    let mut third = env.layoutd(3);
    env.wait_log(3, "layoutd ready", Duration::from_secs(10));
    assert!(third.alive());
    third.signal(libc::SIGINT);
    let (status, _) = third.wait_exit_timed(Duration::from_secs(5));
    assert!(status.success());
}

/// `layoutctl status` into a pipe whose reader is gone (`layoutctl status |
/// true`) ends quietly: killed by SIGPIPE like `echo`, no panic, nothing on
/// stderr (it used to panic: "failed printing to stdout: Broken pipe", rc 101).
fn layoutctl_closed_pipe() {
    use std::os::fd::{FromRawFd, OwnedFd};
    use std::os::unix::process::ExitStatusExt;
    let env = test_env("pipe");
    let mut daemon = env.layoutd(1);
    env.wait_log(1, "layoutd ready", Duration::from_secs(10));
    for args in [&["status"][..], &["status", "--json"], &["services"]] {
        let mut fds = [0i32; 2];
        // SAFETY: pipe(2) into a two-element array.
        assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
        // SAFETY: both descriptors are fresh and owned here.
        let (read_end, write_end) =
            unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
        drop(read_end); // the reader is gone before layoutctl writes
        let out = Command::new(std::env::current_exe().expect("test exe"))
            .arg("--layoutctl")
            .args(["--root", &env.root])
            .args(args)
            .stdout(Stdio::from(write_end))
            .stderr(Stdio::piped())
            .output()
            .expect("layoutctl");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            out.status.signal(),
            Some(libc::SIGPIPE),
            "layoutctl {args:?}: {:?} {stderr}",
            out.status
        );
        assert!(stderr.is_empty(), "layoutctl {args:?}: {stderr}");
    }
    daemon.signal(libc::SIGINT);
    daemon.wait_exit(Duration::from_secs(5));
}

/// systemd's side of `Type=notify` with a watchdog: READY=1 once the
/// services are up, WATCHDOG=1 at about half of WATCHDOG_USEC, STOPPING=1
/// on SIGTERM.
fn notify_ready_watchdog_stopping() {
    use std::os::unix::net::UnixDatagram;
    let env = test_env("notify");
    let sock_path = env.dir.join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).expect("bind notify socket");
    let mut daemon = layoutd_with(
        &env,
        1,
        &[
            ("NOTIFY_SOCKET", sock_path.to_str().expect("utf-8 path")),
            ("WATCHDOG_USEC", "400000"),
        ],
    );
    let mut buf = [0u8; 4096];
    let mut recv = |limit: Duration| -> String {
        sock.set_read_timeout(Some(limit)).expect("timeout");
        let n = sock.recv(&mut buf).expect("a notification in time");
        String::from_utf8_lossy(&buf[..n]).into_owned()
    };
    let first = recv(Duration::from_secs(10));
    assert!(first.lines().any(|l| l == "READY=1"), "{first:?}");
    // The services are up once READY=1 is sent: control answers at once.
    let ipc = env.ipc();
    let control = ipc.control_client().expect("control client");
    let r = control
        .request(ControlCommand::Status, Duration::from_secs(2))
        .expect("status");
    assert_eq!(r.result, CONTROL_OK);
    // layoutctl status / realign use the same service.
    for (cmd, needle) in [
        ("status", "\"ok\":true"),
        ("realign", "re-alignment started"),
    ] {
        let out = Command::new(std::env::current_exe().expect("test exe"))
            .args(["--layoutctl", "--root", &env.root, cmd, "--json"])
            .output()
            .expect("layoutctl");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "layoutctl {cmd}: {text} {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            text.contains(needle) && text.contains("\"topic\":\"alignment\""),
            "{text}"
        );
    }
    // Pings at half the interval (200 ms): three arrive well within 2 s.
    let t0 = Instant::now();
    let mut pings = 0;
    while pings < 3 {
        let m = recv(Duration::from_secs(2));
        pings += usize::from(m.lines().any(|l| l == "WATCHDOG=1"));
    }
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    daemon.signal(libc::SIGTERM);
    let mut stopping = false;
    while !stopping {
        stopping = recv(Duration::from_secs(2))
            .lines()
            .any(|l| l == "STOPPING=1");
    }
    let (status, _) = daemon.wait_exit_timed(Duration::from_secs(2));
    assert!(status.success());
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--feeder") {
        return feeder(&args[2..]);
    }
    // `layoutctl` (its own crate, so no CARGO_BIN_EXE here): this binary
    // runs its code as a process of its own.
    if args.get(1).map(String::as_str) == Some("--layoutctl") {
        return layoutctl::main_from(
            std::iter::once("layoutctl".to_string()).chain(args[2..].iter().cloned()),
        );
    }
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, fn()); 6] = [
        (
            "notify_ready_watchdog_stopping",
            notify_ready_watchdog_stopping,
        ),
        (
            "pipeline_control_shutdown_restart",
            pipeline_control_shutdown_restart,
        ),
        ("stale_sensor_and_resume", stale_sensor_and_resume),
        ("corrupt_state_and_reload", corrupt_state_and_reload),
        ("one_daemon_per_root", one_daemon_per_root),
        ("layoutctl_closed_pipe", layoutctl_closed_pipe),
    ];
    support::run_tests(&tests, filter.as_deref())
}
