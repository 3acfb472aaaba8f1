//! A restart through the pipeline on the paper's non-cluttered scene: the
//! state saved after the first keyframes is restored as a prior; until an
//! alignment is confirmed by new keyframes, the state to save keeps the
//! restored map (the few walls of the first keyframes after a restart must
//! not overwrite the map of the whole first run), and once one is, the new
//! map is saved.

mod paper_scene;

use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::engine::EngineParams;
use layoutd_fusion::pipeline::{check_restored, Pipeline, Selection};
use paper_scene::feed;

/// The engine's defaults with the usability gate's tolerances widened: this
/// test is about what is saved until an alignment is confirmed, not about
/// the gate (fusion/tests/align_gate.rs). On this real scene the gate's
/// default 3 sigma is not reached within the restart's 40 keyframes
/// (measured: heading 3 sigma 0.70 deg and position 1.9 cm at keyframe 59,
/// against 0.3 deg / 2 cm), so with the defaults nothing would ever be
/// confirmed here and the saved map could not be tested.
fn params() -> EngineParams {
    let mut params = EngineParams::new(Intrinsics::paper_dataset());
    params.segmentation_size = None;
    params.align.usable_rotation_3sigma = 1.5f64.to_radians();
    params.align.usable_position_3sigma = 0.04;
    // The default height tolerance: at 2 cm the restart confirmed at
    // keyframe 45 with 3 sigma at 2.00 cm, and a run whose pairs follow the
    // vertical (docs/design.md §6.8) hovers at 2.01-2.1 cm; the save rule
    // under test, not the confirmation's speed, needs the confirmation.
    params.align.usable_height_3sigma = 0.025;
    params
}

#[test]
fn saves_keep_the_restored_map_until_an_alignment_is_confirmed() {
    let Some(scene) = paper_scene::scene("noncluttered-scene") else {
        return;
    };
    let mut first = Pipeline::new(params(), None, Selection::EveryScan);
    for n in 1..=20 {
        feed(&mut first, &scene, n);
    }
    let saved = first.keyframes().persisted_state();
    assert!(saved.alignment.is_some(), "aligned within 20 keyframes");
    assert!(!saved.walls.is_empty(), "a map");
    check_restored(&saved, &params().align).expect("a real state is plausible");

    // The restart: new keyframes (the scene from keyframe 21 on).
    let mut second = Pipeline::new(params(), Some(saved.clone()), Selection::EveryScan);
    let mut confirmed_at = None;
    for n in 21..=60 {
        feed(&mut second, &scene, n);
        let stage = second.keyframes();
        let engine_walls = stage.engine().state().walls;
        let persisted = stage.persisted_state();
        let s = stage.status();
        if s.usable && s.state == layoutd_fusion::align::AlignmentState::Tracking {
            // Confirmed: the new map is the one saved.
            assert_eq!(persisted.walls, engine_walls, "keyframe {n}");
            confirmed_at = Some(n);
            break;
        }
        assert!(
            !engine_walls.is_empty(),
            "keyframe {n}: the new map has walls"
        );
        assert_eq!(
            persisted.walls, saved.walls,
            "keyframe {n}: unconfirmed, the restored map is what is saved"
        );
        assert!(persisted.epoch >= saved.epoch, "epochs never go back");
    }
    let n = confirmed_at.expect("an alignment confirmed within 40 keyframes of the restart");
    println!("confirmed at keyframe {n} (restart at 21)");
}
