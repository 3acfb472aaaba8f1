//! What the cross-process tests and the latency bench share
//! (bump_process.rs, e2e_convergence.rs, daemon_process.rs,
//! benches/latency.rs): each test's environment (its own service root and
//! folder, the config it writes), the replay child process, starting
//! `layoutd` and the replay as children, the child-process guard, the test
//! runner of their `main`, and reading a status' hypothesis.

// Each test binary uses its own subset of these.
#![allow(dead_code)]

use std::fs;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use layoutd_drivers::replay::{Pacing, ReplaySettings, Replayer};
use layoutd_fusion::align::Hypothesis;
use layoutd_ipc::transport::{Ipc, IpcOptions};
use layoutd_ipc::{AlignmentStatus, Handedness};
use nalgebra::{Matrix3, Vector2};

/// What a test's `layoutd.toml` sets (everything else is the default).
#[derive(Debug, Clone)]
pub struct DaemonConfig {
    /// `log.level`.
    pub log_level: &'static str,
    /// `replay.lockstep`: the replay waits for layoutd's ack of each scan,
    /// so nothing is dropped however loaded the machine is.
    pub lockstep: bool,
    /// `daemon.stale_sensor_timeout_s`.
    pub stale_sensor_timeout_s: f64,
    /// `daemon.keyframe.distance_m`.
    pub keyframe_distance_m: f64,
    /// `daemon.keyframe.rotation_rad`, when not the default.
    pub keyframe_rotation_rad: Option<f64>,
    /// Lines of `[daemon.alignment]`, when any.
    pub alignment: &'static str,
    /// `daemon.yielding.on_backlog`: skip a keyframe's layout and labels
    /// when the next keyframe already waits.
    pub yield_on_backlog: bool,
    /// `daemon.publish.segmentation`: a label image per keyframe.
    pub publish_segmentation: bool,
    /// `daemon.localization.loop_closure`.
    pub loop_closure: bool,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            log_level: "info",
            lockstep: false,
            stale_sensor_timeout_s: 60.0,
            keyframe_distance_m: 0.15,
            keyframe_rotation_rad: None,
            alignment: "",
            yield_on_backlog: true,
            publish_segmentation: false,
            loop_closure: true,
        }
    }
}

/// A test's environment: its own iceoryx2 root (`layoutd-KIND/NAME-PID`)
/// and folder (`$TMP/layoutd-KIND-NAME-PID`, with `state/`), removed at the
/// end unless the test failed (or `LAYOUTD_BENCH_KEEP` is set).
pub struct Env {
    /// The test's name.
    pub name: String,
    /// The service root.
    pub root: String,
    /// The folder.
    pub dir: PathBuf,
}

impl Env {
    /// A fresh environment; `kind` names the test binary.
    pub fn new(kind: &str, name: &str) -> Self {
        let pid = std::process::id();
        let dir = std::env::temp_dir().join(format!("layoutd-{kind}-{name}-{pid}"));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(dir.join("state")).expect("tmp dir");
        Self {
            name: name.to_string(),
            root: format!("layoutd-{kind}/{name}-{pid}"),
            dir,
        }
    }

    /// Writes `layoutd.toml` (the state in `state/`).
    pub fn write_config(&self, c: &DaemonConfig) {
        let mut text = format!(
            "[ipc]\nroot = \"{}\"\n\n[log]\nlevel = \"{}\"\n\n",
            self.root, c.log_level
        );
        if c.lockstep {
            text.push_str("[replay]\nlockstep = true\n\n");
        }
        text.push_str(&format!(
            "[daemon]\nstate_dir = \"state\"\nstale_sensor_timeout_s = {:?}\n\n\
             [daemon.keyframe]\ndistance_m = {:?}\n",
            c.stale_sensor_timeout_s, c.keyframe_distance_m
        ));
        if let Some(r) = c.keyframe_rotation_rad {
            text.push_str(&format!("rotation_rad = {r:?}\n"));
        }
        if !c.yield_on_backlog {
            text.push_str("\n[daemon.yielding]\non_backlog = false\n");
        }
        if c.publish_segmentation {
            text.push_str("\n[daemon.publish]\nsegmentation = true\n");
        }
        if !c.loop_closure {
            text.push_str("\n[daemon.localization]\nloop_closure = false\n");
        }
        if !c.alignment.is_empty() {
            text.push_str("\n[daemon.alignment]\n");
            text.push_str(c.alignment);
        }
        fs::write(self.config_path(), text).expect("config");
    }

