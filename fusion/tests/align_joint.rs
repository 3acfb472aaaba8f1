//! Generation from all the pairs at once (`align::joint`) on synthetic scenes
//! with a known extrinsic: pixel noise 0.5 px, 30 % outliers, 10-25 cm and
//! 3.5-25 deg per keyframe, upright and mirrored LiDARs, both signs of
//! `det R_g`.

mod align_common;

use align_common::{generate, pair_obs, pose_error, scene_pairs, GenConfig};
use layoutd_fusion::align::extrinsic::unmirror_se2;
use layoutd_fusion::align::joint::{floor_motion_from_turn, generate_joint};
use layoutd_fusion::align::ransac::PairObs;
use layoutd_fusion::align::AlignParams;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn the_pairs_together_give_the_mount_and_its_handedness() {
    let params = AlignParams::default();
    let n = 60u64;
    let (mut right, mut formed, mut wrong_preferred) = (0, 0, 0);
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for seed in 0..n {
        let cfg = GenConfig::varied(7000 + seed, 7);
        let scene = generate(&cfg);
        let k = scene.k;
        let pairs = scene_pairs(&scene, &params);
        let pool: Vec<&PairObs> = pairs.iter().collect();
        let r_g = pairs.last().expect("pairs").r_g;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut supported = [0usize; 2];
        for mirrored in [false, true] {
            let floors: Vec<_> = pool
                .iter()
                .map(|p| {
                    let theta = unmirror_se2(&p.motion, mirrored).theta;
                    floor_motion_from_turn(p, &r_g, theta, &k, &params, &mut rng)
                })
                .collect();
            let Ok((h, _, used)) = generate_joint(&pool, &floors, &r_g, mirrored, &k, &params)
            else {
                continue;
            };
            supported[usize::from(mirrored)] = used.len();
            if mirrored == cfg.mirrored {
                formed += 1;
                let ext = scene.keyframes[cfg.keyframes - 1].extrinsic;
                let (ang, pos, dh) = pose_error(&h, &ext);
                worst = (worst.0.max(ang), worst.1.max(pos), worst.2.max(dh));
                // A candidate: the recursive RANSAC refines it with the
                // pairs that follow, and the gate decides its use.
                if ang < 1.0 && pos < 0.05 && dh < 0.03 {
                    right += 1;
                } else {
                    println!("seed {seed}: {ang:.2} deg, {pos:.3} m, {dh:.3} m off");
                }
            }
        }
        let (truth, other) = (
            supported[usize::from(cfg.mirrored)],
            supported[usize::from(!cfg.mirrored)],
        );
        if other > truth {
            wrong_preferred += 1;
            println!(
                "seed {seed}: the other handedness explains {other} pairs, the right one {truth}"
            );
        }
    }
    println!(
        "formed {formed}/{n}, within 1 deg / 5 cm / 3 cm {right}, worst {worst:.3?}, wrong handedness preferred {wrong_preferred}"
    );
    assert!(
        formed * 100 >= 90 * n as usize,
        "formed only {formed} of {n}"
    );
    assert!(
        right * 100 >= 95 * formed,
        "{right} of {formed} within tolerance"
    );
    assert_eq!(wrong_preferred, 0);
}

/// Pairs that all turn about one centre (turns on the spot) leave the
/// offset and the scale unseparated: no hypothesis is guessed.
#[test]
fn turns_about_one_centre_give_no_hypothesis() {
    let params = AlignParams::default();
    let mut cfg = GenConfig::new(4242);
    cfg.keyframes = 7;
    cfg.min_turn_deg = 5.0;
    let scene = generate(&cfg);
    let k = scene.k;
    // The same pair's tracks, as if the robot turned on the spot at the
    // same place again and again.
    let kf = &scene.keyframes[2];
    let pairs: Vec<PairObs> = (1..6).map(|i| pair_obs(i, kf, &k, &params)).collect();
    let pool: Vec<&PairObs> = pairs.iter().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let floors: Vec<_> = pool
        .iter()
        .map(|p| {
            let theta = unmirror_se2(&p.motion, false).theta;
            floor_motion_from_turn(p, &kf.input.r_g, theta, &k, &params, &mut rng)
        })
        .collect();
    assert!(
        floors.iter().all(Option::is_some),
        "the floor is found in every pair"
    );
    let r = generate_joint(&pool, &floors, &kf.input.r_g, false, &k, &params);
    assert!(
        r.is_err(),
        "a hypothesis from one repeated pair: {:?}",
        r.map(|x| x.0)
    );
}
