//! End-to-end latency of the daemon: from a keyframe's scan being published
//! (its frame published just before, as a camera at 30 Hz would have) to the
//! keyframe's pose arriving at a subscriber, through a real `layoutd`
//! process, at 1920x1080. Keyframes are the simulator's room, played forth
//! and back so the run can last as long as criterion wants; one keyframe is
//! in flight at a time, published at least 100 ms after the previous one (a
//! robot at 1.5 m/s with keyframes 15 cm apart), so each measures the
//! latency of an engine that has finished the previous keyframe's map. Prints the median and p99
//! besides criterion's figures.
//!
//! `cargo bench -p layoutd --bench latency` (`LAYOUTD_BENCH_LOOPS=off`:
//! without loop closure, which the revisits otherwise trigger)
//!
//! `cargo bench -p layoutd --bench latency -- load`: the pose path under
//! CPU load. The daemon runs with the scheduling its unit gives it
//! (`systemd/layoutd.service`: `CPUSchedulingPolicy=fifo`,
//! `CPUSchedulingPriority=10`), applied here with `chrt` since a bench has
//! no systemd (`LAYOUTD_BENCH_SCHED=none` leaves it at the default policy,
//! to compare). Phases of [`LOAD_PHASE_KEYFRAMES`] keyframes alternate
//! without and with two busy-loop processes (nice 0, unpinned, each a
//! child that stops by itself after [`BUSY_MAX`], when the bench ends, and
//! when the bench dies: `PR_SET_PDEATHSIG`), twice each, so the noise of a
//! shared machine shows; each phase's median / p99 / max, the scans that
//! gave no pose and the daemon's dropped keyframes and skipped layouts are
//! printed, with the load average before and after.
//!
//! `cargo bench -p layoutd --bench latency -- attached`: the pose path with
//! the recorder and the live view attached (their cost, docs/results.md §14.1). Phases of
//! [`ATTACHED_PHASE_KEYFRAMES`] keyframes alternate without and with
//! `layoutctl record` (every topic, `--frames keyframes`, JPEG 640 px) and
//! `layoutd-viz` (nice 5, as its unit; `[viz]` defaults: keyframe JPEGs of
//! 640 px and the calibration check) with a Foxglove client subscribed to
//! every channel (the Python client of viz/tests, decoding everything), twice
//! each, so that the two phases without show the noise. Needs
//! `target/release/layoutd-viz` (`cargo build --release -p layoutd-viz`;
//! or `LAYOUTD_VIZ_BIN`) and the client's venv that `cargo test -p
//! layoutd-viz` makes (or python3 with websockets and protobuf:
//! `LAYOUTD_VIZ_PYTHON`). The daemon runs with its unit's scheduling as in
//! `load` (`LAYOUTD_BENCH_SCHED=none`: the default policy). Prints each
//! phase's median / p99 / max, the recording's size and the recorder's CPU
//! time per keyframe.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use criterion::Criterion;
use layoutd_ipc::transport::{FrameGeometry, Ipc, IpcOptions};
use layoutd_ipc::{
    FrameHeader, LidarSample, ScanHeader, ScanMode, FOURCC_GREY, SAMPLE_FLAG_NO_RETURN,
    SCHEMA_VERSION,
};
use layoutd_sim::{Scenario, Simulator};

#[path = "../tests/support/mod.rs"]
mod support;
use support::{DaemonConfig, Env, Proc};

const KEYFRAMES: usize = 24;
/// Keyframes per phase of the load bench.
const LOAD_PHASE_KEYFRAMES: usize = 150;
/// Busy-loop processes of the load bench.
const BUSY_PROCESSES: usize = 2;
/// The longest a busy loop runs, whatever happens to the bench.
const BUSY_MAX: Duration = Duration::from_secs(120);
/// The unit's real-time priority (`CPUSchedulingPriority=` in
/// systemd/layoutd.service).
const UNIT_FIFO_PRIORITY: &str = "10";
/// The LiDAR driver's (systemd/layoutd-rplidar.service).
const DRIVER_FIFO_PRIORITY: i32 = 11;
const STEP_NS: u64 = 200_000_000;
/// Wall-clock spacing of the keyframes the bench publishes.
const KEYFRAME_INTERVAL: Duration = Duration::from_millis(100);
/// Keyframes per phase of the attached bench.
const ATTACHED_PHASE_KEYFRAMES: usize = 150;
/// How long the attached bench waits for a child's line.
const CHILD_LIMIT: Duration = Duration::from_secs(60);

