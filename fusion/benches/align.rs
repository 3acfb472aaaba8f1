//! One keyframe through the alignment (docs/design.md §6) at realistic
//! sizes: 1000 (and 300) KLT tracks, 400 LiDAR points, about 200 segments.
//! - `generate`: RANSAC (25 iterations, both handednesses) + local refit.
//! - `joint`: generation from 10 pairs at once (`align::joint`), each
//!   pair's floor found without a hypothesis for both handednesses (the
//!   worst case: the tracker keeps those of earlier keyframes).
//! - `push_searching`: the tracker's keyframe with generation, evaluation,
//!   update, merge/expire and refinement over the recent boundaries.
//! - `push_tracking`: a steady-state keyframe (evaluation, update, refinement).
use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use layoutd_fusion::align::extrinsic::unmirror_se2;
use layoutd_fusion::align::joint::{floor_motion_from_turn, generate_joint};
use layoutd_fusion::align::ransac::{generate, PairObs};
use layoutd_fusion::align::{AlignParams, Aligner};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[path = "../tests/align_common/mod.rs"]
mod align_common;

fn scene(tracks: usize) -> align_common::Scene {
    let mut cfg = align_common::GenConfig::new(42);
    cfg.keyframes = 24;
    cfg.tracks = tracks;
    cfg.min_turn_deg = 8.0;
    cfg.clutter_segments = 170;
    align_common::generate(&cfg)
}

fn bench(c: &mut Criterion) {
    for tracks in [1000usize, 300] {
        let sc = scene(tracks);
        let nseg = sc.keyframes[3].segments.len();
        let params = AlignParams::default();
        let pairs: Vec<PairObs> = sc.keyframes[1..]
            .iter()
            .enumerate()
            .map(|(i, kf)| {
                PairObs::new(
                    i as u64,
                    kf.input.lidar_motion_from_prev,
                    kf.input.tracks.clone(),
                    kf.input.r_g,
                    &sc.k,
                    &params,
                )
            })
            .collect();
        // The first consecutive pairs that are well-conditioned for generation.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let first = (0..pairs.len() - 1)
            .find(|&i| {
                generate(
                    &pairs[i],
                    &pairs[i + 1],
                    &pairs[i + 1].r_g,
                    &sc.k,
                    &params,
                    &mut rng,
                )
                .is_ok()
            })
            .expect("a well-conditioned pair of pairs");
        let (pa, pb) = (&pairs[first], &pairs[first + 1]);
        c.bench_function(&format!("align/generate/{tracks}_tracks"), |b| {
            b.iter(|| generate(pa, pb, &pb.r_g, &sc.k, &params, &mut rng).is_ok())
        });
        let pool: Vec<&PairObs> = pairs[..10].iter().collect();
        let r_g = pool[9].r_g;
        c.bench_function(&format!("align/joint/10_pairs_{tracks}_tracks"), |b| {
            b.iter(|| {
                let mut found = 0;
                for mirrored in [false, true] {
                    let floors: Vec<_> = pool
                        .iter()
                        .map(|p| {
                            let theta = unmirror_se2(&p.motion, mirrored).theta;
                            floor_motion_from_turn(p, &r_g, theta, &sc.k, &params, &mut rng)
                        })
                        .collect();
                    found += usize::from(
                        generate_joint(&pool, &floors, &r_g, mirrored, &sc.k, &params).is_ok(),
                    );
                }
                found
            })
        });
        // Searching: the keyframe that generates the first hypothesis.
        let kf_gen = first + 2;
        let mut al = Aligner::new(params.clone(), sc.k);
        for kf in &sc.keyframes[..kf_gen] {
            al.push(kf.input.clone());
        }
        let st = al.clone().push(sc.keyframes[kf_gen].input.clone());
        assert!(
            st.ransac_iterations > 0 && st.hypotheses > 0,
            "generation in the bench: {st:?}"
        );
        c.bench_function(
            &format!("align/push_searching/{tracks}_tracks_400_pts_{nseg}_segs"),
            |b| {
                b.iter_batched(
                    || (al.clone(), sc.keyframes[kf_gen].input.clone()),
                    |(mut a, input)| a.push(input),
                    BatchSize::SmallInput,
                )
            },
        );
        // Tracking: at least ten keyframes pushed, up to the first that is
        // usable; the next one is steady state. The gate is open: this
        // synthetic scene's heading stays above the default 0.8 deg at 3
        // sigma for its 24 keyframes, and the cost measured is that of a
        // tracked keyframe, whatever made it usable.
        let mut al = Aligner::new(align_common::gate_open(), sc.k);
        let mut next = 0;
        while next + 1 < sc.keyframes.len() {
            let st = al.push(sc.keyframes[next].input.clone());
            next += 1;
            if next >= 10 && st.state == layoutd_fusion::align::AlignmentState::Tracking {
                break;
            }
        }
        let st = al.clone().push(sc.keyframes[next].input.clone());
        assert_eq!(
            st.state,
            layoutd_fusion::align::AlignmentState::Tracking,
            "the bench scene aligns (keyframe {next})"
        );
        c.bench_function(
            &format!("align/push_tracking/{tracks}_tracks_400_pts_{nseg}_segs"),
            |b| {
                b.iter_batched(
                    || (al.clone(), sc.keyframes[next].input.clone()),
                    |(mut a, input)| a.push(input),
                    BatchSize::SmallInput,
                )
            },
        );
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
