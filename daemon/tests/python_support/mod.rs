//! What the Python client tests share (python_client.rs, clients_by_hand.rs):
//! whether a `python3` with its `venv` module is there, a fresh venv with
//! `pip install ./clients/python` (iceoryx2 and numpy from PyPI, through a
//! pip cache kept under the target directory so that later runs download
//! nothing), the simulator's first keyframes written as a dataset, and
//! reading a child's output lines against a deadline.

// Each test binary uses its own subset of these.
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use layoutd_sim::{Scenario, Simulator};

/// The repository's root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("daemon/ has a parent")
        .to_path_buf()
}

/// `clients/python`, the package's source.
pub fn package_dir() -> PathBuf {
    repo_root().join("clients/python")
}

/// The pip cache shared by the runs (wheels of iceoryx2, numpy, flit_core).
pub fn pip_cache() -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("python-cache/pip")
}

/// Why the Python tests cannot run here (no python3, or no venv module:
/// Debian's python3-venv), or None when they can.
pub fn python_missing() -> Option<String> {
    match Command::new("python3")
        .args(["-c", "import venv, ensurepip"])
        .output()
    {
        Err(e) => Some(format!("python3 cannot be run ({e})")),
        Ok(o) if !o.status.success() => Some(format!(
            "python3 has no venv module (install python3-venv): {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => None,
    }
}

/// A virtual environment with the package installed.
pub struct Venv {
    /// Its folder.
    pub dir: PathBuf,
}

impl Venv {
    /// `python3 -m venv DIR`, then `DIR/bin/pip install ./clients/python`.
    /// Panics with pip's output when it cannot install: the package must
    /// install on a machine that reaches PyPI (or has the cache).
    pub fn create(dir: &Path) -> Venv {
        let t0 = Instant::now();
        run_ok(
            Command::new("python3").arg("-m").arg("venv").arg(dir),
            "python3 -m venv",
        );
        let venv = Venv {
            dir: dir.to_path_buf(),
        };
        run_ok(
            Command::new(venv.bin("pip"))
                .args(["install", "--disable-pip-version-check", "--quiet"])
                .arg(package_dir())
                .env("PIP_CACHE_DIR", pip_cache()),
            "pip install ./clients/python",
        );
        eprintln!(
            "venv with the layoutd package in {:.1} s: {}",
            t0.elapsed().as_secs_f64(),
            dir.display()
        );
        venv
    }

    /// A program of the venv (`python`, `pip`).
    pub fn bin(&self, name: &str) -> PathBuf {
        self.dir.join("bin").join(name)
    }
}

/// Runs `cmd` to its end; panics with its output unless it succeeded.
pub fn run_ok(cmd: &mut Command, what: &str) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot run ({e})"));
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The room's keyframes 1..=n in the paper's layout (`lidar/N.txt`,
/// `images/undistN.png`), the files `layoutctl sim` writes for them.
pub fn write_room(dir: &Path, n: usize) {
    let sim = Simulator::new(Scenario::builtin("room").expect("builtin room")).expect("simulator");
    crate::support::write_room(&sim, dir, 1..=n);
}

/// The lines of a child's pipe, read on a thread of their own (each line
/// also echoed to the test's stderr with `tag`), so that the test can wait
/// for one with a deadline.
pub fn lines(pipe: impl Read + Send + 'static, tag: &'static str) -> Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(pipe).lines() {
            let Ok(line) = line else { break };
            eprintln!("[{tag}] {line}");
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// Waits for a line containing `needle`; returns every line read meanwhile.
pub fn wait_line(rx: &Receiver<String>, needle: &str, limit: Duration) -> Vec<String> {
    let t0 = Instant::now();
    let mut seen = Vec::new();
    loop {
        let left = limit.saturating_sub(t0.elapsed());
        match rx.recv_timeout(left) {
            Ok(line) => {
                let hit = line.contains(needle);
                seen.push(line);
                if hit {
                    return seen;
                }
            }
            Err(e) => panic!("no line with {needle:?} within {limit:?} ({e}); lines: {seen:#?}"),
        }
    }
}

/// A child with piped stdin/stdout/stderr.
pub fn piped(cmd: &mut Command) -> &mut Command {
    cmd.stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
}