    /// `layoutd.toml`.
    pub fn config_path(&self) -> PathBuf {
        self.dir.join("layoutd.toml")
    }

    /// `state/state.json`.
    pub fn state_path(&self) -> PathBuf {
        self.dir.join("state").join("state.json")
    }

    /// The log of the `n`-th layoutd of the test.
    pub fn log_path(&self, n: u32) -> PathBuf {
        self.dir.join(format!("layoutd-{n}.log"))
    }

    /// Starts the `n`-th layoutd with this config.
    pub fn layoutd(&self, n: u32) -> Proc {
        spawn_layoutd(&self.config_path(), &self.log_path(n))
    }

    /// Starts the replay process on `dataset`.
    pub fn replay(&self, dataset: &Path) -> Proc {
        spawn_replay(&self.root, dataset)
    }

    /// This test's node on the root.
    pub fn ipc(&self) -> Ipc {
        Ipc::open_with(&self.root, &IpcOptions::new(&format!("test-{}", self.name))).expect("ipc")
    }

    /// The log of the `n`-th layoutd as it stands.
    pub fn log(&self, n: u32) -> String {
        read_log(&self.log_path(n))
    }

    /// Waits until the log of the `n`-th layoutd contains `needle`.
    pub fn wait_log(&self, n: u32, needle: &str, limit: Duration) {
        wait_log(&self.log_path(n), needle, limit)
    }
}

impl Drop for Env {
    fn drop(&mut self) {
        let keep = std::thread::panicking() || std::env::var_os("LAYOUTD_BENCH_KEEP").is_some();
        if keep {
            eprintln!("test folder kept: {}", self.dir.display());
        } else {
            let _ = fs::remove_dir_all(&self.dir);
        }
    }
}

/// The replay process (`<test binary> --replay ROOT DATASET`): the
/// `replay-driver` code (`Replayer`) in lockstep, so nothing is dropped.
/// `node` names its iceoryx2 node.
pub fn replay_child(args: &[String], node: &str) -> ExitCode {
    let (Some(root), Some(dataset)) = (args.first(), args.get(1)) else {
        eprintln!("usage: --replay ROOT DATASET");
        return ExitCode::from(2);
    };
    let ipc = match Ipc::open_with(root, &IpcOptions::new(node)) {
        Ok(i) => i,
        Err(e) => {
            eprintln!("replay: {e}");
            return ExitCode::FAILURE;
        }
    };
    let settings = ReplaySettings {
        dataset: PathBuf::from(dataset),
        pacing: Pacing::Lockstep {
            timeout: Duration::from_secs(60),
        },
        interval: Duration::from_millis(500),
        on_malformed: layoutd_config::OnMalformed::Stop,
        looping: false,
        device_id: 0,
    };
    match Replayer::new(&ipc, settings, Arc::new(AtomicBool::new(false))).run() {
        Ok(s) => {
            eprintln!("replay: {} keyframes published", s.published);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("replay: {e}");
            ExitCode::FAILURE
        }
    }
}

/// A child process killed when the test ends, however it ends.
pub struct Proc {
    pub child: Child,
    pub name: &'static str,
}

