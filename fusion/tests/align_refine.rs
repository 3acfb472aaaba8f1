//! Refinement (docs/design.md §6.6): point-to-line against ground-wall
//! boundaries over several keyframes, and the floor geometry from floor
//! tracks alone.

mod align_common;

use align_common::{generate, pose_error, GenConfig};
use layoutd_fusion::align::refine::{
    refine, refine_floor_only, BoundaryObservation, FloorPairObservation, RefineParams,
};
use nalgebra::{Rotation3, Vector3};

fn perturbed(h: &layoutd_fusion::align::Hypothesis) -> layoutd_fusion::align::Hypothesis {
    let mut p = h.clone();
    p.d *= 1.03;
    p.phi += 0.6f64.to_radians();
    p.o.x += 0.03;
    p.o.y -= 0.02;
    // Tilt the top-down frame by 0.4 degrees (a vanishing-point error).
    p.r_g = Rotation3::new(Vector3::new(0.4f64.to_radians(), -0.2f64.to_radians(), 0.0)).matrix()
        * p.r_g;
    p
}

#[test]
fn boundaries_of_a_few_keyframes_pull_a_perturbed_hypothesis_to_the_truth() {
    for seed in 0..6u64 {
        let mut cfg = GenConfig::new(300 + seed);
        cfg.keyframes = 9;
        cfg.min_turn_deg = 8.0;
        cfg.mirrored = seed % 2 == 0;
        cfg.r_g_negative_det = seed % 3 == 0;
        // Exact boundaries and LiDAR, clutter kept: association must reject it.
        cfg.lidar_range_noise = 0.0;
        cfg.segment_noise_px = 0.0;
        let scene = generate(&cfg);
        let e = scene.keyframes[0].extrinsic;
        let truth = e.hypothesis(e.r_g(cfg.r_g_negative_det), cfg.mirrored);
        let start = perturbed(&truth);
        let obs: Vec<BoundaryObservation> = scene.keyframes[1..]
            .iter()
            .map(|k| BoundaryObservation {
                lidar_points: &k.lidar_points,
                segments: &k.segments,
            })
            .collect();
        let before = pose_error(&start, &e);
        // The start's R_g is off by 0.45 degrees: a loose tilt prior.
        let params = RefineParams {
            tilt_sigma: 2f64.to_radians(),
            ..RefineParams::default()
        };
        let r = refine(&start, &scene.k, &obs, &[], None, &params).expect("refines");
        let after = pose_error(&r.hypothesis, &e);
        println!(
            "seed {seed}: {before:.4?} -> {after:.4?}, {} points, rms {:.2} px",
            r.boundary_inliers, r.boundary_rms_px
        );
        assert!(r.boundary_inliers > 100);
        assert!(
            after.0 < 0.15 && after.1 < 0.02 && after.2 < 0.003,
            "seed {seed}: {after:?}"
        );
        assert!(
            after.0 < before.0 / 4.0 && after.1 < before.1 / 2.0,
            "seed {seed}: {after:?}"
        );
        assert_eq!(r.hypothesis.mirrored, cfg.mirrored);
    }
}

#[test]
fn floor_tracks_alone_give_height_and_floor_tilt() {
    for seed in 0..6u64 {
        let mut cfg = GenConfig::new(400 + seed);
        cfg.keyframes = 11;
        cfg.min_turn_deg = 3.0;
        let scene = generate(&cfg);
        let e = scene.keyframes[0].extrinsic;
        let truth = e.hypothesis(e.r_g(false), false);
        let start = perturbed(&truth);
        let pairs: Vec<FloorPairObservation> = scene.keyframes[1..]
            .iter()
            .map(|k| FloorPairObservation {
                lidar_motion: k.input.lidar_motion_from_prev,
                tracks: &k.input.tracks,
            })
            .collect();
        let params = RefineParams {
            final_gate_px: 3.0,
            tilt_sigma: 2f64.to_radians(),
            max_floor_tracks: 4000,
            ..RefineParams::default()
        };
        let before = pose_error(&start, &e);
        let r = refine_floor_only(&start, &scene.k, &pairs, None, &params).expect("refines");
        let after = pose_error(&r.hypothesis, &e);
        // The floor plane in the camera: its normal and the camera height.
        let normal_err = |h: &layoutd_fusion::align::Hypothesis| {
            let n = h.floor_plane_in_camera().0;
            let t = e.r_wc.transpose() * Vector3::new(0.0, 0.0, -1.0);
            n.dot(&t).clamp(-1.0, 1.0).acos().to_degrees()
        };
        let (n0, n1) = (normal_err(&start), normal_err(&r.hypothesis));
        println!(
            "seed {seed}: {before:.4?} -> {after:.4?}, floor normal {n0:.3} -> {n1:.3} deg, {} floor tracks",
            r.floor_inliers
        );
        // The floor's shape fixes the plane (normal, height); heading and
        // offset rest on the LiDAR translation (2 mm per pair) as for the
        // motion cues. The LiDAR translation is taken as exact here (no
        // per-pair nuisance), which limits the normal to a few tenths of a
        // degree: checked as an improvement, the height tightly.
        assert!(
            n1 < 0.5 * n0 && after.2 < 0.01,
            "seed {seed}: normal {n1}, {after:?}"
        );
        assert!(
            after.0 < before.0 && after.1 < before.1,
            "seed {seed}: {after:?}"
        );
    }
}
