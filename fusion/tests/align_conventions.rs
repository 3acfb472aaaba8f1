//! The frame conventions of the alignment, checked on exact synthetic data
//! (docs/design.md §4, §6.2-§6.4; eq. 2-7).

mod align_common;

use align_common::{generate, GenConfig};
use layoutd_fusion::align::epipolar::{evaluate, fundamental, NormalisedTracks};
use layoutd_fusion::align::extrinsic::se2_to_iso3;
use layoutd_fusion::align::motion_cue::{MotionCueError, PairCue};
use layoutd_fusion::align::similarity::{Similarity2, SimilarityError};
use layoutd_fusion::align::EpipolarTest;
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};

fn exact(seed: u64, mirrored: bool, neg_det: bool) -> GenConfig {
    let mut c = GenConfig::new(seed);
    c.mirrored = mirrored;
    c.r_g_negative_det = neg_det;
    c.pixel_noise = 0.0;
    c.outlier_ratio = 0.0;
    c.lidar_sigma_t = 0.0;
    c.lidar_sigma_theta = 0.0;
    c.r_g_noise_deg = 0.0;
    c.keyframes = 6;
    c.tracks = 200;
    c.min_turn_deg = 5.0;
    c
}

#[test]
fn eq3_to_eq7_hold_exactly_for_every_handedness_and_r_g_sign() {
    for seed in 0..6u64 {
        for mirrored in [false, true] {
            for neg_det in [false, true] {
                let scene = generate(&exact(seed, mirrored, neg_det));
                let k = scene.k;
                for (idx, kf) in scene.keyframes.iter().enumerate().skip(1) {
                    let prev = &scene.keyframes[idx - 1];
                    // Same camera at both keyframes (no bump here).
                    let h = kf.extrinsic.hypothesis(kf.input.r_g, mirrored);
                    let td = h.topdown(&k);
                    let motion = kf.input.lidar_motion_from_prev;
                    let m_w = h.motion_to_world(&motion);
                    let w = h.predicted_w(&m_w);
                    let cue = PairCue::new(&motion, mirrored, 1e-3).expect("turns");
                    let mut p_s0: Option<Vector2<f64>> = None;
                    let mut floor = 0;
                    for (t, kind) in kf.input.tracks.iter().zip(&kf.track_kind) {
                        if *kind != Some(true) {
                            continue;
                        }
                        floor += 1;
                        let qi = td.to_q(&t.0).expect("floor below horizon");
                        let qj = td.to_q(&t.1).expect("floor below horizon");
                        // Eq. 3.
                        let e3 = (qj - (m_w.rotation() * qi + w)).norm();
                        assert!(e3 < 1e-9, "eq. 3 residual {e3}");
                        // Eq. 4-5: the same p_s for every floor point, p_d = d R_phi p_s + o.
                        let ps = cue.p_s(&qi, &qj);
                        if let Some(p0) = p_s0 {
                            assert!((ps - p0).norm() < 1e-8, "p_s varies: {ps} vs {p0}");
                        }
                        p_s0 = Some(ps);
                        assert!((h.floor_to_world(&ps) - cue.p_d).norm() < 1e-8);
                        // Floor points round-trip through the image.
                        let xw = h.floor_to_world(&qi);
                        let px = h.project_floor_point(&k, &xw).expect("visible");
                        assert!((px - t.0).norm() < 1e-6);
                    }
                    assert!(floor > 10, "scene {seed} has floor tracks");
                    // Eq. 6-7: every static point (floor and wall) on its epipolar line.
                    let f = fundamental(&h, &k, &motion);
                    for t in &kf.input.tracks {
                        let r = Vector3::new(t.1.x, t.1.y, 1.0)
                            .dot(&(f * Vector3::new(t.0.x, t.0.y, 1.0)));
                        assert!(r.abs() < 1e-9, "epipolar residual {r}");
                    }
                    let nt = NormalisedTracks::new(&k, &kf.input.tracks);
                    let tight = EpipolarTest::Sampson { max_px: 1e-4 };
                    assert_eq!(
                        evaluate(&h, &k, &motion, &nt, &tight, None).inliers,
                        nt.len()
                    );
                    // The wrong handedness does not explain the pair.
                    let wrong = layoutd_fusion::align::Hypothesis {
                        mirrored: !mirrored,
                        ..h.clone()
                    };
                    let loose = EpipolarTest::Sampson { max_px: 1.5 };
                    let bad = evaluate(&wrong, &k, &motion, &nt, &loose, None).inliers;
                    assert!(
                        bad * 3 < nt.len(),
                        "wrong handedness explains {bad}/{}",
                        nt.len()
                    );
                    // The camera's rotation seen through R_g: R^l for an upright LiDAR,
                    // R^l^T for a mirrored one -- when (e_X, e_Y) is counter-clockwise
                    // seen from above (det R_g < 0); the other way round for det > 0.
                    let (r_c, _) = h.relative_camera_motion(&motion);
                    let rl = Rotation3::from_axis_angle(&Vector3::z_axis(), motion.theta);
                    let same_sense = mirrored == neg_det;
                    let rl = if same_sense { rl.inverse() } else { rl };
                    let expect = kf.input.r_g.transpose() * rl.matrix() * kf.input.r_g;
                    assert!((r_c - expect).norm() < 1e-9, "R^c convention");
                    // The camera pose in the LiDAR frame and in the map.
                    let iso = h.camera_pose_in_lidar();
                    let e = &kf.extrinsic;
                    assert!((iso.rotation.to_rotation_matrix().matrix() - e.r_wc).norm() < 1e-9);
                    assert!(
                        (iso.translation.vector - Vector3::new(e.o.x, e.o.y, e.d)).norm() < 1e-12
                    );
                    let truth = se2_to_iso3(&scene.first_pose.inverse().compose(&kf.pose))
                        * Isometry3::from_parts(
                            Translation3::new(e.o.x, e.o.y, e.d),
                            UnitQuaternion::from_matrix(&e.r_wc),
                        );
                    let got = h.camera_pose_in_map(&kf.reported_pose);
                    assert!((got.to_homogeneous() - truth.to_homogeneous()).norm() < 1e-6);
                    let _ = prev;
                    // The same alignment expressed with the other R_g sign.
                    let mut flipped = kf.input.r_g;
                    flipped.row_mut(1).neg_mut();
                    let (h2, _) = h.with_r_g(flipped);
                    let iso2 = h2.camera_pose_in_lidar();
                    assert!((iso2.to_homogeneous() - iso.to_homogeneous()).norm() < 1e-9);
                }
            }
        }
    }
}

