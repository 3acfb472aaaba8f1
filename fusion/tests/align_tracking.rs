//! The recursive-RANSAC tracker over synthetic keyframe streams with a known
//! extrinsic: accuracy within 10 keyframes, handedness, hot re-alignment
//! after a bump, degenerate motion, persistence.

mod align_common;

use align_common::{generate, pose_error, GenConfig, Scene};
use layoutd_fusion::align::{AlignParams, Aligner, AlignmentState, AlignmentStatus, Hypothesis};

fn run(
    scene: &Scene,
    params: AlignParams,
    with_boundaries: bool,
) -> (Aligner, Vec<AlignmentStatus>) {
    let mut al = Aligner::new(params, scene.k);
    let mut out = Vec::new();
    for kf in &scene.keyframes {
        let mut input = kf.input.clone();
        if !with_boundaries {
            input.boundary = None;
        }
        out.push(al.push(input));
    }
    (al, out)
}

/// (rotation deg, position m, height m) of the best after the run.
fn errors(al: &Aligner, scene: &Scene) -> Option<(f64, f64, f64)> {
    let kf = scene.keyframes.last().expect("keyframes");
    al.best().map(|h| pose_error(h, &kf.extrinsic))
}

#[test]
fn converges_within_ten_keyframes_for_both_handednesses() {
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    let mut worst_motion_only = (0.0f64, 0.0f64, 0.0f64);
    let mut n = 0;
    for seed in 0..12u64 {
        let mut cfg = GenConfig::new(500 + seed);
        cfg.keyframes = 11; // the first keyframe plus 10 pairs
        cfg.mirrored = seed % 2 == 1;
        cfg.r_g_negative_det = seed % 4 >= 2;
        let scene = generate(&cfg);
        let (al, st) = run(&scene, align_common::gate_open(), true);
        let last = st.last().expect("status");
        assert_eq!(
            last.state,
            AlignmentState::Tracking,
            "seed {seed}: {last:?}"
        );
        let best = al.best().expect("a best hypothesis");
        assert_eq!(best.mirrored, cfg.mirrored, "seed {seed}: handedness");
        let e = errors(&al, &scene).expect("best");
        let (al2, _) = run(&scene, align_common::gate_open(), false);
        let e2 = errors(&al2, &scene).unwrap_or((f64::NAN, f64::NAN, f64::NAN));
        println!(
            "seed {seed} mirrored {} d {:.2}: refined {:.3} deg {:.4} m {:.4} m | motion cues only {:.3} deg {:.4} m {:.4} m | epoch {} conf {:.2}",
            cfg.mirrored, scene.keyframes[0].extrinsic.d, e.0, e.1, e.2, e2.0, e2.1, e2.2, last.epoch, last.confidence
        );
        worst = (worst.0.max(e.0), worst.1.max(e.1), worst.2.max(e.2));
        worst_motion_only = (
            worst_motion_only.0.max(e2.0),
            worst_motion_only.1.max(e2.1),
            worst_motion_only.2.max(e2.2),
        );
        n += 1;
    }
    println!("worst of {n}: refined {worst:.4?}, motion cues only {worst_motion_only:.4?}");
    assert!(worst.0 < 0.3, "rotation {worst:?}");
    assert!(worst.1 < 0.02, "position {worst:?}");
    assert!(worst.2 < 0.01, "height {worst:?}");
}

#[test]
fn handedness_is_found_and_can_be_forced() {
    use layoutd_fusion::align::HandednessMode;
    for mirrored in [false, true] {
        let mut cfg = GenConfig::new(77);
        cfg.mirrored = mirrored;
        cfg.keyframes = 8;
        let scene = generate(&cfg);
        let (al, _) = run(&scene, align_common::gate_open(), false);
        assert_eq!(al.best().map(|h| h.mirrored), Some(mirrored));
        // Forcing the wrong handedness finds nothing that explains the data.
        let forced = AlignParams {
            handedness: if mirrored {
                HandednessMode::Upright
            } else {
                HandednessMode::Mirrored
            },
            ..align_common::gate_open()
        };
        let (_, st) = run(&scene, forced, false);
        assert!(
            st.iter().all(|s| s.state != AlignmentState::Tracking),
            "forced wrong handedness tracked"
        );
    }
}

