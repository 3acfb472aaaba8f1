//! The LiDAR's free space keeps wall tracks out of the floor's motion
//! (`align::free_space`), and a pair that shows no floor neither supports
//! nor fails a hypothesis. Synthetic scenes with a known extrinsic.

mod align_common;

use align_common::{gate_open, generate, GenConfig};
use layoutd_fusion::align::free_space::RangeProfile;
use layoutd_fusion::align::ransac::PairObs;
use layoutd_fusion::align::{AlignParams, Aligner, AlignmentState};
use std::sync::Arc;

#[test]
fn wall_tracks_are_kept_out_of_the_floor_fit() {
    let params = AlignParams::default();
    let (mut walls, mut walls_kept, mut floors, mut floors_kept) = (0, 0, 0, 0);
    for seed in 0..20u64 {
        let mut cfg = GenConfig::new(9100 + seed);
        cfg.keyframes = 4;
        cfg.mirrored = seed % 2 == 1;
        let scene = generate(&cfg);
        for w in scene.keyframes.windows(2) {
            let (prev, kf) = (&w[0], &w[1]);
            let pair = PairObs::new(
                1,
                kf.input.lidar_motion_from_prev,
                kf.input.tracks.clone(),
                kf.input.r_g,
                &scene.k,
                &params,
            )
            .with_free_space(RangeProfile::from_points(&prev.lidar_points).map(Arc::new));
            let h = prev.extrinsic.hypothesis(kf.input.r_g, cfg.mirrored);
            let td = h.topdown(&scene.k);
            let kept = pair.floor_candidates(&h, &td, &pair.tracks);
            for (t, kind) in kf.input.tracks.iter().zip(&kf.track_kind) {
                // Only tracks below the horizon can be taken for floor.
                if td.to_q(&t.0).is_none() {
                    continue;
                }
                let k = kept.contains(t);
                match kind {
                    Some(true) => {
                        floors += 1;
                        floors_kept += usize::from(k);
                    }
                    Some(false) => {
                        walls += 1;
                        walls_kept += usize::from(k);
                    }
                    None => {}
                }
            }
        }
    }
    println!("floor tracks kept {floors_kept}/{floors}, wall tracks kept {walls_kept}/{walls}");
    assert!(
        walls > 100 && floors > 1000,
        "{walls} wall, {floors} floor tracks"
    );
    assert!(
        walls_kept * 10 < walls,
        "{walls_kept} of {walls} wall tracks kept"
    );
    assert!(
        floors_kept * 10 > floors * 8,
        "{floors_kept} of {floors} floor tracks kept"
    );
}

#[test]
fn a_pair_that_shows_no_floor_neither_supports_nor_fails() {
    let mut cfg = GenConfig::new(77);
    cfg.keyframes = 24;
    cfg.min_turn_deg = 8.0;
    let scene = generate(&cfg);
    let mut al = Aligner::new(gate_open(), scene.k);
    let mut next = 0;
    while next + 1 < scene.keyframes.len() {
        let st = al.push(scene.keyframes[next].input.clone());
        next += 1;
        if next >= 8 && st.state == AlignmentState::Tracking {
            break;
        }
    }
    assert_eq!(
        al.status().state,
        AlignmentState::Tracking,
        "the scene aligns"
    );
    let support = al.best_tracked().expect("a best").support;
    // The next pair with its floor tracks removed: the camera sees only wall.
    let kf = &scene.keyframes[next];
    let mut input = kf.input.clone();
    input.tracks = kf
        .input
        .tracks
        .iter()
        .zip(&kf.track_kind)
        .filter(|(_, k)| **k == Some(false))
        .map(|(t, _)| *t)
        .collect();
    assert!(
        input.tracks.len() > 30,
        "{} wall tracks",
        input.tracks.len()
    );
    let st = al.push(input);
    let best = al.best_tracked().expect("still a best");
    assert_eq!(st.state, AlignmentState::Tracking);
    assert_eq!(best.failures, 0, "a pair without floor is not a failure");
    assert_eq!(best.support, support, "nor support");
}