#[test]
fn motion_is_pose_j_inverse_times_pose_i() {
    let scene = generate(&exact(3, false, false));
    for w in scene.keyframes.windows(2) {
        let input = layoutd_fusion::align::KeyframeInput::from_poses(
            &w[0].reported_pose,
            &w[1].reported_pose,
            vec![],
            w[1].input.r_g,
        );
        let m = input.lidar_motion_from_prev;
        let e = w[1].input.lidar_motion_from_prev;
        assert!(
            (m.x - e.x).abs() < 1e-9
                && (m.y - e.y).abs() < 1e-9
                && (m.theta - e.theta).abs() < 1e-9
        );
    }
}

#[test]
fn eq2_recovers_a_similarity_and_rejects_degenerate_samples() {
    let truth = Similarity2 {
        scale: 0.8,
        angle: 2.1,
        t: Vector2::new(0.3, -0.2),
    };
    let s1 = Vector2::new(1.0, 2.0);
    let s2 = Vector2::new(-0.5, 0.7);
    let got = Similarity2::from_two_points(&s1, &s2, &truth.apply(&s1), &truth.apply(&s2), 0.0)
        .expect("non-degenerate");
    assert!((got.scale - 0.8).abs() < 1e-12);
    assert!((got.angle - 2.1).abs() < 1e-12);
    assert!((got.t - truth.t).norm() < 1e-12);
    assert!(matches!(
        Similarity2::from_two_points(&s1, &s1, &s1, &s2, 0.0),
        Err(SimilarityError::Degenerate { .. })
    ));
    assert!(matches!(
        Similarity2::from_two_points(&s1, &s2, &s1, &(s1 + Vector2::new(0.01, 0.0)), 0.05),
        Err(SimilarityError::Degenerate { .. })
    ));
    // A pair that barely turns is not fed to the motion-cue solver.
    let m = layoutd_fusion::geometry::Se2::new(0.2, 0.01, 0.5f64.to_radians());
    assert!(matches!(
        PairCue::new(&m, false, 3f64.to_radians()),
        Err(MotionCueError::Degenerate { .. })
    ));
}

