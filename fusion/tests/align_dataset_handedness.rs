//! Handedness on the paper's own data (docs/design.md §4.4): the first 15 keyframes of
//! the non-cluttered scene through the engine, fed as the offline runner and
//! the daemon feed it.
//!
//! The truth for this recording, established from the data itself and not
//! from the aligner: with the dataset's convention (a return is
//! `(r cos a, r sin a)` with the recorded angles, poses from pose.txt), the
//! LiDAR frame is the *mirror image* of the world the camera sees. Whenever
//! pose.txt turns by more than 3.4 degrees between two images, the images
//! shift horizontally the opposite way from what a camera turning with an
//! upright LiDAR shows (phase correlation of the upper half of consecutive
//! images: 57 of 59 such pairs here, 36 of 36 in the cluttered scene, 93 of
//! 94 in the long corridor; the same check gives 87:23 upright on the
//! simulator's upright `room` and 56:25 mirrored on its `mirrored`). That
//! is what an upright RPLIDAR recorded with its native clockwise angles
//! gives. The mirrored alignment also puts the camera's optical axis along
//! the robot's direction of travel, as a forward-looking camera on a ground
//! robot must be (the LiDAR's x axis is mounted about 77 degrees off it). The
//! paper's floorPlan.txt agrees with the LiDAR map, i.e. it is in the
//! LiDAR's (mirrored) handedness too, which is why it cannot tell the
//! handedness relative to the camera apart.

mod paper_scene;

use layoutd_dataset::parse_poses;
use layoutd_fusion::align::HandednessMode;
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::engine::EngineParams;
use layoutd_fusion::pipeline::{KeyframeStage, Pipeline, Selection};
use std::path::PathBuf;

/// Keyframes used (keeps the test within a few seconds).
const KEYFRAMES: usize = 15;

fn scene() -> Option<PathBuf> {
    paper_scene::scene("noncluttered-scene")
}

/// Runs the pipeline over the first keyframes; returns its keyframe stage.
fn run(scene: &std::path::Path, mode: HandednessMode) -> KeyframeStage {
    let mut params = EngineParams::new(Intrinsics::paper_dataset());
    params.segmentation_size = None;
    params.align.handedness = mode;
    let mut pipeline = Pipeline::new(params, None, Selection::EveryScan);
    for n in 1..=KEYFRAMES {
        paper_scene::feed(&mut pipeline, scene, n);
    }
    pipeline.split().1
}

#[test]
fn noncluttered_scene_lidar_is_mirrored_relative_to_its_camera() {
    let Some(scene) = scene() else { return };
    let engine = run(&scene, HandednessMode::Auto);
    let h = engine
        .alignment()
        .cloned()
        .expect("an alignment within 15 keyframes");
    let status = engine.status();
    println!(
        "mirrored {}, d {:.3} m, phi {:.3}, o ({:.3}, {:.3}), inlier ratio {:.2}",
        h.mirrored, h.d, h.phi, h.o.x, h.o.y, status.inlier_ratio
    );
    assert!(h.mirrored, "handedness");
    assert!((0.5..1.0).contains(&h.d), "camera height {}", h.d);
    // Plausibility: the camera looks roughly along the direction of travel
    // (world = LiDAR frame un-mirrored; median heading of the LiDAR's steps
    // in its own frame, which the robot's wiggles spread by tens of degrees
    // because the LiDAR is off its turning centre): a sideways or backwards
    // camera would mean a wrong phi.
    let poses_path = scene.join("pose.txt");
    let text = std::fs::read_to_string(&poses_path).expect("pose.txt");
    let poses: Vec<_> = parse_poses(&poses_path.display().to_string(), &text)
        .expect("poses parse")
        .into_iter()
        .map(layoutd_fusion::geometry::Se2::from)
        .collect();
    let mut dirs: Vec<f64> = poses
        .windows(2)
        .take(KEYFRAMES)
        .filter_map(|w| {
            let step = w[0].inverse().compose(&w[1]);
            (step.x.hypot(step.y) > 0.03).then(|| (-step.y).atan2(step.x))
        })
        .collect();
    dirs.sort_by(f64::total_cmp);
    let travel = dirs[dirs.len() / 2];
    let axis = h.camera_pose_in_lidar().rotation * nalgebra::Vector3::z();
    let yaw = axis.y.atan2(axis.x);
    let diff = layoutd_fusion::geometry::wrap_angle(yaw - travel).to_degrees();
    println!(
        "optical axis yaw {:.1} deg, travel {:.1} deg",
        yaw.to_degrees(),
        travel.to_degrees()
    );
    assert!(
        diff.abs() < 35.0,
        "camera looks {diff:.1} deg off the travel"
    );
}

#[test]
fn noncluttered_scene_forced_upright_explains_nothing() {
    let Some(scene) = scene() else { return };
    let engine = run(&scene, HandednessMode::Upright);
    assert!(
        engine.alignment().is_none(),
        "an upright hypothesis was accepted: {:?}",
        engine.alignment()
    );
}
