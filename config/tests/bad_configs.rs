//! Every file in tests/bad/ is refused, with the expected key path, line and
//! message.

use std::path::{Path, PathBuf};

use layoutd_config::{check_file, load_file, ErrorKind};

fn bad_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bad")
}

/// What a bad file must be refused with (its first, or only, problem).
struct Case {
    file: &'static str,
    kind: fn(&ErrorKind) -> bool,
    key: Option<&'static str>,
    line: usize,
    column: usize,
    /// Substrings of the displayed message.
    says: &'static [&'static str],
}

fn unknown(k: &ErrorKind) -> bool {
    matches!(k, ErrorKind::UnknownKey { .. })
}

const CASES: &[Case] = &[
    Case {
        file: "unknown_key.toml",
        kind: unknown,
        key: Some("daemon.keyframe.distanse_m"),
        line: 3,
        column: 1,
        says: &["unknown key; did you mean `distance_m`?"],
    },
    Case {
        file: "key_in_wrong_table.toml",
        kind: unknown,
        key: Some("daemon.distance_m"),
        line: 4,
        column: 1,
        says: &["did you mean `daemon.keyframe.distance_m`", "belongs in [daemon.keyframe]"],
    },
    Case {
        file: "out_of_range.toml",
        kind: |k| *k == ErrorKind::OutOfRange,
        key: Some("daemon.keyframe.distance_m"),
        line: 3,
        column: 1,
        says: &["daemon.keyframe.distance_m = 0.01: must be within 0.05..=1.0 m"],
    },
    Case {
        file: "wrong_type.toml",
        kind: |k| *k == ErrorKind::WrongType,
        key: Some("rplidar.baud"),
        line: 4,
        column: 1,
        says: &["rplidar.baud = \"fast\": wrong type: expected a non-negative integer, found a string"],
    },
    Case {
        file: "bad_enum.toml",
        kind: |k| *k == ErrorKind::InvalidValue,
        key: Some("rplidar.model"),
        line: 3,
        column: 1,
        says: &["rplidar.model = \"a4\": must be one of \"auto\", \"a1\", \"a2\", \"a3\", \"c1\", \"s1\", \"s2\", \"s3\""],
    },
    Case {
        file: "bad_pixel_format.toml",
        kind: |k| *k == ErrorKind::InvalidValue,
        key: Some("camera.pixel_format"),
        line: 4,
        column: 1,
        says: &["camera.pixel_format = \"RGB3\": must be one of \"GREY\", \"YUYV\", \"MJPG\""],
    },
    Case {
        file: "zero_buffers.toml",
        kind: |k| *k == ErrorKind::OutOfRange,
        key: Some("camera.buffer_count"),
        line: 3,
        column: 1,
        says: &["camera.buffer_count = 0: must be within 2..=32 buffers"],
    },
    Case {
        file: "negative_speed.toml",
        kind: |k| *k == ErrorKind::OutOfRange,
        key: Some("replay.speed"),
        line: 3,
        column: 1,
        says: &["replay.speed = -2.0: must be greater than 0 and at most 1000.0 x real time"],
    },
    Case {
        file: "baud_not_allowed.toml",
        kind: |k| *k == ErrorKind::InvalidValue,
        key: Some("rplidar.baud"),
        line: 3,
        column: 1,
        says: &["rplidar.baud = 9600: must be one of 115200, 256000, 460800, 1000000"],
    },
    Case {
        file: "baud_wrong_for_model.toml",
        kind: |k| *k == ErrorKind::Inconsistent,
        key: Some("rplidar.baud"),
        line: 4,
        column: 1,
        says: &["rplidar.baud = 115200: model \"a3\" talks at 256000 baud"],
    },
    Case {
        file: "missing_key.toml",
        kind: |k| *k == ErrorKind::MissingKey,
        key: Some("daemon.intrinsics.cy"),
        line: 5,
        column: 1,
        says: &["[daemon.intrinsics] must set `cy`"],
    },
    Case {
        file: "duplicate_key.toml",
        kind: |k| *k == ErrorKind::DuplicateKey,
        key: Some("daemon.keyframe.distance_m"),
        line: 5,
        column: 1,
        says: &["duplicate key: already defined on line 3"],
    },
    Case {
        file: "syntax_error.toml",
        kind: |k| *k == ErrorKind::Syntax,
        key: None,
        line: 3,
        column: 14,
        says: &["TOML syntax error: string values must be quoted"],
    },
    Case {
        file: "integer_too_large.toml",
        kind: |k| *k == ErrorKind::OutOfRange,
        key: Some("rplidar.min_quality"),
        line: 3,
        column: 1,
        says: &["rplidar.min_quality = 300: must be an integer within 0..=255"],
    },
    Case {
        file: "not_a_table.toml",
        kind: |k| *k == ErrorKind::WrongType,
        key: Some("daemon"),
        line: 2,
        column: 1,
        says: &["daemon = 5: wrong type: expected a table, found an integer"],
    },
    Case {
        file: "bad_service_root.toml",
        kind: |k| *k == ErrorKind::InvalidValue,
        key: Some("ipc.root"),
        line: 3,
        column: 1,
        says: &["ipc.root = \"lay out//x\": must be 1..=200 bytes of `/`-separated, non-empty segments"],
    },
    Case {
        file: "yuyv_odd_width.toml",
        kind: |k| *k == ErrorKind::Inconsistent,
        key: Some("camera.width"),
        line: 4,
        column: 1,
        says: &["camera.width = 1279: must be even for YUYV"],
    },
    Case {
        file: "bridge_router_without_listen.toml",
        kind: |k| *k == ErrorKind::Inconsistent,
        key: Some("bridge.listen"),
        line: 4,
        column: 1,
        says: &["bridge.listen = []: mode = \"router\" needs an endpoint to listen on"],
    },
    Case {
        file: "frame_slice_too_small.toml",
        kind: |k| *k == ErrorKind::Inconsistent,
        key: Some("camera.max_frame_bytes"),
        line: 5,
        column: 1,
        says: &["camera.max_frame_bytes = 1000000: must be at least width * height = 1920 * 1080 = 2073600 bytes"],
    },
    Case {
        file: "backoff_inverted.toml",
        kind: |k| *k == ErrorKind::Inconsistent,
        key: Some("rplidar.reconnect.max_s"),
        line: 4,
        column: 1,
        says: &["rplidar.reconnect.max_s = 0.5: must be at least initial_s (2.0 s)"],
    },
    Case {
        file: "relative_port.toml",
        kind: |k| *k == ErrorKind::InvalidValue,
        key: Some("rplidar.port"),
        line: 3,
        column: 1,
        says: &["rplidar.port = \"ttyUSB0\": must be an absolute path"],
    },
    Case {
        file: "nan_value.toml",
        kind: |k| *k == ErrorKind::OutOfRange,
        key: Some("daemon.pairing.tolerance_s"),
        line: 3,
        column: 1,
        says: &["daemon.pairing.tolerance_s = nan: must be within 0.001..=0.5 s"],
    },
    Case {
        file: "bad_handedness.toml",
        kind: |k| *k == ErrorKind::InvalidValue,
        key: Some("daemon.alignment.handedness"),
        line: 3,
        column: 1,
        says: &["must be one of \"auto\", \"upright\", \"mirrored\""],
    },
    Case {
        file: "viz_bind_with_port.toml",
        kind: |k| *k == ErrorKind::InvalidValue,
        key: Some("viz.bind"),
        line: 3,
        column: 1,
        says: &["viz.bind = \"localhost:8765\": must be an IP address without a port"],
    },
];

