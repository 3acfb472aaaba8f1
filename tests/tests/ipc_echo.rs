//! `layoutctl echo --json --count N` against a publisher in another process
//! prints N JSON lines; `layoutctl services` lists the services and nodes.

use std::time::Duration;

use layoutd_tests::{unique_root, Peer};

const PEER: &str = env!("CARGO_BIN_EXE_ipc-peer");
const LAYOUTCTL: &str = env!("CARGO_BIN_EXE_layoutctl-test");
const T: Duration = Duration::from_secs(15);

#[test]
fn echo_prints_n_json_lines() -> anyhow::Result<()> {
    let root = unique_root("echo");
    let mut publisher = Peer::spawn("publisher", PEER, &["peer", &root])?;
    publisher.expect("READY", T)?;
    let mut echo = Peer::spawn(
        "layoutctl echo",
        LAYOUTCTL,
        &[
            "echo",
            "pose",
            "--json",
            "--count",
            "3",
            "--root",
            &root,
            "--timeout",
            "15",
        ],
    )?;
    // Readiness: echo says on stderr when its subscriber exists.
    echo.expect_stderr("listening on", T)?;
    for seq in 1..=4 {
        publisher.send(&format!("pose {seq}"))?;
        publisher.expect("SENT pose", T)?;
    }
    let lines = echo.remaining_stdout(T)?;
    assert_eq!(lines.len(), 3, "{lines:?}");
    for (i, line) in lines.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line)?;
        assert_eq!(v["topic"], "pose");
        assert_eq!(v["keyframe_id"], i as u64 + 1);
        assert_eq!(v["lidar_pose"][1], 0.5);
    }
    assert!(echo.finish(T)?.success());
    assert!(publisher.finish(T)?.success());
    Ok(())
}

#[test]
fn echo_frame_prints_header_and_checksum_not_pixels() -> anyhow::Result<()> {
    let root = unique_root("echo-frame");
    let mut publisher = Peer::spawn("publisher", PEER, &["peer", &root])?;
    publisher.expect("READY", T)?;
    let mut echo = Peer::spawn(
        "layoutctl echo",
        LAYOUTCTL,
        &[
            "echo",
            "frame",
            "--json",
            "--count",
            "1",
            "--root",
            &root,
            "--timeout",
            "15",
        ],
    )?;
    echo.expect_stderr("listening on", T)?;
    publisher.send("frame 640 480 5 1")?;
    let sent = publisher.expect("SENT frame", T)?;
    let lines = echo.remaining_stdout(T)?;
    assert_eq!(lines.len(), 1, "{lines:?}");
    let v: serde_json::Value = serde_json::from_str(&lines[0])?;
    assert_eq!(
        (v["width"].as_u64(), v["height"].as_u64()),
        (Some(640), Some(480))
    );
    assert_eq!(v["fourcc"], "GREY");
    let fnv = v["fnv1a64"].as_str().unwrap_or_default().to_string();
    assert!(sent.contains(&fnv) && fnv.len() == 16, "{sent} vs {fnv}");
    assert!(lines[0].len() < 1024, "pixels must not be printed");
    assert!(echo.finish(T)?.success());
    assert!(publisher.finish(T)?.success());
    Ok(())
}

#[test]
fn echo_times_out_with_exit_code_1() -> anyhow::Result<()> {
    let root = unique_root("echo-timeout");
    let out = std::process::Command::new(LAYOUTCTL)
        .args([
            "echo",
            "scan",
            "--count",
            "1",
            "--root",
            &root,
            "--timeout",
            "0.3",
        ])
        .output()?;
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no message on"));
    Ok(())
}

#[test]
fn services_lists_topics_and_nodes() -> anyhow::Result<()> {
    let root = unique_root("services");
    let mut publisher = Peer::spawn("publisher", PEER, &["peer", &root])?;
    publisher.expect("READY", T)?;
    let out = std::process::Command::new(LAYOUTCTL)
        .args(["services", "--json", "--root", &root])
        .output()?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let services = v["services"].as_array().cloned().unwrap_or_default();
    let scan = format!("{root}/scan");
    let pubsub = services
        .iter()
        .find(|s| s["name"] == scan.as_str() && s["pattern"] == "publish-subscribe")
        .ok_or_else(|| anyhow::anyhow!("no {scan} in {services:?}"))?;
    assert_eq!(
        pubsub["schema"],
        layoutd_ipc::SCHEMA_VERSION.to_string().as_str()
    );
    let pid = publisher.pid() as i64;
    assert!(pubsub["nodes"]
        .as_array()
        .is_some_and(|n| n.iter().any(|n| n["pid"] == pid && n["state"] == "alive")));
    assert!(services
        .iter()
        .any(|s| s["name"] == scan.as_str() && s["pattern"] == "event"));
    assert!(publisher.finish(T)?.success());
    Ok(())
}

#[test]
fn config_check_reports_every_error() -> anyhow::Result<()> {
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/layoutd.toml");
    if std::path::Path::new(shipped).exists() {
        let out = std::process::Command::new(LAYOUTCTL)
            .args(["config", "check", shipped])
            .output()?;
        assert!(
            out.status.success(),
            "shipped config refused: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let dir = std::env::temp_dir().join(format!("layoutd-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[ipc]\nroott = \"x\"\n")?;
    let out = std::process::Command::new(LAYOUTCTL)
        .args(["config", "check"])
        .arg(&bad)
        .output()?;
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("roott"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(dir);
    Ok(())
}
