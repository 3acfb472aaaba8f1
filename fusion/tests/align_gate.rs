//! The usability gate (`align::gate`, docs/design.md §6.8): a hypothesis that wins the
//! recursive RANSAC is usable only when its own uncertainty is within the
//! tolerances and its support spans distinct turns.
//!
//! - Over synthetic streams with a known extrinsic, a winning hypothesis
//!   that is off (the first few pairs fit `(d, phi, o)` to centimetres) is
//!   `Confirming`, never `Tracking`; no usable keyframe is off by more than
//!   1 deg / 6 cm / 3 cm; the true error of usable keyframes lies inside the
//!   reported 3 sigma; and the alignment becomes usable after distinct turns.
//! - A restored prior must be confirmed like any hypothesis: one turn
//!   repeated does not confirm it, distinct turns do.

mod align_common;

use align_common::{generate, pose_error, GenConfig, Scene};
use layoutd_fusion::align::rransac::HypothesisEvidence;
use layoutd_fusion::align::{
    AlignParams, Aligner, AlignmentState, AlignmentStatus, ConfirmReason, Hypothesis,
};

/// Usable while more off than this is a false-valid keyframe (docs/design.md §9.4):
/// rotation (deg), position (m), height (m).
const FALSE_VALID: (f64, f64, f64) = (1.0, 0.06, 0.03);

/// A keyframe's status and the best's true error (deg, m, m).
type Row = (AlignmentStatus, Option<(f64, f64, f64)>);

fn run(scene: &Scene, params: AlignParams) -> Vec<Row> {
    let mut al = Aligner::new(params, scene.k);
    scene
        .keyframes
        .iter()
        .map(|kf| {
            let mut input = kf.input.clone();
            input.boundary = None;
            let st = al.push(input);
            let err = st.best.as_ref().map(|h| pose_error(h, &kf.extrinsic));
            (st, err)
        })
        .collect()
}

fn off(e: &(f64, f64, f64), b: (f64, f64, f64)) -> bool {
    e.0 > b.0 || e.1 > b.1 || e.2 > b.2
}

#[test]
fn only_hypotheses_within_their_sigma_are_usable() {
    let tol = (0.3, 0.02, 0.01);
    let (mut usable, mut inside, mut caught, mut false_valid) = (0, 0, 0, 0);
    let mut aligned_seeds = 0;
    let seeds = 16u64;
    for seed in 0..seeds {
        let mut cfg = GenConfig::new(4100 + seed);
        cfg.keyframes = 80;
        cfg.mirrored = seed % 2 == 1;
        cfg.r_g_negative_det = seed % 4 >= 2;
        let scene = generate(&cfg);
        let rows = run(&scene, AlignParams::default());
        let mut first = None;
        for (i, (st, err)) in rows.iter().enumerate() {
            assert_eq!(st.usable, st.state == AlignmentState::Tracking);
            let Some(e) = err else { continue };
            if st.state == AlignmentState::Confirming {
                assert!(st.confirm_reason.is_some(), "seed {seed} kf {i}: {st:?}");
                // It won (the old criteria: support, supporting pairs) but
                // is off: the gate held it back.
                if off(e, tol) {
                    caught += 1;
                }
            }
            if !st.usable {
                continue;
            }
            first.get_or_insert(i);
            usable += 1;
            let u = st.sigma3.expect("a usable hypothesis has its sigma");
            assert!(st.distinct_turns >= 2, "seed {seed} kf {i}");
            // Within the tolerances, or within the hysteresis' widening of
            // them while it stays usable (AlignParams::usable_hysteresis).
            let d = AlignParams::default();
            let h = d.usable_hysteresis;
            assert!(u.rotation <= h * d.usable_rotation_3sigma + 1e-12);
            assert!(u.position <= h * d.usable_position_3sigma + 1e-12);
            assert!(u.height <= h * d.usable_height_3sigma + 1e-12);
            if e.0 <= u.rotation.to_degrees() && e.1 <= u.position && e.2 <= u.height {
                inside += 1;
            }
            if off(e, FALSE_VALID) {
                false_valid += 1;
                println!("seed {seed} kf {i}: FALSE VALID {e:.3?}");
            }
        }
        let last = rows.last().expect("rows");
        println!(
            "seed {seed}: first usable at keyframe {first:?}; last {:?} {:?} err {:.3?} 3 sigma {:.4?}",
            last.0.state, last.0.confirm_reason, last.1, last.0.sigma3
        );
        if first.is_some() {
            aligned_seeds += 1;
        }
    }
    let share = inside as f64 / usable.max(1) as f64;
    println!(
        "{aligned_seeds} of {seeds} seeds usable; {usable} usable keyframes, {inside} inside 3 sigma \
         ({:.1} %), {caught} winning-but-off keyframes held back, {false_valid} false-valid",
        100.0 * share
    );
    assert_eq!(false_valid, 0, "false-valid keyframes");
    assert!(
        caught > 0,
        "the gate held back no winning hypothesis that was off"
    );
    assert!(share >= 0.95, "3-sigma coverage {:.1} %", 100.0 * share);
    // The heading's 3 sigma (from the LiDAR translations' direction, a few
    // mm over 10-25 cm a pair) reaches 0.3 deg only after some 50 pairs of
    // these streams: measured 11 of 16 usable within 80 keyframes with the
    // variance prior, 9 of 16 with the chi-square bound at 99 % and the
    // vertical's share of the height (which on the simulator's scenes
    // halves the keyframes to the first usable one: bump 28 -> 11).
    assert!(
        aligned_seeds * 16 >= seeds * 9,
        "usable in {aligned_seeds} of {seeds} streams"
    );
}

