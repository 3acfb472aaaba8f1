//! Restoring a persisted alignment with its motion-cue evidence
//! (`Aligner::with_prior_evidence`): the restart keeps the accuracy, the
//! prior is still confirmed by new pairs before it is used, a prior the new
//! data contradict (the camera moved while the robot was off) is dropped for
//! a new search, and malformed or foreign evidence is refused or dropped.

mod align_common;

use align_common::{generate, pose_error, GenConfig, Scene};
use layoutd_fusion::align::rransac::HypothesisEvidence;
use layoutd_fusion::align::{Aligner, AlignmentState, AlignmentStatus, EvidenceError, Hypothesis};

/// The restart's first keyframe has no pair (no previous keyframe in the
/// new process): pushing resumes with the pair that ends at `from + 1`.
fn resume(al: &mut Aligner, scene: &Scene, from: usize) -> Vec<AlignmentStatus> {
    scene.keyframes[from + 1..]
        .iter()
        .map(|kf| {
            let mut input = kf.input.clone();
            input.boundary = None;
            al.push(input)
        })
        .collect()
}

/// The best and its evidence after `n` keyframes, through a JSON round trip
/// (what the state file does).
fn saved_after(scene: &Scene, n: usize) -> (Hypothesis, HypothesisEvidence) {
    let mut al = Aligner::new(align_common::gate_open(), scene.k);
    for kf in &scene.keyframes[..n] {
        let mut input = kf.input.clone();
        input.boundary = None;
        al.push(input);
    }
    assert_eq!(
        al.status().state,
        AlignmentState::Tracking,
        "aligned before the restart"
    );
    let best = al.best_tracked().expect("aligned before the restart");
    let json = serde_json::to_string(&(best.hypothesis.clone(), best.evidence())).expect("ser");
    serde_json::from_str(&json).expect("de")
}

#[test]
fn restored_evidence_keeps_the_accuracy() {
    let kill = 9;
    let (mut sum_with, mut sum_without) = ([0.0f64; 2], [0.0f64; 2]);
    let mut n = 0usize;
    for seed in 0..8u64 {
        let mut cfg = GenConfig::new(1300 + seed);
        cfg.keyframes = 18;
        cfg.mirrored = seed % 2 == 1;
        let scene = generate(&cfg);
        let (h, ev) = saved_after(&scene, kill);
        assert!(ev.normal.pairs >= 2, "seed {seed}: evidence {ev:?}");
        // Only accurate saves are compared (an inaccurate tracked alignment
        // is the tracker's business, align_tracking.rs).
        let se = pose_error(&h, &scene.keyframes[kill].extrinsic);
        if se.0 >= 0.5 || se.1 >= 0.03 {
            println!("seed {seed}: saved alignment off by {se:.3?}: not compared");
            continue;
        }

        let mut with = Aligner::new(align_common::gate_open(), scene.k)
            .with_prior_evidence(h.clone(), Some(ev.clone()));
        let mut without = Aligner::new(align_common::gate_open(), scene.k).with_prior(h.clone());
        assert_eq!(with.pending_prior(), Some(&h));
        assert_eq!(with.hypotheses()[0].normal.pairs, ev.normal.pairs);
        let st_with = resume(&mut with, &scene, kill);
        resume(&mut without, &scene, kill);

        // Still a prior: the first new pairs do not make it Tracking ...
        assert_ne!(st_with[0].state, AlignmentState::Tracking, "seed {seed}");
        assert!(!st_with[0].usable);
        // ... a few do, and it stays the only best (epoch 1).
        let confirmed = st_with
            .iter()
            .position(|s| s.state == AlignmentState::Tracking)
            .unwrap_or_else(|| {
                panic!(
                    "seed {seed}: not confirmed; saved {:?} ({:?}); {:#?}",
                    pose_error(&h, &scene.keyframes[kill].extrinsic),
                    ev.normal.pairs,
                    st_with
                        .iter()
                        .map(|s| (s.state, s.hypotheses, s.epoch, s.inlier_ratio))
                        .collect::<Vec<_>>()
                )
            });
        assert!(confirmed < 5, "seed {seed}: confirmed at {confirmed}");
        // Awaiting confirmation it guides what needs a starting point only.
        assert!(with.pending_prior().is_none(), "seed {seed}: confirmed");
        assert!(st_with.iter().all(|s| s.epoch == 1), "seed {seed}");

        let truth = &scene.keyframes.last().expect("keyframes").extrinsic;
        let ew = pose_error(with.best().expect("best"), truth);
        let eo = pose_error(without.best().expect("best"), truth);
        println!(
            "seed {seed}: confirmed after {} pairs; at the end with evidence {:.3} deg / {:.2} cm, without {:.3} deg / {:.2} cm",
            confirmed + 1,
            ew.0,
            ew.1 * 100.0,
            eo.0,
            eo.1 * 100.0
        );
        assert!(
            ew.0 < 0.5 && ew.1 < 0.03 && ew.2 < 0.02,
            "seed {seed}: {ew:?}"
        );
        sum_with[0] += ew.0;
        sum_with[1] += ew.1;
        sum_without[0] += eo.0;
        sum_without[1] += eo.1;
        n += 1;
    }
    assert!(n >= 5, "only {n} seeds had an accurate saved alignment");
    let m = |s: [f64; 2]| (s[0] / n as f64, s[1] / n as f64 * 100.0);
    println!(
        "mean at the end: with evidence {:.3?} (deg, cm), without {:.3?}",
        m(sum_with),
        m(sum_without)
    );
    // The evidence is worth something on average (never a toy: both refit
    // the same pairs, only the restored equations differ): in rotation it
    // is (0.05 against 0.22 deg); in position both are within a millimetre
    // since the fresh fit's pairs follow its vertical (0.52 against 0.48 cm;
    // 0.53 against 0.65 before, docs/design.md §6.8), and the restored
    // evidence, saved as fixed sums, cannot.
    let n = n as f64;
    assert!(
        sum_with[1] <= sum_without[1] + 0.001 * n && sum_with[0] <= sum_without[0] * 1.05,
        "with {sum_with:?}, without {sum_without:?}"
    );
}

