//! The bridge's cost, with the real `layoutd-bridge` binary as a child
//! process: this bench publishes on iceoryx2 as layoutd and its LiDAR
//! driver do (the simulator's room: real scans of ~1,500 samples, keyframe
//! poses, the alignment status), and receives on the far side with a plain
//! Zenoh peer session on loopback TCP (the bridge connects to it).
//!
//! `cargo bench -p layoutd-bridge --bench bridge`
//!
//! - `pose_iceoryx2_to_zenoh` / `scan_iceoryx2_to_zenoh`: the added latency,
//!   from the iceoryx2 publish of a pose (scan) to its CDR sample arriving at
//!   the Zenoh subscriber, one in flight at a time, 10 ms apart; criterion's
//!   figures and the median and p99 (target: median <= 1 ms);
//! - then the bridge's CPU time under layoutd's traffic: [`TRAFFIC`] of
//!   10 Hz scans and 5 Hz keyframe poses each with its status, a fresh
//!   bridge with every default topic on (scan limit lifted to 10 Hz, the
//!   traffic's rate), a subscriber on everything: CPU seconds per minute
//!   of traffic from the child's `/proc/<pid>/stat` over the traffic alone,
//!   and from `getrusage(RUSAGE_CHILDREN)` over its whole life (start-up
//!   and shutdown included).
//!
//! `cargo bench -p layoutd-bridge --bench bridge -- attached`: the daemon's
//! scan-to-pose latency without and with the bridge attached, in the same
//! run, as daemon/benches/latency.rs `attached` measures it for the
//! recorder and the viewer: a real layoutd (this binary's `--layoutd`
//! mode, the daemon's code) at its unit's SCHED_FIFO 10 (`chrt`; needs
//! root; `LAYOUTD_BENCH_SCHED=none` leaves the default policy), this
//! thread publishing the simulator's 1920x1080 keyframes (frame, then
//! scan, 100 ms apart) at the LiDAR driver's SCHED_FIFO 11, and phases of
//! [`ATTACHED_PHASE_KEYFRAMES`] keyframes alternating without and with
//! `layoutd-bridge` (every default topic, a Zenoh subscriber on
//! everything), twice each; each phase's median / p99 / max.
//!
//! The bridge runs as its unit runs it: SCHED_OTHER (a `pre_exec` resets
//! whatever policy the bench thread has, FIFO 11 in `attached`) at nice 5
//! (`Nice=5` in systemd/layoutd-bridge.service), so it never preempts the
//! daemon.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use criterion::Criterion;
use layoutd_ipc::transport::{FrameGeometry, Ipc, IpcOptions};
use layoutd_ipc::{
    AlignedPose, AlignmentStatus, FrameHeader, LidarSample, ScanHeader, ScanMode, FOURCC_GREY,
    SAMPLE_FLAG_NO_RETURN, SCHEMA_VERSION,
};
use layoutd_sim::{Scenario, Simulator};
use zenoh::Wait;

/// How long the CPU measurement's traffic lasts.
const TRAFFIC: Duration = Duration::from_secs(30);
/// Scan period of the traffic (10 Hz, the RPLIDAR's).
const SCAN_PERIOD: Duration = Duration::from_millis(100);
/// Keyframe poses per scan in the traffic (5 Hz).
const SCANS_PER_KEYFRAME: u64 = 2;
/// Spacing of the latency probes.
const PROBE_SPACING: Duration = Duration::from_millis(10);
/// How long one probe waits for its sample.
const PROBE_LIMIT: Duration = Duration::from_secs(2);
/// The bridge's nice value (its unit's `Nice=`).
const UNIT_NICE: i32 = 5;
/// Keyframes per phase of `attached`.
const ATTACHED_PHASE_KEYFRAMES: usize = 150;
/// Keyframes of the simulator's room played forth and back in `attached`.
const ATTACHED_KEYFRAMES: usize = 24;
/// layoutd's real-time priority (systemd/layoutd.service).
const DAEMON_FIFO_PRIORITY: &str = "10";
/// The LiDAR driver's (systemd/layoutd-rplidar.service): the bench thread's.
const DRIVER_FIFO_PRIORITY: i32 = 11;
/// Wall-clock spacing of `attached`'s keyframes (1.5 m/s, 15 cm apart).
const KEYFRAME_INTERVAL: Duration = Duration::from_millis(100);
/// Monotonic spacing of `attached`'s keyframe stamps.
const STEP_NS: u64 = 200_000_000;

