//! The alignment sweep in CI (docs/design.md §9.4): a small sweep of
//! random worlds and mounts at reduced resolution through the whole offline
//! engine, asserting what must always hold whatever the world:
//! - no false-valid keyframe in any draw (usable but more than 1 deg, 6 cm
//!   or 3 cm off, or of the wrong handedness; counted from the second
//!   keyframe after a knock);
//! - no draw ever usable with the wrong LiDAR handedness;
//! - the generator is deterministic (same seed, same draws) and its draws
//!   are valid scenario files that replay as they ran;
//! - the table is produced and its figures are consistent.
//!
//! How fast the alignment comes (the shares of the table) is what the full
//! sweep (`make sweep`) reports; it is not asserted here.
//!
//! The sweep runs at the simulator's 1920x1080: the engine's vision is tuned
//! in pixels of that camera, and at 480x270 it finds no KLT tracks at all,
//! so a reduced-resolution sweep would never become usable and its
//! invariants would hold without being tested.

mod common;

use layoutd_sim::scenario::Scenario;
use layoutd_sim::simulator::Simulator;
use layoutd_sim::sweep::{self, draw, draw_seed, GenerateOptions, SweepOptions};

/// The CI sweep's seed and size.
const SEED: u64 = 2026;
const DRAWS: usize = 8;

fn ci_options() -> GenerateOptions {
    GenerateOptions {
        image_width: 480,
        supersample: 1,
        max_keyframes: 90,
    }
}

