//! The shipped config files parse, validate and agree with the code's
//! defaults; defaults round-trip; the live/restart diff.

use std::path::{Path, PathBuf};

use layoutd_config::{
    check_file, check_str, diff, known_keys, merge_live, reload::LIVE_KEYS, reload_class, Config,
    ErrorKind, Handedness, LidarModel, LogLevel, OnMalformed, PixelFormat, Process, Reload,
    ScanMode,
};

fn crate_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
}

#[test]
fn shipped_layoutd_toml_is_valid_and_equals_the_defaults() {
    let path = crate_file("layoutd.toml");
    let config = match check_file(&path) {
        Ok(c) => c,
        Err(e) => panic!("shipped config refused:\n{e}"),
    };
    // The shipped file names the shipped iceoryx2 config, next to it.
    assert_eq!(
        config.ipc.iceoryx2_config,
        Some(crate_file("iceoryx2.toml"))
    );
    let mut expected = Config::default();
    expected.ipc.iceoryx2_config = Some(crate_file("iceoryx2.toml"));
    assert_eq!(
        config, expected,
        "the shipped file documents other values than the code's defaults"
    );
}

#[test]
fn shipped_layoutd_toml_sets_every_key() {
    let text = std::fs::read_to_string(crate_file("layoutd.toml")).expect("shipped file readable");
    let table: toml::Table = toml::from_str(&text).expect("shipped file is TOML");
    let mut present = Vec::new();
    fn walk(t: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(sub) => walk(sub, &key, out),
                _ => out.push(key),
            }
        }
    }
    walk(&table, "", &mut present);
    present.sort();
    // replay.dataset has no default; the file shows it commented out.
    let expected: Vec<String> = known_keys()
        .into_iter()
        .filter(|k| k != "replay.dataset")
        .collect();
    assert_eq!(present, expected);
    assert!(
        text.contains("# dataset = "),
        "replay.dataset is shown commented out"
    );
    // Every key line is documented: a comment line precedes its block.
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') || l.starts_with('[') {
            continue;
        }
        let mut j = i;
        while j > 0 && !lines[j - 1].trim().starts_with('#') {
            let prev = lines[j - 1].trim();
            assert!(
                !prev.is_empty() && !prev.starts_with('['),
                "line {}: `{l}` has no comment above it",
                i + 1
            );
            j -= 1;
        }
        assert!(j > 0, "line {}: `{l}` has no comment above it", i + 1);
    }
}

#[test]
fn shipped_iceoryx2_toml_is_accepted_by_iceoryx2() {
    use iceoryx2::prelude::*;
    let path = crate_file("iceoryx2.toml");
    let fp = FilePath::new(path.to_string_lossy().as_bytes()).expect("short path");
    let config =
        iceoryx2::config::Config::from_file(&fp).expect("iceoryx2 accepts the shipped file");
    assert_eq!(
        config.global.root_path().to_string(),
        "/run/layoutd/iceoryx2/"
    );
    assert!(config.global.node.cleanup_dead_nodes_on_creation);
    assert!(config.global.node.cleanup_dead_nodes_on_destruction);
    assert!(config.global.service.cleanup_dead_nodes_on_open);
    // Everything else stays at iceoryx2's defaults.
    let defaults = iceoryx2::config::Config::default();
    assert_eq!(config.defaults, defaults.defaults);
    assert_eq!(config.global.prefix, defaults.global.prefix);
}

#[test]
fn defaults_round_trip() {
    let text = Config::default().to_toml_string();
    let back = check_str(&text, "defaults").expect("defaults are valid");
    assert_eq!(back, Config::default());

    // A config with every optional key set and every enum moved off its default.
    let mut c = Config::default();
    c.ipc.iceoryx2_config = Some("/etc/layoutd/iceoryx2.toml".into());
    c.ipc.root = "robot7/layoutd".into();
    c.log.level = LogLevel::Debug;
    c.rplidar.model = LidarModel::A3;
    c.rplidar.scan_mode = ScanMode::Named("Boost".into());
    c.camera.pixel_format = PixelFormat::Yuyv;
    c.replay.dataset = Some("/data/scene1".into());
    c.replay.on_malformed = OnMalformed::Stop;
    c.replay.r#loop = true;
    c.daemon.alignment.handedness = Handedness::Mirrored;
    c.daemon.keyframe.distance_m = 0.1;
    let back = check_str(&c.to_toml_string(), "custom").expect("valid");
    assert_eq!(back, c);
}

