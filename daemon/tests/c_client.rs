//! The C example (`clients/c/subscribe_poses.c`, built here with `cc`
//! against the layoutd-client cdylib) against a real layoutd fed by the
//! simulator's room through the replay (the `replay-driver` code in
//! lockstep), next to `layoutctl echo pose --json` and `layoutctl echo
//! layout --json` in the same run: the C program's 10 poses and its first
//! layout are those layoutctl printed for the same keyframes, value for
//! value; the C ABI's status and realign answer on the same daemon.
//!
//! This binary has its own `main` (`harness = false`) so that it can also
//! be the replay process (`--replay ROOT DATASET`) and layoutctl
//! (`--layoutctl ARGS`). Its own service root and folder; nothing
//! synchronises by sleeping: the test waits for the children's "listening"
//! lines, log lines and exits, each with a deadline.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use layoutd_client::ffi;
use layoutd_sim::{Scenario, Simulator};
use serde_json::Value;

mod support;
use support::{DaemonConfig, Env, Proc};

/// Keyframes replayed (every scan of the room's first leg is one).
const KEYFRAMES: usize = 12;
/// Poses the C example prints.
const POSES: usize = 10;

/// The room's keyframes `1..=n` written in the paper's layout
/// (`lidar/N.txt`, `images/undistN.png`), as `layoutctl sim` writes them.
fn write_room(dir: &Path, n: usize) {
    let sim = Simulator::new(Scenario::builtin("room").expect("builtin room")).expect("simulator");
    support::write_room(&sim, dir, 1..=n);
}

/// The folder of `liblayoutd_client.so`, built by `cargo test --workspace`
/// (the layoutd-client crate's lib target) next to this binary.
fn cdylib_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let deps = exe.parent().expect("exe folder").to_path_buf();
    let up = deps.parent().unwrap_or(&deps).to_path_buf();
    for dir in [&deps, &up] {
        if dir.join("liblayoutd_client.so").exists() {
            return dir.clone();
        }
    }
    panic!(
        "liblayoutd_client.so is neither in {} nor in {}: build the client library first (cargo test --workspace, or cargo build -p layoutd-client)",
        deps.display(),
        up.display()
    );
}

/// Compiles the C example against the cdylib, into `dir`.
fn build_example(dir: &Path) -> PathBuf {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let lib = cdylib_dir();
    let exe = dir.join("subscribe_poses");
    let out = Command::new("cc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror"])
        .arg("-I")
        .arg(repo.join("clients/c"))
        .arg(repo.join("clients/c/subscribe_poses.c"))
        .arg("-o")
        .arg(&exe)
        .arg(format!("-L{}", lib.display()))
        .arg("-llayoutd_client")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg("-lm")
        .output()
        .expect("run cc");
    assert!(
        out.status.success(),
        "cc subscribe_poses.c failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// A child whose stdout is collected and whose stderr lines arrive on a
/// channel (to wait for its "listening" line).
struct Child {
    proc: Proc,
    lines: mpsc::Receiver<String>,
    stderr: Vec<String>,
    stdout: Option<std::thread::JoinHandle<String>>,
}

impl Child {
    fn spawn(mut cmd: Command, name: &'static str) -> Self {
        let mut child = cmd
            .env_remove("LAYOUTD_CONFIG")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        let mut out = child.stdout.take().expect("stdout");
        let err = child.stderr.take().expect("stderr");
        let stdout = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out.read_to_string(&mut s);
            s
        });
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            proc: Proc { child, name },
            lines,
            stderr: Vec::new(),
            stdout: Some(stdout),
        }
    }

    /// Waits for a stderr line containing `needle`.
    fn wait_line(&mut self, needle: &str, limit: Duration) {
        let t0 = Instant::now();
        loop {
            let left = limit.saturating_sub(t0.elapsed());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    let hit = line.contains(needle);
                    self.stderr.push(line);
                    if hit {
                        return;
                    }
                }
                Err(e) => panic!(
                    "{}: no {needle:?} on stderr within {limit:?} ({e}):\n{}",
                    self.proc.name,
                    self.stderr.join("\n")
                ),
            }
        }
    }

    /// Waits for the exit (success required) and returns stdout.
    fn finish(mut self, limit: Duration) -> String {
        let status = self.proc.wait_exit(limit);
        let out = self
            .stdout
            .take()
            .map(|h| h.join().expect("stdout reader"))
            .unwrap_or_default();
        self.stderr.extend(self.lines.try_iter());
        assert!(
            status.success(),
            "{} failed ({status:?}):\nstdout:\n{out}\nstderr:\n{}",
            self.proc.name,
            self.stderr.join("\n")
        );
        out
    }
}

