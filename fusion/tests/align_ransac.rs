//! Hypothesis generation (RANSAC, 25 iterations) on synthetic scenes with a
//! known extrinsic: pixel noise 0.5 px, 30 % outliers, 10-25 cm and 3-25 deg
//! per keyframe, upright and mirrored LiDARs, handedness searched.

mod align_common;

use align_common::{generate, pose_error, scene_pairs, GenConfig};
use layoutd_fusion::align::ransac::{
    cue_snr, generate as ransac, hypothesis_distance, local_refit, GenerateError, PairObs,
};
use layoutd_fusion::align::AlignParams;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn first_correct_hypothesis_within_the_budget_in_95_percent_of_generations() {
    let params = AlignParams::default();
    assert_eq!(params.ransac_iterations, 25);
    let (mut ok, mut attempted, mut degenerate) = (0, 0, 0);
    let mut found_at = Vec::new();
    let mut abs_err = Vec::new();
    let n = 200u64;
    for seed in 0..n {
        let cfg = GenConfig::varied(1000 + seed, 5);
        let scene = generate(&cfg);
        let k = scene.k;
        let pairs = scene_pairs(&scene, &params);
        // As the tracker does: the latest pair with the best-conditioned earlier one.
        let b = &pairs[3];
        let a = pairs[..3]
            .iter()
            .max_by(|x, y| cue_snr(x, b, &params).total_cmp(&cue_snr(y, b, &params)))
            .expect("three pairs");
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let ext = scene.keyframes[4].extrinsic;
        match ransac(a, b, &b.r_g, &k, &params, &mut rng) {
            Ok(g) => {
                attempted += 1;
                // The best these two pairs allow: the local refit started at the truth.
                let truth = ext.hypothesis(b.r_g, cfg.mirrored);
                let (best, _) = local_refit(&truth, &[a, b], &k, &params).expect("truth refits");
                let (ang, pos, dh) = pose_error(&g.hypothesis, &ext);
                let (_, _, dist) = (0, 0, hypothesis_distance(&g.hypothesis, &best));
                let same = dist.0.to_degrees() < 0.2 && dist.1 < 0.01;
                abs_err.push(ang);
                let good = g.hypothesis.mirrored == cfg.mirrored
                    && same
                    && ang < 5.0
                    && pos < 0.15
                    && dh < 0.1 * ext.d;
                if good {
                    ok += 1;
                    found_at.push(g.found_at);
                } else {
                    eprintln!(
                        "seed {seed}: wrong: {ang:.2} deg, {pos:.3} m, mirrored {}",
                        g.hypothesis.mirrored
                    );
                }
            }
            Err(GenerateError::CloseCentres { .. }) => degenerate += 1,
            Err(e) => {
                attempted += 1;
                eprintln!("seed {seed}: {e}");
            }
        }
    }
    let rate = ok as f64 / attempted as f64;
    abs_err.sort_by(f64::total_cmp);
    println!(
        "rotation error of generated hypotheses (2 pairs): median {:.2} deg, 90th percentile {:.2} deg",
        abs_err[abs_err.len() / 2],
        abs_err[abs_err.len() * 9 / 10]
    );
    found_at.sort_unstable();
    let median = found_at.get(found_at.len() / 2).copied().unwrap_or(0);
    println!(
        "correct hypothesis in {ok}/{attempted} generations ({:.1} %), {degenerate} sample pairs recognised as ill-conditioned, median winning iteration {median}",
        rate * 100.0
    );
    assert!(rate >= 0.95, "success rate {rate}");
    assert!(
        degenerate * 10 < n as usize,
        "too many ill-conditioned pairs: {degenerate}"
    );
}

#[test]
fn pairs_without_rotation_are_rejected() {
    let params = AlignParams::default();
    let mut cfg = GenConfig::new(7);
    cfg.keyframes = 3;
    cfg.max_turn_deg = 1.0;
    let scene = generate(&cfg);
    let k = scene.k;
    let pairs: Vec<PairObs> = scene.keyframes[1..]
        .iter()
        .map(|kf| {
            PairObs::new(
                1,
                kf.input.lidar_motion_from_prev,
                kf.input.tracks.clone(),
                kf.input.r_g,
                &k,
                &params,
            )
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let r = ransac(&pairs[0], &pairs[1], &pairs[1].r_g, &k, &params, &mut rng);
    assert!(matches!(r, Err(GenerateError::Degenerate(_))), "{r:?}");
}
