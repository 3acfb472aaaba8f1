//! `systemd/layoutd-viz.service`: passes `systemd-analyze verify`, keeps a
//! low `systemd-analyze security` exposure, is part of `layoutd.target`,
//! and carries every hardening directive of `layoutd.service` with the same
//! value, except the networking ones (the viewer listens on TCP). Skips
//! with a message when systemd-analyze is not installed.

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

#[test]
fn the_unit_has_the_daemons_hardening_except_networking() {
    let daemon = directives(&read("layoutd.service"));
    let viz = directives(&read("layoutd-viz.service"));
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
            viz.iter().any(|(bk, bv)| bk == k && bv == v),
            "layoutd-viz.service lacks {k}={v} of layoutd.service"
        );
    }
    let families = viz
        .iter()
        .find(|(k, _)| k == "RestrictAddressFamilies")
        .map(|(_, v)| v.clone())
        .unwrap_or_default();
    assert_eq!(families, "AF_UNIX AF_INET AF_INET6");
    let target = read("layoutd.target");
    assert!(
        target
            .lines()
            .any(|l| l.starts_with("Wants=") && l.contains("layoutd-viz.service")),
        "layoutd.target does not pull the viewer in"
    );
}

#[test]
fn the_unit_verifies_and_reports_its_exposure() {
    if !analyze_available() {
        println!("skipped: systemd-analyze is not installed");
        return;
    }
    let dir = std::env::temp_dir().join(format!("layoutd-viz-unit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let unit = dir.join("layoutd-viz.service");
    let text = read("layoutd-viz.service")
        .replace("/usr/bin/layoutd-viz", env!("CARGO_BIN_EXE_layoutd-viz"));
    std::fs::write(&unit, text).expect("unit copy");
    let out = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&unit)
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
        .arg(&unit)
        .output()
        .expect("systemd-analyze security");
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or("no exposure line")
        .trim()
        .to_string();
    println!("layoutd-viz.service: {line}");
    let level: f64 = line
        .split(':')
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(10.0);
    assert!(level <= 3.0, "exposure {level} above 3.0 ({line})");
    let _ = std::fs::remove_dir_all(&dir);
}