#[test]
fn an_empty_file_is_the_defaults() {
    assert_eq!(check_str("", "empty").expect("valid"), Config::default());
    assert_eq!(
        check_str("# only a comment\n[daemon]\n", "c").expect("valid"),
        Config::default()
    );
}

#[test]
fn enums_accept_any_case_and_typical_mode() {
    let c = check_str(
        "[camera]\npixel_format = \"mjpg\"\n[rplidar]\nmodel = \"A3\"\nscan_mode = \"Typical\"\n",
        "x",
    )
    .expect("valid");
    assert_eq!(c.camera.pixel_format, PixelFormat::Mjpg);
    assert_eq!(
        c.camera.pixel_format.fourcc_code(),
        u32::from_le_bytes(*b"MJPG")
    );
    assert_eq!(c.rplidar.model, LidarModel::A3);
    assert_eq!(c.rplidar.scan_mode, ScanMode::Typical);
    assert!(ScanMode::Named("Sensitivity".into()).matches("sensitivity\0\0"));
}

#[test]
fn relative_paths_resolve_against_the_file() {
    let dir = std::env::temp_dir().join(format!("layoutd-config-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let file = dir.join("robot.toml");
    std::fs::write(
        &file,
        "[ipc]\niceoryx2_config = \"iox.toml\"\n[replay]\ndataset = \"data/scene\"\n[daemon]\nstate_dir = \"/abs/state\"\n[camera]\ndevice = \"usb-cam-video-index0\"\n",
    )
    .expect("write temp config");
    let c = layoutd_config::load_file(&file).expect("valid");
    std::fs::remove_dir_all(&dir).expect("clean up");
    assert_eq!(c.ipc.iceoryx2_config, Some(dir.join("iox.toml")));
    assert_eq!(c.replay.dataset, Some(dir.join("data/scene")));
    assert_eq!(c.daemon.state_dir, PathBuf::from("/abs/state"));
    assert_eq!(
        c.camera.device_path(),
        PathBuf::from("/dev/v4l/by-id/usb-cam-video-index0")
    );
}

#[test]
fn overrides_are_validated_without_a_location() {
    let mut c = Config::default();
    c.rplidar.baud = 9600;
    let errors = c.validate("command line").expect_err("refused");
    assert_eq!(errors.len(), 1);
    let e = &errors.errors[0];
    assert_eq!(e.key.as_deref(), Some("rplidar.baud"));
    assert_eq!(e.location, None);
    assert_eq!(
        e.to_string(),
        "command line: rplidar.baud = 9600: must be one of 115200, 256000, 460800, 1000000 (RPLIDAR line rates)"
    );
    assert_eq!(e.kind, ErrorKind::InvalidValue);
}

#[test]
fn every_live_key_exists() {
    let keys = known_keys();
    for live in LIVE_KEYS {
        assert!(
            keys.iter()
                .any(|k| k == live || k.starts_with(&format!("{live}."))),
            "LIVE_KEYS names `{live}`, which is not a config key"
        );
    }
    assert_eq!(reload_class("daemon.keyframe.distance_m"), Reload::Live);
    assert_eq!(reload_class("daemon.keyframes"), Reload::Restart);
    assert_eq!(reload_class("daemon.state_dir"), Reload::Restart);
    assert_eq!(reload_class("ipc.root"), Reload::Restart);
}

#[test]
fn diff_says_which_changes_need_a_restart() {
    let old = Config::default();
    let mut new = old.clone();
    new.daemon.keyframe.distance_m = 0.12;
    new.daemon.alignment.ransac_iterations = 50;
    new.daemon.state_dir = "/srv/layoutd".into();
    new.rplidar.port = "/dev/serial/by-id/usb-lidar".into();
    new.ipc.iceoryx2_config = Some("/etc/layoutd/iceoryx2.toml".into());

    let d = diff(&old, &new);
    assert_eq!(
        d.changes.iter().map(|c| c.key.as_str()).collect::<Vec<_>>(),
        vec![
            "daemon.alignment.ransac_iterations",
            "daemon.keyframe.distance_m",
            "daemon.state_dir",
            "ipc.iceoryx2_config",
            "rplidar.port",
        ]
    );
    assert_eq!(
        d.live_keys(),
        vec![
            "daemon.alignment.ransac_iterations",
            "daemon.keyframe.distance_m"
        ]
    );
    assert!(d.needs_restart());
    let kf = &d.changes[1];
    assert_eq!(
        (kf.old.as_deref(), kf.new.as_deref()),
        (Some("0.15"), Some("0.12"))
    );
    let iox = &d.changes[3];
    assert_eq!(iox.old, None);
    assert_eq!(
        iox.to_string(),
        "ipc.iceoryx2_config: (unset) -> \"/etc/layoutd/iceoryx2.toml\" (needs a restart)"
    );

    let daemon = d.for_process(Process::Daemon);
    assert_eq!(
        daemon.restart_keys(),
        vec!["daemon.state_dir", "ipc.iceoryx2_config"]
    );
    let lidar = d.for_process(Process::RplidarDriver);
    assert_eq!(
        lidar.restart_keys(),
        vec!["ipc.iceoryx2_config", "rplidar.port"]
    );
    assert!(d.for_process(Process::CameraDriver).live_keys().is_empty());

    assert!(diff(&old, &old.clone()).is_empty());
}

#[test]
fn merge_live_takes_only_live_keys() {
    let current = Config::default();
    let mut reloaded = current.clone();
    reloaded.daemon.keyframe.distance_m = 0.12;
    reloaded.log.level = LogLevel::Debug;
    reloaded.daemon.queues.scans = 64;
    reloaded.camera.fps = 15;
    let merged = merge_live(&current, &reloaded).expect("valid mix");
    assert_eq!(merged.daemon.keyframe.distance_m, 0.12);
    assert_eq!(merged.log.level, LogLevel::Debug);
    assert_eq!(merged.daemon.queues.scans, 32, "restart-only key kept");
    assert_eq!(merged.camera.fps, 30, "restart-only key kept");
    assert!(diff(&merged, &reloaded).live_keys().is_empty());

    // A reload whose live part is invalid is refused.
    let mut bad = current.clone();
    bad.daemon.keyframe.distance_m = 3.0;
    let err = merge_live(&current, &bad).expect_err("refused");
    assert_eq!(
        err.errors[0].key.as_deref(),
        Some("daemon.keyframe.distance_m")
    );
}

#[test]
fn a_required_key_of_the_wrong_type_is_not_also_missing() {
    let text = "[daemon]\nintrinsics = { fx = \"a\", fy = 1.0, cx = 1.0, cy = 1.0, width = 2, height = 2 }\n";
    let errors = check_str(text, "t").expect_err("refused");
    assert_eq!(errors.len(), 1, "{errors}");
    let e = &errors.errors[0];
    assert_eq!(e.kind, ErrorKind::WrongType);
    assert_eq!(e.key.as_deref(), Some("daemon.intrinsics.fx"));
    assert_eq!(e.location.map(|l| (l.line, l.column)), Some((2, 16)));
}

#[test]
fn dotted_and_inline_keys_are_located() {
    let text = "[daemon]\nkeyframe.distance_m = 2.0\nqueues = { scans = 0 }\n";
    let errors = check_str(text, "t").expect_err("refused");
    let got: Vec<_> = errors
        .iter()
        .map(|e| {
            (
                e.key.clone().unwrap_or_default(),
                e.location.map(|l| (l.line, l.column)),
            )
        })
        .collect();
    assert_eq!(
        got,
        vec![
            ("daemon.keyframe.distance_m".to_string(), Some((2, 10))),
            ("daemon.queues.scans".to_string(), Some((3, 12))),
        ]
    );
}

/// The shipped iceoryx2 config's only change, a root path outside /tmp,
/// works: iceoryx2 creates the missing directories and puts its node files
/// there. (Checked in a scratch directory, with the shipped file's text.)
#[test]
fn iceoryx2_root_path_is_created_and_used() {
    use iceoryx2::prelude::*;
    let dir = std::env::temp_dir().join(format!("layoutd-iox-root-{}", std::process::id()));
    let root = dir.join("run/layoutd/iceoryx2/");
    let shipped = std::fs::read_to_string(crate_file("iceoryx2.toml")).expect("readable");
    let text = shipped.replace(
        "\"/run/layoutd/iceoryx2/\"",
        &format!("\"{}/\"", root.display()),
    );
    assert_ne!(text, shipped, "the shipped root path was substituted");
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let file = dir.join("iceoryx2.toml");
    std::fs::write(&file, text).expect("write");
    let fp = FilePath::new(file.to_string_lossy().as_bytes()).expect("short path");
    let config = iceoryx2::config::Config::from_file(&fp).expect("accepted");
    {
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .expect("node created under the moved root");
        let nodes = root.join("nodes");
        assert!(
            nodes.is_dir(),
            "iceoryx2 did not create {}",
            nodes.display()
        );
        drop(node);
    }
    std::fs::remove_dir_all(&dir).expect("clean up");
}