/// The best and its evidence after `n` keyframes, once usable.
fn saved_after(scene: &Scene, n: usize) -> Option<(Hypothesis, HypothesisEvidence)> {
    let mut al = Aligner::new(AlignParams::default(), scene.k);
    for kf in &scene.keyframes[..n] {
        let mut input = kf.input.clone();
        input.boundary = None;
        al.push(input);
    }
    if !al.status().usable {
        return None;
    }
    let best = al.best_tracked()?;
    Some((best.hypothesis.clone(), best.evidence()))
}

#[test]
fn a_restored_prior_needs_distinct_turns() {
    let mut checked = 0;
    for seed in 0..8u64 {
        let mut cfg = GenConfig::new(4300 + seed);
        cfg.keyframes = 110;
        cfg.min_turn_deg = 5.0;
        let scene = generate(&cfg);
        let kill = 80;
        let Some((h, ev)) = saved_after(&scene, kill) else {
            println!("seed {seed}: not usable by keyframe {kill}");
            continue;
        };
        let mut al = Aligner::new(AlignParams::default(), scene.k).with_prior_evidence(h, Some(ev));
        // One turning pair, over and over: the same centre of rotation.
        let pair = &scene.keyframes[kill + 1].input;
        let mut repeated = pair.clone();
        repeated.boundary = None;
        for k in 0..6 {
            let st = al.push(repeated.clone());
            assert!(
                !st.usable,
                "seed {seed}: the same turn {k} times made the prior usable"
            );
        }
        let st = al.status();
        println!(
            "seed {seed}: after one turn repeated: {:?} {:?} (turns {})",
            st.state, st.confirm_reason, st.distinct_turns
        );
        if st.state == AlignmentState::Confirming {
            assert_eq!(st.confirm_reason, Some(ConfirmReason::TooFewDistinctTurns));
        }
        // The rest of the stream turns about other centres: confirmed.
        let mut usable_at = None;
        for (i, kf) in scene.keyframes[kill + 2..].iter().enumerate() {
            let mut input = kf.input.clone();
            input.boundary = None;
            let st = al.push(input);
            if st.usable {
                let e = pose_error(st.best.as_ref().expect("best"), &kf.extrinsic);
                assert!(!off(&e, FALSE_VALID), "seed {seed}: {e:?}");
                usable_at.get_or_insert(i + 1);
            }
        }
        println!("seed {seed}: usable {usable_at:?} keyframes after the repeats");
        assert!(usable_at.is_some(), "seed {seed}: never confirmed");
        checked += 1;
    }
    assert!(
        checked >= 4,
        "only {checked} seeds aligned before the restart"
    );
}