/// The tilt allowance of the epipolar test (`evaluate_with_tilt`): exact
/// tracks of a robot rocking by 0.5 deg rms fail the plain test under the
/// true alignment on most pairs (mean inlier ratio 0.16), and every pair
/// whose relative tilt is within the 1 deg bound passes it again once the
/// later camera's tilt is estimated from the tracks (0.92 over all pairs,
/// the rest tilting beyond the bound); without rocking the allowance finds
/// no tilt and changes nothing. The tilt is never about the vertical (the
/// yaw is the floor's and the LiDAR's).
#[test]
fn tilt_allowance_explains_a_rocking_camera() {
    use layoutd_fusion::align::epipolar::evaluate_with_tilt;
    let test = EpipolarTest::Sampson { max_px: 1.5 };
    let max_tilt = 1f64.to_radians();
    for rocking in [0.0, 0.5] {
        let (mut plain_sum, mut tilted_sum, mut pairs, mut within) = (0.0, 0.0, 0, 0);
        for seed in 0..4u64 {
            let mut cfg = exact(seed, seed % 2 == 1, false);
            cfg.rocking_deg = rocking;
            cfg.keyframes = 10;
            let scene = generate(&cfg);
            let k = scene.k;
            for kf in scene.keyframes.iter().skip(1) {
                let h = kf.extrinsic.hypothesis(kf.input.r_g, cfg.mirrored);
                let motion = kf.input.lidar_motion_from_prev;
                let norm = NormalisedTracks::new(&k, &kf.input.tracks);
                let plain = evaluate(&h, &k, &motion, &norm, &test, None).ratio();
                let (with, w) = evaluate_with_tilt(&h, &k, &motion, &norm, &test, max_tilt);
                let up = h.camera_rotation_in_world().transpose() * Vector3::z();
                assert!(w.dot(&up).abs() < 1e-9, "tilt {w} has a yaw component");
                assert!(w.norm() <= max_tilt + 1e-12);
                assert!(with.ratio() >= plain, "the allowance never loses inliers");
                if rocking == 0.0 {
                    assert!(plain > 0.999, "exact tracks: {plain}");
                    assert!(w.norm() < 1e-6, "no rocking, no tilt: {w}");
                }
                // Within the bound the estimated tilt is exact: every
                // (exact) track is an inlier again. Pairs whose camera
                // tilted by more than the bound stay partly explained.
                if w.norm() < max_tilt - 1e-9 {
                    assert!(with.ratio() > 0.99, "tilt {w}: ratio {}", with.ratio());
                    within += 1;
                }
                plain_sum += plain;
                tilted_sum += with.ratio();
                pairs += 1;
            }
        }
        let (plain, tilted) = (plain_sum / pairs as f64, tilted_sum / pairs as f64);
        println!(
            "rocking {rocking} deg: mean inlier ratio {plain:.3} plain, {tilted:.3} with the allowance; {within} of {pairs} pairs within the bound"
        );
        if rocking > 0.0 {
            assert!(plain < 0.6, "rocking breaks the plain test: {plain}");
            assert!(tilted > 0.85, "the allowance explains most of it: {tilted}");
            assert!(
                within * 3 >= pairs * 2,
                "{within} of {pairs} within the bound"
            );
        }
    }
}