/// One received Zenoh sample: its key and payload, and when it arrived.
struct Got {
    key: String,
    payload: Vec<u8>,
    at: Instant,
}

/// The far side: a Zenoh peer listening on loopback, subscribed to `key`.
struct Far {
    _session: zenoh::Session,
    _sub: zenoh::pubsub::Subscriber<()>,
    rx: Receiver<Got>,
    port: u16,
}

impl Far {
    fn open(key: &str) -> Far {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("free port")
            .port();
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"peer\"").expect("mode");
        c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
            .expect("listen");
        c.insert_json5("scouting/multicast/enabled", "false")
            .expect("scouting");
        let session = zenoh::open(c).wait().expect("zenoh session");
        let (tx, rx) = mpsc::channel();
        let tx = Mutex::new(tx);
        let sub = session
            .declare_subscriber(key.to_string())
            .callback(move |s| {
                let got = Got {
                    at: Instant::now(),
                    key: s.key_expr().to_string(),
                    payload: s.payload().to_bytes().to_vec(),
                };
                let _ = tx.lock().map(|t| t.send(got));
            })
            .wait()
            .expect("subscriber");
        Far {
            _session: session,
            _sub: sub,
            rx,
            port,
        }
    }
}

/// The bridge child, stopped with SIGTERM and reaped when dropped.
struct BridgeChild {
    child: Child,
}

impl BridgeChild {
    fn start(config: &Path, root: &str, port: u16) -> BridgeChild {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_layoutd-bridge"));
        cmd.arg("--config")
            .arg(config)
            .args(["--root", root, "--robot", "benchbot"])
            .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
            .env("RUST_LOG", "warn")
            .env_remove("NOTIFY_SOCKET")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        // SAFETY: between fork and exec only async-signal-safe calls on the
        // child itself: its scheduling policy and nice value, as its unit
        // gives them (SCHED_OTHER, Nice=5), whatever the bench thread runs at.
        unsafe {
            cmd.pre_exec(|| {
                let param = libc::sched_param { sched_priority: 0 };
                if libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                libc::setpriority(libc::PRIO_PROCESS, 0, UNIT_NICE);
                Ok(())
            });
        }
        BridgeChild {
            child: cmd.spawn().expect("spawn layoutd-bridge"),
        }
    }

    /// User + system CPU time so far, from `/proc/<pid>/stat`.
    fn cpu(&self) -> Duration {
        let text =
            std::fs::read_to_string(format!("/proc/{}/stat", self.child.id())).expect("stat");
        // Fields after the command name (which is in parentheses).
        let rest = &text[text.rfind(')').expect("stat format") + 2..];
        let f: Vec<&str> = rest.split_whitespace().collect();
        let ticks: u64 =
            f[11].parse::<u64>().expect("utime") + f[12].parse::<u64>().expect("stime");
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
        Duration::from_secs_f64(ticks as f64 / hz)
    }

    /// Stops the bridge; its whole life's CPU time (getrusage of the child).
    fn stop(mut self) -> Duration {
        let before = children_cpu();
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let status = self.child.wait().expect("wait");
        assert!(status.success(), "layoutd-bridge exited with {status}");
        children_cpu().saturating_sub(before)
    }
}

