//! Helpers for the end-to-end tests: unique service roots (tests run in
//! parallel), child processes driven over pipes (readiness and results are
//! lines on stdout, never sleeps), and deterministic payloads.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use layoutd_ipc::LidarSample;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A service root unique to this test and process, so tests can run in
/// parallel (and two `cargo test` runs never meet).
pub fn unique_root(test: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "layoutd-test/{test}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Deterministic pseudo-random bytes (a frame's pixels).
pub fn pattern_bytes(seed: u64, len: usize) -> Vec<u8> {
    let mut v = vec![0u8; len];
    ChaCha8Rng::seed_from_u64(seed).fill_bytes(&mut v);
    v
}

/// Deterministic LiDAR samples (a revolution).
pub fn pattern_scan(seed: u64, n: usize) -> Vec<LidarSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| LidarSample {
            angle_rad: (i as f32) * core::f32::consts::TAU / n as f32,
            range_m: rng.random_range(0.15f32..25.0),
            offset_ns: (i as u32) * 62_500,
            quality: rng.random(),
            flags: u8::from(i == 0),
            _reserved: 0,
        })
        .collect()
}

/// The bytes of a sample slice (for checksums and comparisons).
pub fn sample_bytes(s: &[LidarSample]) -> Vec<u8> {
    let mut out = Vec::with_capacity(s.len() * 16);
    for x in s {
        out.extend_from_slice(&x.angle_rad.to_le_bytes());
        out.extend_from_slice(&x.range_m.to_le_bytes());
        out.extend_from_slice(&x.offset_ns.to_le_bytes());
        out.push(x.quality);
        out.push(x.flags);
        out.extend_from_slice(&x._reserved.to_le_bytes());
    }
    out
}

/// A child process whose stdout lines arrive on a channel (read by a
/// thread), so the test can wait for a line with a deadline.
pub struct Peer {
    /// What it is, for messages.
    pub label: String,
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: Receiver<String>,
    stderr: Receiver<String>,
}

fn line_channel<R: std::io::Read + Send + 'static>(r: R) -> Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(r).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

impl Peer {
    /// Spawns `exe args...` with piped stdin/stdout/stderr.
    pub fn spawn(label: &str, exe: &str, args: &[&str]) -> anyhow::Result<Peer> {
        let mut child = Command::new(exe)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("spawn {exe}"))?;
        let stdin = child.stdin.take();
        let stdout = line_channel(child.stdout.take().context("stdout")?);
        let stderr = line_channel(child.stderr.take().context("stderr")?);
        Ok(Peer {
            label: label.to_string(),
            child,
            stdin,
            stdout,
            stderr,
        })
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Writes a command line to the child's stdin.
    pub fn send(&mut self, line: &str) -> anyhow::Result<()> {
        let stdin = self
            .stdin
            .as_mut()
            .ok_or_else(|| anyhow!("{}: stdin closed", self.label))?;
        writeln!(stdin, "{line}")?;
        stdin.flush()?;
        Ok(())
    }

    /// Waits for the next stdout line starting with `prefix` (other lines are
    /// skipped), up to `timeout`.
    pub fn expect(&mut self, prefix: &str, timeout: Duration) -> anyhow::Result<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.stdout.recv_timeout(left) {
                Ok(line) if line.starts_with(prefix) => return Ok(line),
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout) => {
                    bail!(
                        "{}: no {prefix:?} line within {timeout:?}; stderr: {}",
                        self.label,
                        self.stderr_so_far()
                    )
                }
                Err(RecvTimeoutError::Disconnected) => {
                    bail!(
                        "{}: exited before {prefix:?}; stderr: {}",
                        self.label,
                        self.stderr_so_far()
                    )
                }
            }
        }
    }

    /// Waits for a stderr line containing `needle`.
    pub fn expect_stderr(&mut self, needle: &str, timeout: Duration) -> anyhow::Result<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.stderr.recv_timeout(left) {
                Ok(line) if line.contains(needle) => return Ok(line),
                Ok(_) => {}
                Err(_) => bail!(
                    "{}: no stderr line with {needle:?} within {timeout:?}",
                    self.label
                ),
            }
        }
    }

    /// Stdout lines that arrive until the process closes stdout, up to `timeout`.
    pub fn remaining_stdout(&mut self, timeout: Duration) -> anyhow::Result<Vec<String>> {
        let deadline = Instant::now() + timeout;
        let mut out = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.stdout.recv_timeout(left) {
                Ok(line) => out.push(line),
                Err(RecvTimeoutError::Disconnected) => return Ok(out),
                Err(RecvTimeoutError::Timeout) => {
                    bail!("{}: stdout still open after {timeout:?}", self.label)
                }
            }
        }
    }

    fn stderr_so_far(&self) -> String {
        self.stderr.try_iter().collect::<Vec<_>>().join(" | ")
    }

    /// SIGKILL, then reap.
    pub fn kill(mut self) -> anyhow::Result<ExitStatus> {
        self.child.kill()?;
        Ok(self.child.wait()?)
    }

    /// Closes stdin (the peer's signal to exit) and waits up to `timeout`
    /// (SIGKILL after that).
    pub fn finish(mut self, timeout: Duration) -> anyhow::Result<ExitStatus> {
        drop(self.stdin.take());
        let deadline = Instant::now() + timeout;
        // The stdout channel disconnects when the child exits: wait on it.
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.stdout.recv_timeout(left) {
                Ok(_) => {}
                Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => {
                    self.child.kill()?;
                    bail!("{}: did not exit within {timeout:?}", self.label);
                }
            }
        }
        Ok(self.child.wait()?)
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