/// The JSON objects of a program's output, one per line.
fn json_lines(text: &str) -> Vec<Value> {
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect()
}

/// Equal as values: numbers by value (C prints `0`, serde `0.0`; both
/// print a double's shortest round-trip or 17 digits, which parse to the
/// same double), the rest structurally.
fn same(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            match (x.as_u64(), y.as_u64(), x.as_i64(), y.as_i64()) {
                (Some(p), Some(q), _, _) => p == q,
                (_, _, Some(p), Some(q)) => p == q,
                _ => x.as_f64() == y.as_f64(),
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same(p, q))
        }
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same(v, w)))
        }
        _ => a == b,
    }
}

fn keyframe(v: &Value) -> u64 {
    v["keyframe_id"].as_u64().expect("keyframe_id")
}

/// Runs this binary as `layoutctl --config CONFIG echo TOPIC --json`.
fn layoutctl_echo(env: &Env, topic: &str, count: usize) -> Child {
    let mut cmd = Command::new(std::env::current_exe().expect("test exe"));
    cmd.arg("--layoutctl")
        .arg("--config")
        .arg(env.config_path())
        .args([
            "echo",
            topic,
            "--json",
            "--count",
            &count.to_string(),
            "--timeout",
            "60",
        ]);
    Child::spawn(
        cmd,
        if topic == "pose" {
            "layoutctl echo pose"
        } else {
            "layoutctl echo layout"
        },
    )
}