impl Proc {
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        let r = unsafe { libc::kill(self.pid(), sig) };
        assert_eq!(r, 0, "kill {} {sig}", self.name);
    }

    pub fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().expect("try_wait")
    }

    pub fn alive(&mut self) -> bool {
        self.exited().is_none()
    }

    /// Waits for the exit, polling against a deadline.
    pub fn wait_exit(&mut self, limit: Duration) -> std::process::ExitStatus {
        self.wait_exit_timed(limit).0
    }

    /// [`Self::wait_exit`], with how long the exit took.
    pub fn wait_exit_timed(&mut self, limit: Duration) -> (std::process::ExitStatus, Duration) {
        let t0 = Instant::now();
        loop {
            if let Some(s) = self.exited() {
                return (s, t0.elapsed());
            }
            assert!(
                t0.elapsed() < limit,
                "{} did not exit within {limit:?}",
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

/// A child's log file as it stands (empty while it does not exist yet).
pub fn read_log(path: &Path) -> String {
    fs::read_to_string(path).unwrap_or_default()
}

/// Waits until the log at `path` contains `needle`. A log file has no
/// change notification to wait on, so this polls it against a deadline.
pub fn wait_log(path: &Path, needle: &str, limit: Duration) {
    let t0 = Instant::now();
    while !read_log(path).contains(needle) {
        assert!(
            t0.elapsed() < limit,
            "no {needle:?} in the log within {limit:?}:\n{}",
            read_log(path)
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The hypothesis a status carries.
pub fn hypothesis(s: &AlignmentStatus) -> Option<Hypothesis> {
    (s.has_hypothesis == 1).then(|| Hypothesis {
        d: s.d,
        phi: s.phi,
        o: Vector2::new(s.o[0], s.o[1]),
        mirrored: s.handedness == Handedness::Mirrored as u32,
        r_g: Matrix3::from_row_slice(&s.r_g),
    })
}

/// Rotation (deg), position (m), height (m) errors all within `tolerance`.
pub fn within(e: &[f64; 3], tolerance: &[f64; 3]) -> bool {
    e.iter().zip(tolerance).all(|(v, t)| v <= t)
}

/// A state code's name for the printed tables (`layoutd_ipc::codes`).
#[allow(unused_imports)] // not every test binary prints states
pub use layoutd_ipc::codes::state_name;

/// Starts `layoutd` with `config`, its log (stderr) written to `log`.
pub fn spawn_layoutd(config: &Path, log: &Path) -> Proc {
    let log = fs::File::create(log).expect("log file");
    let child = Command::new(env!("CARGO_BIN_EXE_layoutd"))
        .arg("--config")
        .arg(config)
        .env_remove("RUST_LOG")
        .env_remove("NOTIFY_SOCKET")
        .env_remove("WATCHDOG_USEC")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("spawn layoutd");
    Proc {
        child,
        name: "layoutd",
    }
}

/// Starts this test binary as the replay process ([`replay_child`]).
pub fn spawn_replay(root: &str, dataset: &Path) -> Proc {
    let child = Command::new(std::env::current_exe().expect("test exe"))
        .arg("--replay")
        .arg(root)
        .arg(dataset)
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn replay");
    Proc {
        child,
        name: "replay",
    }
}

/// Runs the tests whose name contains `filter` (all without one), each
/// caught so that one failure does not hide the others, with the harness'
/// summary line.
pub fn run_tests(tests: &[(&str, fn())], filter: Option<&str>) -> ExitCode {
    let mut failed = 0;
    let mut ran = 0;
    for (name, f) in tests {
        if filter.is_some_and(|flt| !name.contains(flt)) {
            continue;
        }
        ran += 1;
        let t0 = Instant::now();
        let ok = catch_unwind(AssertUnwindSafe(f)).is_ok();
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

/// The simulator's keyframes in `range` written in the paper's dataset layout
/// (`lidar/N.txt`, `images/undistN.png`), the files `layoutctl sim` writes.
pub fn write_room(
    sim: &layoutd_sim::Simulator,
    dir: &Path,
    range: std::ops::RangeInclusive<usize>,
) {
    fs::create_dir_all(dir.join("lidar")).expect("lidar dir");
    fs::create_dir_all(dir.join("images")).expect("images dir");
    for kf in sim.keyframes().iter().filter(|k| range.contains(&k.number)) {
        let n = kf.number;
        let scan = sim.scan_at(kf.scan_start_ns);
        fs::write(dir.join(format!("lidar/{n}.txt")), scan.to_dataset_text()).expect("scan");
        let frame = sim.frame_at(kf.frame_ns);
        image::save_buffer(
            dir.join(format!("images/undist{n}.png")),
            &frame.pixels,
            frame.width,
            frame.height,
            image::ExtendedColorType::L8,
        )
        .expect("image");
    }
}
