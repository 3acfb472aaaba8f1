//! Bad scenario files are refused with the file, the line and the key.

mod common;

use common::{box_room, CLEAN_CAMERA, CLEAN_LIDAR, POSES};
use layoutd_sim::{Scenario, ScenarioError};

fn good() -> String {
    box_room(CLEAN_LIDAR, CLEAN_CAMERA, POSES)
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .expect("needle present")
        + 1
}

fn err(text: &str) -> ScenarioError {
    Scenario::from_toml_str("bad.toml", text).expect_err("must be refused")
}

#[test]
fn good_file_is_accepted() {
    Scenario::from_toml_str("good.toml", &good()).expect("valid");
}

#[test]
fn syntax_error_is_located() {
    let text = good().replace("wall_height_m = 2.5", "wall_height_m = = 2.5");
    match err(&text) {
        ScenarioError::Parse { file, line, .. } => {
            assert_eq!(file, "bad.toml");
            assert_eq!(line, line_of(&text, "wall_height_m"));
        }
        e => panic!("{e}"),
    }
}

#[test]
fn unknown_key_is_named() {
    let text = good().replace("tilt_deg = 0.0", "tilt_degs = 0.0");
    let e = err(&text);
    let msg = e.to_string();
    assert!(msg.contains("tilt_degs"), "{msg}");
    match e {
        ScenarioError::Parse { line, key, .. } => {
            assert_eq!(line, line_of(&text, "tilt_degs"));
            assert_eq!(key, "camera.tilt_degs");
        }
        e => panic!("{e}"),
    }
}

#[test]
fn wrong_type_is_located() {
    let text = good().replace("samples_per_rev = 720", "samples_per_rev = \"many\"");
    match err(&text) {
        ScenarioError::Parse { line, key, .. } => {
            assert_eq!(line, line_of(&text, "samples_per_rev"));
            assert_eq!(key, "lidar.samples_per_rev");
        }
        e => panic!("{e}"),
    }
}

#[test]
fn bad_values_are_located() {
    let cases = [
        (
            "samples_per_rev = 720",
            "samples_per_rev = 3",
            "lidar.samples_per_rev",
            "samples_per_rev",
        ),
        (
            "height_m = 0.3",
            "height_m = 3.0",
            "lidar.height_m",
            "height_m = 3.0",
        ),
        (
            "closed = true",
            "closed = true\nopenings = [{ segment = 9, from_m = 0.0, to_m = 1.0 }]",
            "world.walls[0].openings",
            "openings",
        ),
        (
            "closed = true",
            "closed = true\nopenings = [{ segment = 1, from_m = 3.0, to_m = 5.0 }]",
            "world.walls[0].openings",
            "openings",
        ),
        (
            "brightness = 0.9",
            "brightness = 1.9",
            "world.wall_material.brightness",
            "wall_material",
        ),
        (
            "height_m = 1.0",
            "height_m = -1.0",
            "camera.height_m",
            "height_m = -1.0",
        ),
    ];
    for (from, to, key, needle) in cases {
        let text = good().replacen(from, to, 1);
        match err(&text) {
            ScenarioError::Invalid {
                file,
                line,
                key: k,
                message,
            } => {
                assert_eq!(file, "bad.toml");
                assert_eq!(k, key, "{message}");
                assert_eq!(line, line_of(&text, needle), "{key}: {message}");
            }
            e => panic!("{to}: {e}"),
        }
    }
}

#[test]
fn trajectory_needs_exactly_one_path() {
    let text = good().replace(POSES, "speed_mps = 0.3");
    match err(&text) {
        ScenarioError::Invalid { key, line, .. } => {
            assert_eq!(key, "trajectory");
            assert_eq!(line, line_of(&text, "[trajectory]"));
        }
        e => panic!("{e}"),
    }
}

#[test]
fn missing_file_and_unknown_builtin() {
    let e =
        Scenario::from_toml_file(std::path::Path::new("/nonexistent/x.toml")).expect_err("no file");
    assert!(e.to_string().contains("/nonexistent/x.toml"));
    let e = Scenario::builtin("nope").expect_err("no builtin");
    assert!(e.to_string().contains("room"), "{e}");
}
