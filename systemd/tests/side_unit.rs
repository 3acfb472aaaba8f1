//! Checks shared by the units of the processes beside the daemon
//! (`layoutd-bridge.service`, `layoutd-viz.service`), included with
//! `#[path]` by `bridge/tests/systemd_unit.rs` and `viz/tests/systemd_unit.rs`:
//! the unit file is the same kind of thing whichever crate builds the binary
//! it starts.

use std::path::{Path, PathBuf};
use std::process::Command;

fn systemd_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd")
}

fn read(name: &str) -> String {
    std::fs::read_to_string(systemd_dir().join(name)).expect("unit file")
}

fn directives(text: &str) -> Vec<(String, String)> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#') && !l.starts_with('['))
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

fn analyze_available() -> bool {
    Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// `unit` (a file of `systemd/`) carries every hardening directive of
/// `layoutd.service` with the same value, except networking, allows exactly
/// the address `families`, and `layoutd.target` wants it.
pub fn check_hardening_except_networking(unit: &str, families: &str) {
    let daemon = directives(&read("layoutd.service"));
    let side = directives(&read(unit));
    // What differs by design: the daemon's scheduling and state, its
    // description and command, and networking.
    let not_hardening = [
        "Description",
        "After",
        "ExecStart",
        "ExecReload",
        "CPUSchedulingPolicy",
        "CPUSchedulingPriority",
        "CPUSchedulingResetOnFork",
        "CPUWeight",
        "IOSchedulingClass",
        "IOSchedulingPriority",
        "StateDirectory",
        "StateDirectoryMode",
        "IPAddressDeny",
        "RestrictAddressFamilies",
    ];
    for (k, v) in daemon
        .iter()
        .filter(|(k, _)| !not_hardening.contains(&k.as_str()))
    {
        assert!(
            side.iter().any(|(bk, bv)| bk == k && bv == v),
            "{unit} lacks {k}={v} of layoutd.service"
        );
    }
    let allowed = side
        .iter()
        .find(|(k, _)| k == "RestrictAddressFamilies")
        .map(|(_, v)| v.clone())
        .unwrap_or_default();
    assert_eq!(allowed, families, "{unit}: RestrictAddressFamilies");
    let target = read("layoutd.target");
    assert!(
        target
            .lines()
            .any(|l| l.starts_with("Wants=") && l.contains(unit)),
        "layoutd.target does not pull {unit} in"
    );
}

/// `unit`, with its `/usr/bin/` command replaced by the built binary at
/// `binary`, passes `systemd-analyze verify` and has a `security` exposure
/// of at most 3.0. Skips with a message without systemd-analyze.
pub fn check_verify_and_exposure(unit: &str, installed: &str, binary: &str) {
    if !analyze_available() {
        println!("skipped: systemd-analyze is not installed");
        return;
    }
    let stem = unit.trim_end_matches(".service");
    let dir = std::env::temp_dir().join(format!("{stem}-unit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let copy = dir.join(unit);
    let text = read(unit).replace(installed, binary);
    std::fs::write(&copy, text).expect("unit copy");
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&copy)
        .output()
        .expect("systemd-analyze verify");
    let msg = String::from_utf8_lossy(&out.stderr);
    let problems: Vec<&str> = msg
        .lines()
        .filter(|l| !l.trim().is_empty())
        .filter(|l| !l.contains("Failed to resolve user") && !l.contains("Failed to resolve group"))
        .collect();
    assert!(problems.is_empty(), "{problems:#?}");
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=yes", "--no-pager"])
        .arg(&copy)
        .output()
        .expect("systemd-analyze security");
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or("no exposure line")
        .trim()
        .to_string();
    println!("{unit}: {line}");
    let level: f64 = line
        .split(':')
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(10.0);
    assert!(level <= 3.0, "exposure {level} above 3.0 ({line})");
    let _ = std::fs::remove_dir_all(&dir);
}