impl Drop for BridgeChild {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// User + system CPU time of the children waited for so far.
fn children_cpu() -> Duration {
    // SAFETY: getrusage on this process' children; `u` is valid.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut u) };
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// A ROS header's stamp in a CDR sample, Unix ns.
fn header_stamp(b: &[u8]) -> Option<i64> {
    let sec = i32::from_le_bytes(b.get(4..8)?.try_into().ok()?);
    let nanosec = u32::from_le_bytes(b.get(8..12)?.try_into().ok()?);
    Some(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
}

/// Median and p99 of `l`, ms.
fn summary(l: &mut [Duration]) -> Option<(f64, f64, f64)> {
    if l.is_empty() {
        return None;
    }
    l.sort();
    let q = |p: f64| l[((l.len() - 1) as f64 * p).round() as usize].as_secs_f64() * 1e3;
    Some((q(0.5), q(0.99), q(1.0)))
}

/// The simulator's room: scans as the driver publishes them.
fn room_scans() -> Vec<Vec<LidarSample>> {
    let sim = Simulator::new(Scenario::builtin("room").expect("room")).expect("simulator");
    sim.keyframes()
        .iter()
        .take(24)
        .map(|kf| {
            let scan = sim.scan_at(kf.arrive_ns);
            scan.samples
                .iter()
                .map(|s| LidarSample {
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
                })
                .collect()
        })
        .collect()
}

/// A keyframe pose with a stamp of its own (`mono_to_unix_ns` 0: the ROS
/// stamp is the monotonic one, so a sample names its pose).
fn pose(n: u64) -> AlignedPose {
    let t = n as f64 * 0.01;
    AlignedPose {
        schema_version: SCHEMA_VERSION,
        keyframe_id: n,
        stamp_ns: 1_000_000_000 + n * 1_000_000,
        epoch: 1,
        lidar_pose: [t.cos(), t.sin(), t],
        lidar_covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-5],
        camera_position: [0.05, 0.0, 0.9],
        camera_orientation: [1.0, 0.0, 0.0, 0.0],
        camera_valid: 1,
        mono_to_unix_ns: 0,
        ..Default::default()
    }
}

fn status(n: u64) -> AlignmentStatus {
    AlignmentStatus {
        schema_version: SCHEMA_VERSION,
        keyframe_id: n,
        stamp_ns: 1_000_000_000 + n * 1_000_000,
        epoch: 1,
        has_hypothesis: 1,
        live_hypotheses: 1,
        d: 0.9,
        confidence: 0.9,
        support: 0.8,
        sigma3_rotation: 0.01,
        sigma3_position: 0.02,
        sigma3_height: 0.01,
        ..Default::default()
    }
}

fn scan_header(n: u64, samples: usize) -> ScanHeader {
    let start = 1_000_000_000 + n * 100_000_000;
    ScanHeader {
        schema_version: SCHEMA_VERSION,
        sequence: n,
        stamp_start_ns: start,
        stamp_end_ns: start + 100_000_000,
        sample_count: samples as u32,
        scan_mode: ScanMode::Replay as u32,
        ..Default::default()
    }
}

/// A folder with the bridge's config for `root` (`scan` limit as given).
fn write_config(dir: &Path, root: &str, scan_rate_hz: f64) -> PathBuf {
    std::fs::create_dir_all(dir).expect("bench dir");
    let path = dir.join("layoutd.toml");
    std::fs::write(
        &path,
        format!(
            "[ipc]\nroot = \"{root}\"\n\n[log]\nlevel = \"warn\"\n\n\
             [bridge.topics.scan]\nmax_rate_hz = {scan_rate_hz:.1}\n"
        ),
    )
    .expect("config");
    path
}

/// The daemon's code as a child process (`--layoutd CONFIG`), as
/// bridge/tests/e2e_bridge.rs runs it.
fn layoutd_main(path: &Path) -> ExitCode {
    let config = match layoutd_config::check_file(path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let log = layoutd::daemon::logging::init(config.log.level);
    let overrides = layoutd::daemon::Overrides::default();
    match layoutd::daemon::run(config, path, &overrides, &log) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("layoutd: {e}");
            ExitCode::FAILURE
        }
    }
}

/// One keyframe of `attached`: the scan and the frame.
struct Keyframe {
    samples: Vec<LidarSample>,
    pixels: Vec<u8>,
}

/// `attached`: the daemon's scan-to-pose latency without and with the bridge.
fn attached() -> ExitCode {
    let pid = std::process::id();
    let dir = std::env::temp_dir().join(format!("layoutd-bridge-bench-attached-{pid}"));
    let root = format!("layoutd-bridge-bench/attached-{pid}");
    std::fs::create_dir_all(dir.join("state")).expect("bench dir");
    let config = dir.join("layoutd.toml");
    std::fs::write(
        &config,
        format!(
            "[ipc]\nroot = \"{root}\"\n\n[log]\nlevel = \"warn\"\n\n\
             [daemon]\nstate_dir = \"state\"\nstale_sensor_timeout_s = 60.0\n\n\
             [daemon.keyframe]\ndistance_m = 0.05\nrotation_rad = 0.05\n"
        ),
    )
    .expect("config");
    let sim = Simulator::new(Scenario::builtin("room").expect("room")).expect("simulator");
    let k = sim.intrinsics();
    let (w, h) = (k.width, k.height);
    eprintln!("rendering {ATTACHED_KEYFRAMES} keyframes at {w}x{h} ...");
    let keyframes: Vec<Keyframe> = sim
        .keyframes()
        .iter()
        .take(ATTACHED_KEYFRAMES)
        .map(|kf| {
            let t = kf.arrive_ns;
            let scan = sim.scan_at(t);
            Keyframe {
                samples: scan
                    .samples
                    .iter()
                    .map(|s| LidarSample {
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
                    })
                    .collect(),
                pixels: sim.frame_at(t).pixels,
            }
        })
        .collect();
    let log = std::fs::File::create(dir.join("layoutd.log")).expect("log");
    let mut daemon = Command::new(std::env::current_exe().expect("bench exe"))
        .arg("--layoutd")
        .arg(&config)
        .env_remove("NOTIFY_SOCKET")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("spawn layoutd");
    // The far side first: its threads stay at the default policy.
    let far = Far::open("0/benchbot/**");
    let sched = std::env::var("LAYOUTD_BENCH_SCHED").unwrap_or_else(|_| "fifo".into());
    if sched != "none" {
        let ok = Command::new("chrt")
            .args(["--fifo", "--all-tasks", "--pid", DAEMON_FIFO_PRIORITY])
            .arg(daemon.id().to_string())
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "chrt --fifo {DAEMON_FIFO_PRIORITY} on layoutd failed (needs root)"
        );
        let param = libc::sched_param {
            sched_priority: DRIVER_FIFO_PRIORITY,
        };
        // SAFETY: this thread's own scheduling; `param` is valid.
        let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        assert_eq!(r, 0, "SCHED_FIFO for the bench thread (needs root)");
    }
    let ipc = Ipc::open_with(&root, &IpcOptions::new("bridge-bench-attached")).expect("ipc");
    let scans = ipc.scan_publisher().expect("scan publisher");
    let frames = ipc
        .frame_publisher(FrameGeometry {
            width: w,
            height: h,
            bytes_per_pixel: 1,
        })
        .expect("frame publisher");
    let poses = ipc.pose_subscriber().expect("pose subscriber");
    let mut step = 0u64;
    let mut index = 0usize;
    let mut forward = true;
    let mut last_publish: Option<Instant> = None;
    let mut one = || -> Option<Duration> {
        step += 1;
        let kf = &keyframes[index];
        if forward && index + 1 == keyframes.len() {
            forward = false;
        } else if !forward && index == 0 {
            forward = true;
        }
        index = if forward { index + 1 } else { index - 1 };
        let mid = 1_000_000_000_000 + step * STEP_NS;
        if let Some(last) = last_publish {
            let next = last + KEYFRAME_INTERVAL;
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            }
        }
        let fh = FrameHeader {
            schema_version: SCHEMA_VERSION,
            sequence: step,
            stamp_ns: mid,
            width: w,
            height: h,
            stride: w,
            fourcc: FOURCC_GREY,
            payload_len: u64::from(w * h),
            ..Default::default()
        };
        frames.publish_copy(&fh, &kf.pixels).expect("frame");
        let sh = ScanHeader {
            schema_version: SCHEMA_VERSION,
            sequence: step,
            stamp_start_ns: mid - STEP_NS / 4,
            stamp_end_ns: mid + STEP_NS / 4,
            sample_count: kf.samples.len() as u32,
            scan_mode: ScanMode::Replay as u32,
            ..Default::default()
        };
        let t0 = Instant::now();
        last_publish = Some(t0);
        scans.publish_copy(&sh, &kf.samples).expect("scan");
        let deadline = t0 + Duration::from_secs(3);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            if let Some(p) = poses.receive_timeout(left).expect("receive") {
                if p.payload().stamp_ns == mid {
                    return Some(t0.elapsed());
                }
            }
        }
    };
    // Warm up: the daemon's first keyframes, subscriptions connected.
    for _ in 0..6 {
        let _ = one();
    }
    println!(
        "attached bench: layoutd at {}, the bridge at SCHED_OTHER nice {UNIT_NICE}",
        if sched == "none" {
            "the default policy".to_string()
        } else {
            format!("SCHED_FIFO {DAEMON_FIFO_PRIORITY} (chrt)")
        }
    );
    for phase in 0..4 {
        let with = phase % 2 == 1;
        let bridge = with.then(|| {
            let b = BridgeChild::start(&config, &root, far.port);
            // Attached once its first sample (the status, the map) arrives.
            let _ = far.rx.recv_timeout(Duration::from_secs(30));
            b
        });
        let mut l = Vec::with_capacity(ATTACHED_PHASE_KEYFRAMES);
        let mut no_pose = 0;
        let mut delivered = 0usize;
        let cpu0 = bridge.as_ref().map(BridgeChild::cpu);
        let t_phase = Instant::now();
        for _ in 0..ATTACHED_PHASE_KEYFRAMES {
            match one() {
                Some(d) => l.push(d),
                None => no_pose += 1,
            }
            delivered += far.rx.try_iter().count();
        }
        let secs = t_phase.elapsed().as_secs_f64();
        let cpu = bridge
            .as_ref()
            .zip(cpu0)
            .map(|(b, c0)| b.cpu().saturating_sub(c0));
        if let Some(b) = bridge {
            let _ = b.stop();
        }
        let name = if with {
            "bridge attached"
        } else {
            "nothing attached"
        };
        let n = l.len();
        match summary(&mut l) {
            Some((med, p99, max)) => println!(
                "phase {}: {name:<16} median {med:.1} ms, p99 {p99:.1} ms, max {max:.1} ms \
                 over {n} keyframes, {no_pose} without a pose",
                phase + 1
            ),
            None => println!("phase {}: {name}: no poses", phase + 1),
        }
        if let Some(cpu) = cpu {
            println!(
                "  bridge: {delivered} samples delivered, {:.2} CPU s per minute",
                cpu.as_secs_f64() / secs * 60.0
            );
        }
    }
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(daemon.id() as i32, libc::SIGTERM) };
    let _ = daemon.wait();
    let _ = std::fs::remove_dir_all(&dir);
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--layoutd") {
        return layoutd_main(Path::new(&args[2]));
    }
    if args.iter().skip(1).any(|a| a == "attached") {
        return attached();
    }
    let pid = std::process::id();
    let dir = std::env::temp_dir().join(format!("layoutd-bridge-bench-{pid}"));
    let root = format!("layoutd-bridge-bench/{pid}");
    let scans = room_scans();
    let ipc = Ipc::open_with(&root, &IpcOptions::new("bridge-bench")).expect("ipc");
    let scan_pub = ipc.scan_publisher().expect("scan publisher");
    let pose_pub = ipc.pose_publisher().expect("pose publisher");
    let status_pub = ipc.alignment_publisher().expect("status publisher");

    // ------------------------------------------------------------ latency
    let far = Far::open("0/benchbot/**");
    // Every scan goes out (no rate limit): the probes are 10 ms apart.
    let config = write_config(&dir.join("latency"), &root, 0.0);
    let bridge = BridgeChild::start(&config, &root, far.port);
    // Connected when a pose gets through.
    let mut n = 0u64;
    let t0 = Instant::now();
    loop {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the bridge never delivered"
        );
        n += 1;
        pose_pub.publish(&pose(n)).expect("pose");
        if far.rx.recv_timeout(Duration::from_millis(200)).is_ok() {
            break;
        }
    }
    let drain = |rx: &Receiver<Got>| while rx.try_recv().is_ok() {};
    drain(&far.rx);

    let pose_lat = Mutex::new(Vec::new());
    let scan_lat = Mutex::new(Vec::new());
    let mut lost = 0u32;
    let probe_pose = |n: u64| -> Option<Duration> {
        std::thread::sleep(PROBE_SPACING);
        let p = pose(n);
        let t = Instant::now();
        pose_pub.publish(&p).expect("pose");
        let want = p.stamp_ns as i64;
        loop {
            let left = PROBE_LIMIT.saturating_sub(t.elapsed());
            match far.rx.recv_timeout(left) {
                Ok(g) if g.key.starts_with("0/benchbot/pose/") => {
                    if header_stamp(&g.payload) == Some(want) {
                        return Some(g.at - t);
                    }
                }
                Ok(_) => {} // odom, tf, tf_static of the same pose
                Err(_) => return None,
            }
        }
    };
    let mut c = Criterion::default()
        .sample_size(20)
        .measurement_time(Duration::from_secs(10))
        .warm_up_time(Duration::from_secs(2))
        .configure_from_args();
    c.bench_function("pose_iceoryx2_to_zenoh", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                n += 1;
                match probe_pose(n) {
                    Some(d) => {
                        total += d;
                        pose_lat.lock().expect("lock").push(d);
                    }
                    None => lost += 1,
                }
            }
            total
        })
    });
    drain(&far.rx);
    let mut s = 0u64;
    let probe_scan = |s: u64| -> Option<Duration> {
        std::thread::sleep(PROBE_SPACING);
        let samples = &scans[s as usize % scans.len()];
        let t = Instant::now();
        scan_pub
            .publish_copy(&scan_header(s, samples.len()), samples)
            .expect("scan");
        loop {
            let left = PROBE_LIMIT.saturating_sub(t.elapsed());
            match far.rx.recv_timeout(left) {
                // One scan in flight: the next scan sample is this one.
                Ok(g) if g.key.starts_with("0/benchbot/scan/") => return Some(g.at - t),
                Ok(_) => {}
                Err(_) => return None,
            }
        }
    };
    c.bench_function("scan_iceoryx2_to_zenoh", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                s += 1;
                match probe_scan(s) {
                    Some(d) => {
                        total += d;
                        scan_lat.lock().expect("lock").push(d);
                    }
                    None => lost += 1,
                }
            }
            total
        })
    });
    c.final_summary();
    let _ = bridge.stop();
    for (what, l) in [("pose", pose_lat), ("scan", scan_lat)] {
        let mut l = l.into_inner().expect("lock");
        if let Some((med, p99, max)) = summary(&mut l) {
            println!(
                "{what}: iceoryx2 publish -> Zenoh subscriber over {} samples: median {:.3} ms, \
                 p99 {:.3} ms, max {:.3} ms",
                l.len(),
                med,
                p99,
                max
            );
        }
    }
    println!("probes without a sample within {PROBE_LIMIT:?}: {lost}");

    // --------------------------------------------------------------- CPU
    drain(&far.rx);
    let config = write_config(&dir.join("cpu"), &root, 10.0);
    let bridge = BridgeChild::start(&config, &root, far.port);
    let t0 = Instant::now();
    let mut k = 1_000_000u64;
    loop {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the bridge never delivered"
        );
        k += 1;
        pose_pub.publish(&pose(k)).expect("pose");
        if far.rx.recv_timeout(Duration::from_millis(200)).is_ok() {
            break;
        }
    }
    drain(&far.rx);
    let cpu0 = bridge.cpu();
    let start = Instant::now();
    let mut scans_sent = 0u64;
    let mut delivered = 0usize;
    let mut next = start;
    while start.elapsed() < TRAFFIC {
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        next += SCAN_PERIOD;
        let samples = &scans[scans_sent as usize % scans.len()];
        scan_pub
            .publish_copy(&scan_header(scans_sent, samples.len()), samples)
            .expect("scan");
        scans_sent += 1;
        if scans_sent.is_multiple_of(SCANS_PER_KEYFRAME) {
            k += 1;
            pose_pub.publish(&pose(k)).expect("pose");
            status_pub.publish(&status(k)).expect("status");
        }
        delivered += far.rx.try_iter().count();
    }
    let secs = start.elapsed().as_secs_f64();
    let during = bridge.cpu().saturating_sub(cpu0);
    delivered +=
        std::iter::from_fn(|| far.rx.recv_timeout(Duration::from_millis(500)).ok()).count();
    let life = bridge.stop();
    println!(
        "bridge CPU at 10 Hz scans ({} samples each) + 5 Hz keyframe poses and status, \
         {secs:.0} s of traffic: {:.2} CPU s per minute of traffic ({:.1} % of one core); \
         getrusage over its whole life (start-up, {secs:.0} s, shutdown): {:.2} CPU s; \
         {delivered} samples delivered for {scans_sent} scans",
        scans[0].len(),
        during.as_secs_f64() / secs * 60.0,
        during.as_secs_f64() / secs * 100.0,
        life.as_secs_f64(),
    );
    let _ = std::fs::remove_dir_all(&dir);
    ExitCode::SUCCESS
}