fn c_example_equals_layoutctl() {
    let env = Env::new("cc", "example");
    env.write_config(&DaemonConfig {
        // Every replayed scan is a keyframe; lockstep drops none.
        lockstep: true,
        keyframe_distance_m: 0.05,
        ..DaemonConfig::default()
    });
    let data = env.dir.join("room");
    write_room(&data, KEYFRAMES);
    let example = build_example(&env.dir);

    let _daemon = env.layoutd(1);
    env.wait_log(1, "layoutd ready", Duration::from_secs(20));
    let mut c = {
        let mut cmd = Command::new(&example);
        cmd.arg(env.config_path()).arg(POSES.to_string());
        Child::spawn(cmd, "subscribe_poses")
    };
    let mut poses = layoutctl_echo(&env, "pose", KEYFRAMES);
    let mut layouts = layoutctl_echo(&env, "layout", KEYFRAMES);
    c.wait_line("listening on", Duration::from_secs(20));
    poses.wait_line("listening on", Duration::from_secs(20));
    layouts.wait_line("listening on", Duration::from_secs(20));

    let t0 = Instant::now();
    let mut replay = env.replay(&data);
    let replayed = replay.wait_exit(Duration::from_secs(120));
    assert!(replayed.success(), "replay failed:\n{}", env.log(1));
    let c_out = json_lines(&c.finish(Duration::from_secs(30)));
    let ctl_poses = json_lines(&poses.finish(Duration::from_secs(30)));
    let ctl_layouts = json_lines(&layouts.finish(Duration::from_secs(30)));
    let wall = t0.elapsed();

    // status and realign through the C ABI's functions on the same daemon.
    let config =
        std::ffi::CString::new(env.config_path().to_string_lossy().as_bytes()).expect("path");
    let mut client: *mut ffi::LayoutdClient = std::ptr::null_mut();
    let mut status = layoutd_ipc::AlignmentStatus::default();
    let error = || {
        // SAFETY: the library's NUL-terminated message of this thread.
        unsafe { std::ffi::CStr::from_ptr(ffi::layoutd_last_error()) }
            .to_string_lossy()
            .into_owned()
    };
    // SAFETY: valid pointers; the client is freed once.
    unsafe {
        assert_eq!(
            ffi::layoutd_client_connect(config.as_ptr(), &mut client),
            ffi::LAYOUTD_OK,
            "{}",
            error()
        );
        assert_eq!(
            ffi::layoutd_client_status(client, 10_000, &mut status),
            ffi::LAYOUTD_OK,
            "{}",
            error()
        );
        assert_eq!(status.schema_version, layoutd_ipc::SCHEMA_VERSION);
        assert!(
            status.keyframe_id >= POSES as u64 - 1,
            "the status is of keyframe {} after {KEYFRAMES} replayed",
            status.keyframe_id
        );
        assert_eq!(
            ffi::layoutd_client_realign(client, 10_000, &mut status),
            ffi::LAYOUTD_OK,
            "{}",
            error()
        );
        ffi::layoutd_client_free(client);
    }
    let status_keyframe = status.keyframe_id;

    let c_poses: Vec<&Value> = c_out.iter().filter(|v| v["topic"] == "pose").collect();
    let c_layouts: Vec<&Value> = c_out.iter().filter(|v| v["topic"] == "layout").collect();
    assert_eq!(c_poses.len(), POSES, "the C example's poses:\n{c_out:?}");
    assert_eq!(c_layouts.len(), 1, "one layout from the C example");
    let ctl_by_id: BTreeMap<u64, &Value> = ctl_poses.iter().map(|v| (keyframe(v), v)).collect();
    let ids: Vec<u64> = c_poses.iter().map(|v| keyframe(v)).collect();
    assert_eq!(
        ids,
        (0..POSES as u64).collect::<Vec<_>>(),
        "the first poses, every keyframe"
    );
    for p in &c_poses {
        let id = keyframe(p);
        let theirs = ctl_by_id
            .get(&id)
            .unwrap_or_else(|| panic!("layoutctl printed no pose of keyframe {id}"));
        assert!(
            same(p, theirs),
            "keyframe {id}:\n  C:         {p}\n  layoutctl: {theirs}"
        );
    }
    let cl = c_layouts[0];
    let id = keyframe(cl);
    let theirs = ctl_layouts
        .iter()
        .find(|v| keyframe(v) == id)
        .unwrap_or_else(|| panic!("layoutctl printed no layout of keyframe {id}"));
    let walls = theirs["walls"].as_array().expect("walls");
    assert_eq!(cl["wall_count"].as_u64(), Some(walls.len() as u64));
    assert!(!walls.is_empty(), "the room has walls by keyframe {id}");
    assert!(
        same(&cl["walls"], &theirs["walls"]),
        "walls of keyframe {id}"
    );
    assert!(
        same(&cl["epoch"], &theirs["epoch"]),
        "epoch of keyframe {id}"
    );
    println!(
        "C example: {} poses (keyframes {:?}) and the layout of keyframe {id} ({} walls) equal to layoutctl's ({} poses, {} layouts); status (C ABI) of keyframe {}, realign ok; replay to last exit {:.1} s",
        c_poses.len(),
        ids,
        walls.len(),
        ctl_poses.len(),
        ctl_layouts.len(),
        status_keyframe,
        wall.as_secs_f64()
    );
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--replay") {
        return support::replay_child(&args[2..], "cc-replay");
    }
    // `layoutctl` (its own crate, so no CARGO_BIN_EXE here): this binary
    // runs its code as a process of its own.
    if args.get(1).map(String::as_str) == Some("--layoutctl") {
        return layoutctl::main_from(
            std::iter::once("layoutctl".to_string()).chain(args[2..].iter().cloned()),
        );
    }
    let filter = args.iter().skip(1).find(|a| !a.starts_with('-')).cloned();
    let tests: [(&str, fn()); 1] = [("c_example_equals_layoutctl", c_example_equals_layoutctl)];
    support::run_tests(&tests, filter.as_deref())
}