#[test]
fn the_generator_is_deterministic_and_its_draws_are_valid_files() {
    let opts = ci_options();
    let dir = common::scratch("sweep-draws");
    std::fs::create_dir_all(&dir).expect("scratch dir");
    for i in 0..DRAWS {
        let s = draw_seed(SEED, i);
        let a = draw(s, i, &opts).expect("draw");
        let b = draw(s, i, &opts).expect("draw again");
        assert_eq!(a.scenario.source_text, b.scenario.source_text, "draw {i}");
        assert_eq!(a.facts, b.facts, "draw {i}");
        assert_ne!(s, draw_seed(SEED + 1, i));
        // The mount and the knocks are in the practical range of docs/design.md §9.4.
        let f = &a.facts;
        assert!((0.0..=35.0).contains(&f.tilt_deg), "{f:?}");
        assert!(f.yaw_deg.abs() <= 45.0 && f.roll_deg.abs() <= 5.0, "{f:?}");
        assert!((0.3..=1.5).contains(&f.height_m), "{f:?}");
        assert!(f.offset_m[0].hypot(f.offset_m[1]) <= 0.4, "{f:?}");
        assert!((1..=3).contains(&f.rooms) && f.knocks.len() <= 2, "{f:?}");
        for k in &f.knocks {
            assert!(k.tilt_deg.abs() <= 15.0 && k.yaw_deg.abs() <= 15.0, "{k:?}");
            let m = k.offset_m[0].hypot(k.offset_m[1]).hypot(k.height_m);
            assert!(m <= 0.0501, "{k:?}");
            assert!(k.at_keyframe > f.first_turn + 1 && k.at_keyframe <= f.keyframes);
        }
        // Written out, the file is the same scenario (what `layoutctl sim
        // --scenario FILE` replays), and the simulator builds it.
        let path = dir.join(format!("draw-{i}.toml"));
        std::fs::write(&path, &a.scenario.source_text).expect("write");
        let back = Scenario::from_toml_file(&path).expect("replayable");
        assert_eq!(back.spec, a.scenario.spec, "draw {i}");
        let sim = Simulator::new(back).expect("simulator");
        assert_eq!(sim.keyframes().len(), f.keyframes, "draw {i}");
        assert_eq!(sim.scenario().spec.lidar.mirrored, f.mirrored);
        assert_eq!(sim.mount_epochs().len(), 1 + f.knocks.len());
    }
    // Different draws are different worlds.
    let first = draw(draw_seed(SEED, 0), 0, &opts).expect("draw");
    let second = draw(draw_seed(SEED, 1), 1, &opts).expect("draw");
    assert_ne!(first.scenario.spec, second.scenario.spec);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_small_sweep_never_publishes_a_wrong_alignment() {
    check_sweep(
        "sweep-run",
        GenerateOptions {
            image_width: 1920,
            supersample: 1,
            max_keyframes: 60,
        },
    );
}

/// The small sweep with `generate`, and every check of the module doc.
fn check_sweep(name: &str, generate: GenerateOptions) {
    let out = common::scratch(name);
    let opts = SweepOptions {
        generate,
        out: Some(out.clone()),
        progress: false,
        uncertainty: None,
    };
    let report = sweep::run(DRAWS, SEED, &opts).expect("sweep runs");
    let table = report.table();
    println!("{table}");
    for d in &report.draws {
        assert_eq!(
            d.score.false_valid,
            0,
            "false-valid keyframes: {}",
            sweep::describe(d)
        );
        assert_ne!(
            d.score.handedness_right,
            Some(false),
            "wrong handedness: {}",
            sweep::describe(d)
        );
        assert!(d.errors.is_empty(), "engine errors: {:?}", d.errors);
    }

    // The table and its figures are consistent.
    let s = &report.summary;
    assert_eq!(s.draws, DRAWS);
    assert_eq!(s.textured + s.plain, DRAWS);
    assert!(s.textured_aligned_10 <= s.textured && s.plain_aligned_10 <= s.plain_aligned_20);
    assert!(s.plain_aligned_20 <= s.plain && s.never_aligned <= DRAWS);
    assert_eq!(
        s.handedness_right + s.handedness_wrong + s.handedness_undecided,
        DRAWS
    );
    let knocks: usize = report.draws.iter().map(|d| d.facts.knocks.len()).sum();
    assert_eq!(s.knocks, knocks);
    assert!(s.realigned_10 + s.never_realigned <= s.knocks);
    if let Some((median, p90)) = s.keyframes_to_align {
        assert!(median <= p90);
    }
    let kf: usize = report.draws.iter().map(|d| d.facts.keyframes).sum();
    assert_eq!(s.keyframes, kf, "every keyframe of every draw ran");
    for row in [
        "aligned within tolerance <= 10 kf after 1st turn, textured",
        "keyframes to align after the 1st turn (median, p90)",
        "knocks re-aligned <= 10 kf after the next turn",
        "false-valid keyframes (total; draws with any)",
        "handedness right",
        "wall time",
    ] {
        assert!(table.contains(row), "table lacks `{row}`:\n{table}");
    }

    // The per-draw files: one JSON line per draw, a replayable scenario and
    // the keyframe rows beside it.
    let lines = std::fs::read_to_string(out.join("draws.jsonl")).expect("draws.jsonl");
    assert_eq!(lines.lines().count(), DRAWS);
    for (i, line) in lines.lines().enumerate() {
        let v: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        assert_eq!(v["index"], i);
        assert_eq!(v["seed"], draw_seed(SEED, i));
        let toml = out.join(format!("draw-{i:04}.toml"));
        Scenario::from_toml_file(&toml).expect("the draw's scenario replays");
        let rows = std::fs::read_to_string(out.join(format!("draw-{i:04}.keyframes.jsonl")))
            .expect("keyframe rows");
        assert_eq!(rows.lines().count(), report.draws[i].score.keyframes);
    }
    assert_eq!(
        std::fs::read_to_string(out.join("table.txt")).expect("table.txt"),
        table
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Two draws of the 100-draw sweep (`make sweep N=100 SEED=1`: draws 22 and
/// 99) in which the alignment that was usable before a knock failed the pair
/// across it, then passed one or two pairs driven straight and went back to
/// `tracking` 4.4 and 7.0 deg off (docs/design.md §6.8). (Cut short, a draw
/// renders differently: the files are whole.) A hypothesis that failed a pair must fit the
/// pairs after it as closely as it fitted its earlier ones before it is
/// usable again.
#[test]
fn a_knocked_alignment_is_not_usable_again_on_loose_pairs() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scenarios");
    let opts = SweepOptions {
        generate: GenerateOptions::default(),
        out: None,
        progress: false,
        uncertainty: None,
    };
    for name in ["knock_after_turns", "knock_yaw_straight"] {
        let scenario =
            Scenario::from_toml_file(&dir.join(format!("{name}.toml"))).expect("scenario");
        let r = sweep::run_scenario(scenario, &opts).expect("runs");
        let knocks: Vec<usize> = r.facts.knocks.iter().map(|k| k.at_keyframe).collect();
        // The old alignment was usable before the knock, so the case is the
        // one it was taken for.
        let before = knocks[0] - 2;
        assert!(
            r.rows[..before].iter().any(|k| k.usable),
            "{name}: never usable before the knock at {knocks:?}"
        );
        let bad: Vec<_> = r
            .rows
            .iter()
            .filter(|k| k.false_valid())
            .map(|k| (k.index, k.error))
            .collect();
        println!("{name}: knocks {knocks:?}, false-valid {bad:?}");
        assert_eq!(r.score.false_valid, 0, "{name}: {bad:?}");
    }
}

/// Sweep draw 14 (`level_concrete`): a camera 0.7 deg from level before
/// concrete walls. The walls give no vanishing point and the floor is too
/// far for its homography, so before the turns' axes (docs/design.md §6.1)
/// the draw never had a vertical, a top-down view or a hypothesis. The
/// axes of its first turn's pairs give the vertical, and the alignment is
/// within tolerance within the sweep's 10 keyframes of that turn.
#[test]
fn a_level_camera_before_concrete_aligns_from_its_turns() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scenarios/level_concrete.toml");
    let opts = SweepOptions {
        generate: GenerateOptions::default(),
        out: None,
        progress: false,
        uncertainty: None,
    };
    let scenario = Scenario::from_toml_file(&path).expect("scenario");
    let r = sweep::run_scenario(scenario, &opts).expect("runs");
    println!(
        "level_concrete: first turn {}, aligned at {:?}, usable {}",
        r.score.first_turn, r.score.aligned_at, r.score.usable
    );
    assert_eq!(r.score.false_valid, 0, "{:?}", r.score.false_valid_at);
    assert!(
        r.score.aligned_within_10,
        "{:?}",
        r.score.keyframes_to_align
    );
    assert_eq!(r.score.handedness_right, Some(true));
}