/// The lines of a child's pipe, for waiting on (drained on a thread).
fn pipe_lines(pipe: impl std::io::Read + Send + 'static) -> Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(pipe).lines() {
            let Ok(line) = line else { break };
            let _ = tx.send(line);
        }
    });
    rx
}

fn wait_for(rx: &Receiver<String>, needle: &str, what: &str) -> String {
    let t0 = Instant::now();
    loop {
        let left = CHILD_LIMIT.saturating_sub(t0.elapsed());
        match rx.recv_timeout(left) {
            Ok(l) if l.contains(needle) => return l,
            Ok(_) => {}
            Err(e) => panic!("{what}: no line with {needle:?} within {CHILD_LIMIT:?}: {e}"),
        }
    }
}

/// The user + system CPU time of the children waited for so far
/// (`getrusage(RUSAGE_CHILDREN)`): before and after one child's wait, its own.
fn children_cpu() -> Duration {
    // SAFETY: getrusage on this process' children; `u` is valid.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut u) };
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(u.ru_utime) + tv(u.ru_stime)
}

/// Starts `cmd` at the default policy (SCHED_OTHER, nice 0), as a unit
/// without `CPUSchedulingPolicy=` would. The bench thread that spawns it runs
/// at SCHED_FIFO (the driver's policy), and a child inherits its parent's
/// policy: without this the recorder, the viewer and its client would run
/// above the daemon and the bench would measure them preempting it.
fn normal_policy(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: sched_setscheduler(2) is async-signal-safe, on the child only.
    unsafe {
        cmd.pre_exec(|| {
            let param = libc::sched_param { sched_priority: 0 };
            if libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) == 0 {
                Ok(())
            } else {
                Err(std::io::Error::last_os_error())
            }
        });
    }
}

/// The recorder, the live view and a Foxglove client, attached to the
/// daemon for a phase of the attached bench.
struct Attached {
    recorder: std::process::Child,
    viz: std::process::Child,
    client: std::process::Child,
    recording: PathBuf,
}

impl Attached {
    fn start(config: &Path, dir: &Path, phase: usize) -> Attached {
        let exe = std::env::current_exe().expect("bench exe");
        let viz_bin = std::env::var_os("LAYOUTD_VIZ_BIN")
            .map(PathBuf::from)
            .unwrap_or_else(|| {
                exe.parent()
                    .and_then(Path::parent)
                    .expect("target dir")
                    .join("layoutd-viz")
            });
        assert!(
            viz_bin.exists(),
            "{}: build it first (cargo build --release -p layoutd-viz) or set LAYOUTD_VIZ_BIN",
            viz_bin.display()
        );
        let python = std::env::var_os("LAYOUTD_VIZ_PYTHON")
            .map(PathBuf::from)
            .unwrap_or_else(|| {
                Path::new(env!("CARGO_TARGET_TMPDIR")).join("viz-ws-client-venv/bin/python")
            });
        let recording = dir.join(format!("attached-{phase}.mcap"));
        let mut recorder = Command::new(&exe);
        normal_policy(&mut recorder);
        let mut recorder = recorder
            .arg("--layoutctl")
            .arg("--config")
            .arg(config)
            .args(["record", "--out"])
            .arg(&recording)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn layoutctl record");
        let rec_err = pipe_lines(recorder.stderr.take().expect("stderr"));
        wait_for(&rec_err, "recording", "layoutctl record");
        let mut viz = Command::new("nice");
        normal_policy(&mut viz);
        let mut viz = viz
            .args(["-n", "5"])
            .arg(&viz_bin)
            .arg("--config")
            .arg(config)
            .args(["--port", "0"])
            .env("RUST_LOG", "info")
            .env_remove("NOTIFY_SOCKET")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn layoutd-viz");
        let viz_err = pipe_lines(viz.stderr.take().expect("stderr"));
        let ready = wait_for(&viz_err, "ready ws://", "layoutd-viz");
        let url = ready
            .split_whitespace()
            .find(|w| w.starts_with("ws://"))
            .expect("url")
            .to_string();
        let mut client = Command::new(&python);
        normal_policy(&mut client);
        let mut client = client
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../viz/tests/python/ws_client.py"))
            .arg(&url)
            .arg("--drain")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("{}: {e} (see the bench's doc)", python.display()));
        let out = pipe_lines(client.stdout.take().expect("stdout"));
        wait_for(&out, "ready", "the Foxglove client");
        Attached {
            recorder,
            viz,
            client,
            recording,
        }
    }

    /// Stops all three; returns the recording's size and the recorder's CPU time.
    fn stop(mut self) -> (u64, Duration) {
        let _ = self.client.kill();
        let _ = self.client.wait();
        // SAFETY: kill(2) on our own children.
        unsafe { libc::kill(self.viz.id() as i32, libc::SIGTERM) };
        let _ = self.viz.wait();
        let before = children_cpu();
        unsafe { libc::kill(self.recorder.id() as i32, libc::SIGTERM) };
        let _ = self.recorder.wait();
        let cpu = children_cpu().saturating_sub(before);
        let size = std::fs::metadata(&self.recording).map_or(0, |m| m.len());
        (size, cpu)
    }
}