#[test]
fn a_prior_the_new_data_contradict_is_dropped_for_a_new_search() {
    for seed in 0..4u64 {
        let bump = 8;
        let mut cfg = GenConfig::new(1400 + seed);
        cfg.keyframes = 20;
        cfg.bump_at = Some(bump);
        cfg.mirrored = seed % 2 == 0;
        let scene = generate(&cfg);
        // Saved before the bump; the robot is restarted after it.
        let (h, ev) = saved_after(&scene, bump - 1);
        let mut al = Aligner::new(align_common::gate_open(), scene.k)
            .with_prior_evidence(h.clone(), Some(ev));
        let st = resume(&mut al, &scene, bump);
        let truth = &scene.keyframes.last().expect("keyframes").extrinsic;
        let old = pose_error(&h, truth);
        // The prior is never used.
        for s in &st {
            if let Some(b) = &s.best {
                if s.usable {
                    let e = pose_error(b, truth);
                    assert!(
                        e.1 < old.1 * 0.5 || e.0 < old.0 * 0.5,
                        "seed {seed}: the stale prior is used ({e:?}, prior {old:?})"
                    );
                }
            }
        }
        assert!(al.pending_prior().is_none(), "seed {seed}: prior dropped");
        let last = st.last().expect("statuses");
        assert_eq!(last.state, AlignmentState::Tracking, "seed {seed}");
        let e = pose_error(al.best().expect("best"), truth);
        println!("seed {seed}: prior off by {old:.3?}, new search ends at {e:.4?}");
        // The new search describes the moved camera (its accuracy after
        // a dozen keyframes is align_tracking's business).
        assert!(
            e.0 < old.0 / 4.0 && e.1 < old.1 / 4.0 && e.2 < 0.02,
            "seed {seed}: {e:?}, prior {old:?}"
        );
    }
}

#[test]
fn malformed_or_foreign_evidence_is_refused() {
    let mut cfg = GenConfig::new(77);
    cfg.keyframes = 8;
    let scene = generate(&cfg);
    let (h, ev) = saved_after(&scene, 7);
    assert_eq!(ev.validate(), Ok(()));
    assert_eq!(ev.check_against(&h, &align_common::gate_open()), Ok(()));

    let mut bad = ev.clone();
    bad.normal.n[(0, 1)] += 1.0;
    assert!(matches!(
        bad.validate(),
        Err(EvidenceError::NotSymmetric { .. })
    ));
    let mut bad = ev.clone();
    bad.normal.b[2] = f64::NAN;
    let e = bad.validate().expect_err("NaN");
    assert!(e.to_string().contains("normal.b"), "{e}");
    let mut bad = ev.clone();
    bad.normal.n = -bad.normal.n;
    bad.normal.b = -bad.normal.b;
    assert!(matches!(
        bad.validate(),
        Err(EvidenceError::NotPositive { .. })
    ));
    let mut bad = ev.clone();
    bad.normal.pairs = 0;
    assert!(matches!(
        bad.validate(),
        Err(EvidenceError::PairsMismatch { .. })
    ));

    // Evidence of another mounting (10 cm off) is dropped at restore: the
    // prior is restored bare, as from a version 1 state file.
    let mut other = h.clone();
    other.o.x += 0.10;
    let e = ev.check_against(&other, &align_common::gate_open());
    assert!(
        matches!(e, Err(EvidenceError::Inconsistent { .. })),
        "{e:?}"
    );
    let al = Aligner::new(align_common::gate_open(), scene.k).with_prior_evidence(other, Some(ev));
    assert_eq!(al.hypotheses()[0].normal.pairs, 0);
}

#[test]
fn restored_evidence_is_capped() {
    let mut cfg = GenConfig::new(78);
    cfg.keyframes = 8;
    let scene = generate(&cfg);
    let (h, mut ev) = saved_after(&scene, 7);
    // As if saved after a long run: many times the information.
    let k = 40.0;
    ev.normal.n *= k;
    ev.normal.b *= k;
    ev.normal.pairs *= 40;
    let params = align_common::gate_open();
    let cap = params.prior_evidence_pairs;
    let al = Aligner::new(params, scene.k).with_prior_evidence(h, Some(ev.clone()));
    let r = &al.hypotheses()[0].normal;
    assert_eq!(r.pairs, cap);
    let f = cap as f64 / ev.normal.pairs as f64;
    assert!((r.n - ev.normal.n * f).norm() <= 1e-9 * r.n.norm());
}