#[test]
fn every_bad_file_is_refused_as_expected() {
    let mut failures = Vec::new();
    for case in CASES {
        let path = bad_dir().join(case.file);
        let err = match load_file(&path) {
            Ok(_) => {
                failures.push(format!("{}: accepted", case.file));
                continue;
            }
            Err(e) => e,
        };
        let shown = err.to_string();
        let loc = err.location.map(|l| (l.line, l.column));
        let ok = (case.kind)(&err.kind)
            && err.key.as_deref() == case.key
            && loc == Some((case.line, case.column))
            && case.says.iter().all(|s| shown.contains(s))
            && shown.starts_with(&format!(
                "{}:{}:{}: ",
                path.display(),
                case.line,
                case.column
            ));
        if !ok {
            failures.push(format!(
                "{}: got kind {:?}, key {:?}, location {:?}, message\n    {shown}",
                case.file, err.kind, err.key, loc
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_file_in_the_bad_folder_has_a_case() {
    let mut files: Vec<String> = std::fs::read_dir(bad_dir())
        .expect("tests/bad exists")
        .map(|e| {
            e.expect("readable entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .filter(|n| n.ends_with(".toml") && n != "many_problems.toml")
        .collect();
    files.sort();
    let mut named: Vec<String> = CASES.iter().map(|c| c.file.to_string()).collect();
    named.sort();
    assert_eq!(files, named);
    assert!(CASES.len() >= 10);
}

#[test]
fn unknown_key_carries_its_suggestion() {
    let err = load_file(bad_dir().join("unknown_key.toml")).expect_err("refused");
    assert_eq!(
        err.kind,
        ErrorKind::UnknownKey {
            suggestion: Some("daemon.keyframe.distance_m".into())
        }
    );
    let err = load_file(bad_dir().join("bad_handedness.toml")).expect_err("refused");
    assert!(!err.message.contains("did you mean"), "{err}");
}

#[test]
fn check_reports_every_problem_in_file_order() {
    let path = bad_dir().join("many_problems.toml");
    let errors = check_file(&path).expect_err("refused");
    let got: Vec<(usize, &str)> = errors
        .iter()
        .map(|e| {
            (
                e.location.map_or(0, |l| l.line),
                e.key.as_deref().unwrap_or(""),
            )
        })
        .collect();
    assert_eq!(
        got,
        vec![
            (3, "rplidar.baud"),
            (4, "rplidar.motor_pwm"),
            (5, "rplidar.sacn_mode"),
            (8, "camera.buffer_count"),
            (9, "camera.fps"),
            (12, "daemon.keyframe.distance_m"),
        ],
        "{errors}"
    );
    assert_eq!(
        errors.errors[2].kind,
        ErrorKind::UnknownKey {
            suggestion: Some("rplidar.scan_mode".into())
        }
    );
    assert_eq!(errors.errors[4].kind, ErrorKind::WrongType);
    let text = errors.to_string();
    assert_eq!(text.lines().count(), 6, "{text}");
    assert!(
        text.contains("rplidar.motor_pwm = 2000: must be within 0..=1023"),
        "{text}"
    );

    // The single-error entry point gives the first and counts the rest.
    let first = load_file(&path).expect_err("refused");
    assert_eq!(first.key.as_deref(), Some("rplidar.baud"));
    assert_eq!(first.further, 5);
    assert!(
        first.to_string().ends_with("(and 5 more problems)"),
        "{first}"
    );
}

#[test]
fn unreadable_file_is_an_io_error() {
    let err = load_file(bad_dir().join("no-such-file.toml")).expect_err("refused");
    assert_eq!(err.kind, ErrorKind::Io);
    assert!(
        err.to_string().contains("cannot read the config file"),
        "{err}"
    );
}

/// A negative integer is reported against the key's documented range (what
/// its validation allows), not the type's `0..=4294967295`.
#[test]
fn negative_integer_gets_the_documented_range() {
    let e = layoutd_config::from_str("[camera]\nfps = -5\n", "neg.toml").expect_err("refused");
    let text = e.to_string();
    assert_eq!(e.kind, ErrorKind::OutOfRange);
    assert!(
        text.contains("camera.fps = -5: must be within 1..=240 frames/s"),
        "{text}"
    );
    assert!(!text.contains("4294967295"), "{text}");
    let e = layoutd_config::from_str("[daemon.queues]\nkeyframes = -1\n", "neg.toml")
        .expect_err("refused");
    assert!(e.to_string().contains("must be within 1..=4096"), "{e}");
}

/// A huge value is cut in the message: its start, an ellipsis and its length.
#[test]
fn huge_value_is_cut_in_the_error() {
    let big = "x".repeat(1 << 20);
    for text in [
        format!("[ipc]\nroot = \"{big}\"\n"),
        format!("[camera]\npixel_format = \"{big}\"\n"),
        format!("[camera]\nfps = \"{big}\"\n"),
    ] {
        let errors = layoutd_config::check_str(&text, "big.toml").expect_err("refused");
        let shown = errors.to_string();
        assert!(
            shown.len() < 1000,
            "{} bytes: {}",
            shown.len(),
            &shown[..200]
        );
        assert!(shown.contains("..."), "{shown}");
    }
    let errors = layoutd_config::check_str(&format!("[ipc]\nroot = \"{big}\"\n"), "big.toml")
        .expect_err("refused");
    assert!(errors.to_string().contains("bytes)"), "{errors}");
}