struct Keyframe {
    samples: Vec<LidarSample>,
    pixels: Vec<u8>,
}

/// The daemon, stopped cleanly (SIGTERM) at the end; its folder goes with
/// the [`Env`] (kept with `LAYOUTD_BENCH_KEEP` set).
struct Daemon(Proc);

impl Drop for Daemon {
    fn drop(&mut self) {
        self.0.signal(libc::SIGTERM);
        let _ = self.0.child.wait();
    }
}

/// The busy loop of a load process (`latency --busy-loop`): spins until
/// [`BUSY_MAX`] has passed; its parent's death ends it too.
fn busy_loop() {
    // SAFETY: prctl on this process only: SIGKILL when the parent (the
    // bench) dies, however it dies.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
    }
    // A normal process (nice 0), whatever the bench thread that started it
    // runs at.
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: this process' own scheduling; `param` is valid.
    let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    assert_eq!(r, 0, "SCHED_OTHER for the busy loop");
    // SAFETY: this process' own nice value.
    unsafe {
        libc::setpriority(libc::PRIO_PROCESS, 0, 0);
    }
    let start = Instant::now();
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    while start.elapsed() < BUSY_MAX {
        for _ in 0..1_000_000 {
            x = std::hint::black_box(x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1));
        }
    }
}

/// The busy-loop processes, killed and reaped when dropped (at the end of a
/// phase, and on a panic's unwinding).
struct BusyLoops(Vec<std::process::Child>);

impl BusyLoops {
    fn start(n: usize) -> Self {
        let exe = std::env::current_exe().expect("bench exe");
        Self(
            (0..n)
                .map(|_| {
                    std::process::Command::new(&exe)
                        .arg("--busy-loop")
                        .spawn()
                        .expect("spawn busy loop")
                })
                .collect(),
        )
    }
}

impl Drop for BusyLoops {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

/// Median, p99 and max of a phase, ms.
fn summary(l: &mut [Duration]) -> Option<(f64, f64, f64)> {
    if l.is_empty() {
        return None;
    }
    l.sort();
    let q = |p: f64| l[((l.len() - 1) as f64 * p).round() as usize].as_secs_f64() * 1e3;
    Some((q(0.5), q(0.99), q(1.0)))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--layoutctl") {
        return layoutctl::main_from(
            std::iter::once("layoutctl".to_string()).chain(args[2..].iter().cloned()),
        );
    }
    bench(&args);
    ExitCode::SUCCESS
}