#[test]
fn a_bump_realigns_within_five_keyframes() {
    let mut latencies = Vec::new();
    for seed in 0..6u64 {
        let bump = 12;
        let mut cfg = GenConfig::new(900 + seed);
        cfg.keyframes = 24;
        cfg.bump_at = Some(bump);
        cfg.mirrored = seed % 2 == 0;
        let scene = generate(&cfg);
        let (al, st) = run(&scene, align_common::gate_open(), true);
        let before = &st[bump - 1];
        assert_eq!(
            before.state,
            AlignmentState::Tracking,
            "seed {seed} before the bump"
        );
        let old_epoch = before.epoch;
        // The new alignment wins (new epoch) within 5 keyframes of the bump.
        let won = (bump..scene.keyframes.len())
            .find(|&i| st[i].epoch > old_epoch && st[i].state == AlignmentState::Tracking)
            .expect("re-aligned");
        let latency = won - bump + 1;
        latencies.push(latency);
        assert!(
            latency <= 5,
            "seed {seed}: re-aligned {latency} keyframes after the bump"
        );
        // Meanwhile: realigning, and the stale alignment is never usable.
        let mut saw_realigning = false;
        for s in &st[bump..won] {
            assert_ne!(
                s.state,
                AlignmentState::Tracking,
                "seed {seed}: tracking a stale alignment"
            );
            assert!(!s.usable);
            saw_realigning |= s.state == AlignmentState::Realigning;
        }
        assert!(
            saw_realigning || won == bump,
            "seed {seed}: state while realigning"
        );
        // The winner describes the new camera pose at every keyframe it is
        // usable at. A best that is realigning at the end is not published:
        // seed 2's last pairs have 25-29 floor tracks whose turn is 0.4-0.6
        // deg off the LiDAR's, they fail it, and its vertical moves 0.3 deg
        // meanwhile (0.79 deg off at the end, 0.21 at worst while usable).
        let mut worst = (0.0f64, 0.0f64, 0.0f64);
        for (i, s) in st.iter().enumerate().skip(won) {
            if !s.usable {
                continue;
            }
            let e = pose_error(
                s.best.as_ref().expect("best"),
                &scene.keyframes[i].extrinsic,
            );
            assert!(
                e.0 < 0.5 && e.1 < 0.03 && e.2 < 0.02,
                "seed {seed} kf {i}: {e:?}"
            );
            worst = (worst.0.max(e.0), worst.1.max(e.1), worst.2.max(e.2));
        }
        let e = pose_error(al.best().expect("best"), &scene.keyframes[23].extrinsic);
        println!(
            "seed {seed}: re-aligned after {latency} keyframes; worst usable error {worst:.4?}, at the end {e:.4?} ({:?})",
            st[23].state
        );
    }
    println!("re-alignment latencies (keyframes after the bump): {latencies:?}");
}

#[test]
fn no_hypothesis_from_motion_without_rotation() {
    let mut cfg = GenConfig::new(31);
    cfg.keyframes = 10;
    cfg.max_turn_deg = 1.0;
    let scene = generate(&cfg);
    let (al, st) = run(&scene, align_common::gate_open(), false);
    assert!(al.hypotheses().is_empty());
    let last = st.last().expect("status");
    assert_eq!(last.state, AlignmentState::Searching);
    assert!(
        last.generation_error
            .as_deref()
            .is_some_and(|e| e.contains("degenerate")),
        "{last:?}"
    );
}

