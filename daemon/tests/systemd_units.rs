//! The shipped systemd units pass `systemd-analyze verify`, and their
//! `systemd-analyze security` exposure is reported (and kept low). The
//! scheduling directives that keep the pose path on time under load
//! (docs/design.md §2.4) are there, consistent with the hardening, and cost
//! no exposure: the units are scored with and without them.
//!
//! The units name /usr/bin/...; the test verifies copies whose ExecStart
//! points at the binaries this build produced. Skips with a message when
//! systemd-analyze is not installed.

use std::path::{Path, PathBuf};
use std::process::Command;

const UNITS: [&str; 3] = [
    "layoutd.service",
    "layoutd-rplidar.service",
    "layoutd-camera.service",
];

fn analyze_available() -> bool {
    Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// Copies of the units in a folder of the test's own (`tag`): the tests
/// run in parallel.
fn prepared_units(tag: &str) -> (PathBuf, Vec<PathBuf>) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd");
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_layoutd"))
        .parent()
        .expect("binary directory")
        .to_path_buf();
    let dir = std::env::temp_dir().join(format!("layoutd-units-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let mut out = Vec::new();
    for name in UNITS.iter().chain(["layoutd.target"].iter()) {
        let text = std::fs::read_to_string(src.join(name)).expect("unit file");
        // The drivers' binaries live in the same target directory.
        let text = text.replace("/usr/bin/", &format!("{}/", bin_dir.display()));
        let p = dir.join(name);
        std::fs::write(&p, text).expect("write unit");
        out.push(p);
    }
    (dir, out)
}

#[test]
fn units_verify_and_report_exposure() {
    if !analyze_available() {
        println!("skipped: systemd-analyze is not installed");
        return;
    }
    let (dir, units) = prepared_units("verify");
    for u in &units {
        let exe_missing = std::fs::read_to_string(u)
            .expect("unit")
            .lines()
            .filter_map(|l| l.strip_prefix("ExecStart="))
            .filter_map(|l| l.split_whitespace().next())
            .any(|exe| !Path::new(exe).exists());
        let out = Command::new("systemd-analyze")
            .args(["verify", "--man=no"])
            .arg(u)
            .output()
            .expect("run systemd-analyze verify");
        let msg = String::from_utf8_lossy(&out.stderr);
        // Lines about the host (no layoutd user on a build machine) or a
        // binary that this build did not produce are not the unit's fault.
        let problems: Vec<&str> = msg
            .lines()
            .filter(|l| !l.trim().is_empty())
            .filter(|l| !(exe_missing && l.contains("is not executable")))
            .filter(|l| {
                !l.contains("Failed to resolve user") && !l.contains("Failed to resolve group")
            })
            .collect();
        assert!(problems.is_empty(), "{}: {problems:#?}", u.display());
    }
    for name in UNITS {
        let out = Command::new("systemd-analyze")
            .args(["security", "--offline=yes", "--no-pager"])
            .arg(dir.join(name))
            .output()
            .expect("run systemd-analyze security");
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text
            .lines()
            .find(|l| l.contains("Overall exposure level"))
            .unwrap_or("no exposure line")
            .trim()
            .to_string();
        println!("{name}: {line}");
        let level: f64 = line
            .split(':')
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(10.0);
        assert!(
            level <= 3.0,
            "{name}: exposure {level} is above 3.0 ({line})"
        );
    }
}

/// A unit's `Key=value` lines.
fn directives(text: &str) -> Vec<(String, String)> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
        .collect()
}

/// The directives of the pose path's scheduling.
const SCHEDULING: [&str; 7] = [
    "CPUSchedulingPolicy",
    "CPUSchedulingPriority",
    "CPUSchedulingResetOnFork",
    "CPUWeight",
    "Nice",
    "IOSchedulingClass",
    "IOSchedulingPriority",
];

#[test]
fn units_schedule_the_pose_path() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd");
    let read = |name: &str| {
        let text = std::fs::read_to_string(src.join(name)).expect("unit file");
        directives(&text)
    };
    let get = |d: &[(String, String)], key: &str| {
        d.iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.clone())
            .unwrap_or_default()
    };
    // The daemon and the LiDAR driver run real-time FIFO, set by systemd
    // before the start, so RestrictRealtime=yes (which refuses a process
    // raising itself) stays on and no capability is needed; the driver,
    // a few microseconds per packet, above the daemon.
    let daemon = read("layoutd.service");
    let lidar = read("layoutd-rplidar.service");
    for (name, d, prio) in [("layoutd", &daemon, 10), ("rplidar", &lidar, 11)] {
        assert_eq!(get(d, "CPUSchedulingPolicy"), "fifo", "{name}");
        assert_eq!(get(d, "CPUSchedulingPriority"), prio.to_string(), "{name}");
        assert_eq!(get(d, "CPUSchedulingResetOnFork"), "yes", "{name}");
        assert_eq!(get(d, "RestrictRealtime"), "yes", "{name}");
        assert_eq!(get(d, "IOSchedulingClass"), "best-effort", "{name}");
        assert!(
            get(d, "CPUWeight").parse::<u32>().is_ok_and(|w| w > 100),
            "{name}"
        );
        assert!(
            get(d, "LimitRTPRIO").is_empty(),
            "{name}: not needed with the unit's policy"
        );
    }
    // The camera decodes MJPG: normal priority, a better nice and weight.
    let camera = read("layoutd-camera.service");
    assert!(get(&camera, "CPUSchedulingPolicy").is_empty());
    assert!(get(&camera, "Nice").parse::<i32>().is_ok_and(|n| n < 0));
    // The daemon does not try to raise itself under a unit that refuses it.
    let config = layoutd_config::Config::default();
    assert_eq!(config.daemon.scheduling.pose_priority, 0);
}

#[test]
fn scheduling_costs_no_exposure() {
    if !analyze_available() {
        println!("skipped: systemd-analyze is not installed");
        return;
    }
    let (dir, _) = prepared_units("exposure");
    let exposure = |path: &Path| -> f64 {
        let out = Command::new("systemd-analyze")
            .args(["security", "--offline=yes", "--no-pager"])
            .arg(path)
            .output()
            .expect("run systemd-analyze security");
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .find(|l| l.contains("Overall exposure level"))
            .and_then(|l| l.split(':').nth(1))
            .and_then(|r| r.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .expect("an exposure line")
    };
    for name in UNITS {
        let with = dir.join(name);
        let text = std::fs::read_to_string(&with).expect("unit");
        let stripped: String = text
            .lines()
            .filter(|l| {
                !SCHEDULING
                    .iter()
                    .any(|k| l.trim_start().starts_with(&format!("{k}=")))
            })
            .map(|l| format!("{l}\n"))
            .collect();
        let without = dir.join(format!("plain-{name}"));
        std::fs::write(&without, stripped).expect("write");
        let (a, b) = (exposure(&with), exposure(&without));
        println!("{name}: exposure {a} with the scheduling directives, {b} without");
        assert_eq!(
            a, b,
            "{name}: the scheduling directives changed the exposure"
        );
    }
}