fn bench(args: &[String]) {
    if args.iter().any(|a| a == "--busy-loop") {
        busy_loop();
        return;
    }
    let load = args.iter().skip(1).any(|a| a == "load");
    let attached = args.iter().skip(1).any(|a| a == "attached");
    let sim = Simulator::new(Scenario::builtin("room").expect("room")).expect("sim");
    let k = sim.intrinsics();
    let (w, h) = (k.width, k.height);
    eprintln!("rendering {KEYFRAMES} keyframes at {w}x{h} ...");
    let keyframes: Vec<Keyframe> = sim
        .keyframes()
        .iter()
        .take(KEYFRAMES)
        .map(|kf| {
            let t = kf.arrive_ns;
            let scan = sim.scan_at(t);
            let samples = scan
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
                .collect();
            Keyframe {
                samples,
                pixels: sim.frame_at(t).pixels,
            }
        })
        .collect();

    let env = Env::new("bench", "latency");
    // LAYOUTD_BENCH_LOG=debug logs every keyframe's stage timings
    // (kept with LAYOUTD_BENCH_KEEP).
    let log_level: &'static str = match std::env::var("LAYOUTD_BENCH_LOG").as_deref() {
        Ok("debug") => "debug",
        Ok("info") => "info",
        _ => "warn",
    };
    // LAYOUTD_BENCH_LOOPS=off: without loop closure, to compare (the room
    // played forth and back revisits every place, so closures happen).
    let loop_closure = std::env::var("LAYOUTD_BENCH_LOOPS").as_deref() != Ok("off");
    env.write_config(&DaemonConfig {
        log_level,
        keyframe_distance_m: 0.05,
        keyframe_rotation_rad: Some(0.05),
        loop_closure,
        ..DaemonConfig::default()
    });
    let _daemon = Daemon(env.layoutd(1));
    let root = env.root.clone();
    let sched = std::env::var("LAYOUTD_BENCH_SCHED").unwrap_or_else(|_| "fifo".into());
    if (load || attached) && sched != "none" {
        // The unit's policy on every thread of the daemon (those it starts
        // later inherit it), as systemd's CPUSchedulingPolicy= would.
        let pid = _daemon.0.pid().to_string();
        let ok = std::process::Command::new("chrt")
            .args(["--fifo", "--all-tasks", "--pid", UNIT_FIFO_PRIORITY, &pid])
            .status()
            .is_ok_and(|s| s.success());
        assert!(
            ok,
            "chrt --fifo {UNIT_FIFO_PRIORITY} on layoutd failed (needs root)"
        );
        // This thread is the LiDAR driver (it publishes the scans) and the
        // pose's subscriber: the driver's unit policy, FIFO 11
        // (systemd/layoutd-rplidar.service), so the figure is the daemon's
        // and not this process' wait for a core.
        let param = libc::sched_param {
            sched_priority: DRIVER_FIFO_PRIORITY,
        };
        // SAFETY: this thread's own scheduling; `param` is valid.
        let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        assert_eq!(r, 0, "SCHED_FIFO for the bench thread (needs root)");
    }

    let ipc = Ipc::open_with(&root, &IpcOptions::new("bench-latency")).expect("ipc");
    let scans = ipc.scan_publisher().expect("scan pub");
    let frames = ipc
        .frame_publisher(FrameGeometry {
            width: w,
            height: h,
            bytes_per_pixel: 1,
        })
        .expect("frame pub");
    let poses = ipc.pose_subscriber().expect("pose sub");

    let mut step = 0u64;
    let mut index = 0usize;
    let mut forward = true;
    let latencies = Mutex::new(Vec::<Duration>::new());
    let mut lost = 0u32;
    // One keyframe through the daemon; None when no pose came (not a keyframe).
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
        // Keyframes at a robot's pace: 15 cm apart at 1.5 m/s is one every
        // 100 ms. Back to back, a scan would also wait for the previous
        // keyframe's map and plan, which is throughput, not latency.
        if let Some(last) = last_publish {
            let next: Instant = last + KEYFRAME_INTERVAL;
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            }
        }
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
    if attached {
        println!(
            "attached bench: layoutd at {}; load average before: {}",
            if sched == "none" {
                "the default policy".to_string()
            } else {
                format!("SCHED_FIFO {UNIT_FIFO_PRIORITY} (chrt)")
            },
            loadavg()
        );
        for phase in 0..4 {
            let with = phase % 2 == 1;
            let extra = with.then(|| Attached::start(&env.config_path(), &env.dir, phase));
            let mut l = Vec::with_capacity(ATTACHED_PHASE_KEYFRAMES);
            let mut no_pose = 0;
            let t_phase = Instant::now();
            for _ in 0..ATTACHED_PHASE_KEYFRAMES {
                match one() {
                    Some(d) => l.push(d),
                    None => no_pose += 1,
                }
            }
            let secs = t_phase.elapsed().as_secs_f64();
            let name = if with {
                "recorder + viewer + client"
            } else {
                "nothing attached"
            };
            let n = l.len();
            let figures = summary(&mut l);
            let cost = extra.map(Attached::stop);
            match figures {
                Some((med, p99, max)) => println!(
                    "phase {}: {name:<26} median {med:.1} ms, p99 {p99:.1} ms, max {max:.1} ms \
                     over {n} keyframes, {no_pose} without a pose",
                    phase + 1
                ),
                None => println!("phase {}: {name}: no poses", phase + 1),
            }
            if let Some((bytes, cpu)) = cost {
                println!(
                    "  recording: {:.1} MB ({:.1} MB per minute at {w}x{h} keyframes, JPEG 640 px), \
                     recorder CPU {:.1} ms per keyframe",
                    bytes as f64 / 1e6,
                    bytes as f64 / 1e6 / secs * 60.0,
                    cpu.as_secs_f64() * 1e3 / ATTACHED_PHASE_KEYFRAMES as f64
                );
            }
        }
        println!("load average after: {}", loadavg());
        return;
    }
    if load {
        let status = ipc.alignment_subscriber().expect("status sub");
        let mut last_status = layoutd_ipc::AlignmentStatus::default();
        let before = loadavg();
        let policy = if sched == "none" {
            "default policy".to_string()
        } else {
            format!(
                "SCHED_FIFO {UNIT_FIFO_PRIORITY} (chrt), the bench's publisher and \
                 subscriber at SCHED_FIFO {DRIVER_FIFO_PRIORITY}"
            )
        };
        println!("load bench: layoutd at {policy}; load average before: {before}");
        let mut rows = Vec::new();
        for phase in 0..4 {
            let busy = phase % 2 == 1;
            let loops = busy.then(|| BusyLoops::start(BUSY_PROCESSES));
            let mut l = Vec::with_capacity(LOAD_PHASE_KEYFRAMES);
            let mut no_pose = 0;
            for _ in 0..LOAD_PHASE_KEYFRAMES {
                match one() {
                    Some(d) => l.push(d),
                    None => no_pose += 1,
                }
            }
            drop(loops);
            while let Some(s) = status.receive().expect("status") {
                last_status = *s.payload();
            }
            let name = if busy {
                format!("{BUSY_PROCESSES} busy loops")
            } else {
                "no load".to_string()
            };
            match summary(&mut l) {
                Some((med, p99, max)) => println!(
                    "phase {}: {name:<13} median {med:.1} ms, p99 {p99:.1} ms, max {max:.1} ms \
                     over {} keyframes, {no_pose} without a pose; daemon: dropped {} \
                     keyframes, skipped {} layouts in all",
                    phase + 1,
                    l.len(),
                    last_status.dropped_keyframes,
                    last_status.layouts_skipped
                ),
                None => println!("phase {}: {name}: no poses", phase + 1),
            }
            rows.push((busy, l, no_pose));
        }
        println!("load average after: {}", loadavg());
        for busy in [false, true] {
            let mut all: Vec<Duration> = rows
                .iter()
                .filter(|r| r.0 == busy)
                .flat_map(|r| r.1.iter().copied())
                .collect();
            let no_pose: u32 = rows.iter().filter(|r| r.0 == busy).map(|r| r.2).sum();
            if let Some((med, p99, max)) = summary(&mut all) {
                println!(
                    "{:<13} median {med:.1} ms, p99 {p99:.1} ms, max {max:.1} ms over {} \
                     keyframes, {no_pose} without a pose",
                    if busy { "with load:" } else { "without load:" },
                    all.len()
                );
            }
        }
        println!(
            "dropped keyframes: {}, layouts skipped: {}, labels skipped: {}",
            last_status.dropped_keyframes, last_status.layouts_skipped, last_status.labels_skipped
        );
        return;
    }

    let mut c = Criterion::default()
        .sample_size(10)
        .measurement_time(Duration::from_secs(15))
        .configure_from_args();
    c.bench_function("scan_to_pose_1920x1080", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                match one() {
                    Some(d) => {
                        total += d;
                        latencies.lock().expect("lock").push(d);
                    }
                    None => lost += 1,
                }
            }
            total
        })
    });
    c.final_summary();
    let mut l = latencies.into_inner().expect("lock");
    l.sort();
    if l.is_empty() {
        eprintln!("no poses received");
        return;
    }
    let q = |p: f64| l[((l.len() - 1) as f64 * p).round() as usize];
    println!(
        "scan-to-pose latency over {} keyframes: median {:.1} ms, p99 {:.1} ms, max {:.1} ms ({} scans gave no pose)",
        l.len(),
        q(0.5).as_secs_f64() * 1e3,
        q(0.99).as_secs_f64() * 1e3,
        l[l.len() - 1].as_secs_f64() * 1e3,
        lost
    );
}