#[test]
fn status_and_hypothesis_serialise() {
    let mut cfg = GenConfig::new(5);
    cfg.keyframes = 6;
    let scene = generate(&cfg);
    let (al, st) = run(&scene, align_common::gate_open(), false);
    let s = serde_json::to_string(st.last().expect("status")).expect("serialise");
    let back: AlignmentStatus = serde_json::from_str(&s).expect("parse");
    let orig = st.last().expect("status");
    assert_eq!(
        (back.state, back.epoch, back.best_id),
        (orig.state, orig.epoch, orig.best_id)
    );
    let (hb, ho) = (back.best.expect("best"), orig.best.clone().expect("best"));
    assert!((hb.d - ho.d).abs() < 1e-12 && (hb.r_g - ho.r_g).norm() < 1e-12);
    let h = al.best().expect("best").clone();
    let back: Hypothesis =
        serde_json::from_str(&serde_json::to_string(&h).expect("ser")).expect("de");
    assert_eq!(back.mirrored, h.mirrored);
    assert!((back.phi - h.phi).abs() < 1e-12 && (back.o - h.o).norm() < 1e-12);
    // Restored as a prior, it must be confirmed by new keyframes.
    let mut al2 = Aligner::new(align_common::gate_open(), scene.k).with_prior(h);
    let s0 = al2.push(scene.keyframes[0].input.clone());
    assert_ne!(s0.state, AlignmentState::Tracking);
    let mut last = s0;
    for kf in &scene.keyframes[1..] {
        last = al2.push(kf.input.clone());
    }
    assert_eq!(last.state, AlignmentState::Tracking);
    assert_eq!(last.epoch, 1);
}

/// A robot that rocks on the floor (the camera tilted by 0.15 deg rms about
/// a random horizontal axis at every keyframe, which the planar motion does
/// not model): with the per-pair tilt allowance
/// (`AlignParams::epipolar_max_tilt`, default 1 deg) an established
/// alignment stays `Tracking` on at least 75 % of the keyframes after it was
/// first found, at least 15 points more than without it (measured: 81.2 %
/// against 53.7 %). At 0.3 deg rms it is 48 % against 15 %: rocking that
/// strong still costs support (candidates are generated without the
/// allowance, and a hypothesis that failed its last pair has none).
#[test]
fn a_rocking_robot_keeps_its_alignment() {
    let mut tracked = [0usize; 2];
    let mut total = 0usize;
    for seed in 0..6u64 {
        let mut cfg = GenConfig::new(900 + seed);
        cfg.keyframes = 30;
        cfg.mirrored = seed % 2 == 1;
        cfg.rocking_deg = 0.15;
        let scene = generate(&cfg);
        for (v, max_tilt) in [1f64.to_radians(), 0.0].into_iter().enumerate() {
            let params = AlignParams {
                epipolar_max_tilt: max_tilt,
                ..align_common::gate_open()
            };
            let (al, st) = run(&scene, params, true);
            let first = st
                .iter()
                .position(|s| s.state == AlignmentState::Tracking)
                .expect("aligned at some point");
            let after = &st[first..];
            let n = after
                .iter()
                .filter(|s| s.state == AlignmentState::Tracking)
                .count();
            tracked[v] += n;
            if v == 0 {
                total += after.len();
                let e = errors(&al, &scene).expect("best");
                println!(
                    "seed {seed}: aligned at keyframe {first}, tracking {n}/{} keyframes after, epoch {}, error {:.3} deg {:.4} m {:.4} m",
                    after.len(),
                    st.last().map_or(0, |s| s.epoch),
                    e.0,
                    e.1,
                    e.2
                );
            } else {
                println!(
                    "seed {seed}, no tilt allowance: tracking {n}/{}",
                    after.len()
                );
            }
        }
    }
    let share = |n: usize| n as f64 / total as f64;
    println!(
        "tracking after alignment: {:.1} % with the tilt allowance, {:.1} % without",
        100.0 * share(tracked[0]),
        100.0 * share(tracked[1])
    );
    assert!(share(tracked[0]) >= 0.75, "{tracked:?} of {total}");
    assert!(
        share(tracked[0]) >= share(tracked[1]) + 0.15,
        "{tracked:?} of {total}"
    );
}
