//! The shipped systemd units pass `systemd-analyze verify`, and their
//! `systemd-analyze security` exposure is reported (and kept low).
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

fn prepared_units() -> (PathBuf, Vec<PathBuf>) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../systemd");
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_layoutd"))
        .parent()
        .expect("binary directory")
        .to_path_buf();
    let dir = std::env::temp_dir().join(format!("layoutd-units-{}", std::process::id()));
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
    let (dir, units) = prepared_units();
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
