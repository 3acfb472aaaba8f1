//! The segmentation of a floor plan at 1920x1080 (docs/design.md §7.4; target, §13:
//! steps 3-7 in 20 ms, of which this render should take at most 4 ms):
//! the scanline renderer (`render_plan`) and the per-pixel reference
//! (`render_plan_per_pixel`), on a synthetic room seen through its door and,
//! when the paper's data is present, on the cluttered scene's LiDAR-only
//! plan from its middle scan.
//!
//! `taskset -c 1 cargo bench -p layoutd-fusion --bench render`

#[path = "../tests/scene_plan/mod.rs"]
mod scene_plan;

use criterion::{criterion_group, criterion_main, Criterion};
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::engine::layout::{render_plan, render_plan_per_pixel, FloorPlan, PlanWall};
use layoutd_fusion::geometry::{Se2, Segment2};
use nalgebra::{Isometry3, Matrix3, Point2, Rotation3, Translation3, UnitQuaternion, Vector3};
use scene_plan::scene_plan;
use std::hint::black_box;
use std::path::PathBuf;

// `camera`, `camera_rolled`, `room_with_door`: shared with the segmentation's tests.
include!("../tests/render_fixtures/mod.rs");

/// An 8 x 5 m room with a 1 m door in its far wall, an alcove, and the
/// explored floor a little inside the walls.
fn synthetic_room() -> FloorPlan {
    room_with_door((2.0, 3.0), 10)
}

/// The cluttered scene's LiDAR-only plan and the pose of its middle scan.
fn cluttered_scene() -> Option<(FloorPlan, Se2)> {
    let root = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset/cluttered-scene"
    ));
    let scene = scene_plan(&root, "cluttered-scene").ok()?;
    let (mid, _) = scene.scans.get(scene.scans.len() / 2)?;
    Some((scene.plan, *mid))
}

fn bench(c: &mut Criterion) {
    let intr = Intrinsics::paper_dataset();
    let mut cases = vec![("synthetic_room", synthetic_room(), camera(1.0, 1.5, 0.25))];
    match cluttered_scene() {
        Some((plan, pose)) => cases.push((
            "cluttered_scene",
            plan,
            camera(pose.x, pose.y, pose.theta + std::f64::consts::FRAC_PI_2),
        )),
        None => println!("skipped cluttered_scene: the paper's data is not present"),
    }
    for (name, plan, pose) in &cases {
        c.bench_function(&format!("render_plan_1920x1080_{name}"), |b| {
            b.iter(|| black_box(render_plan(plan, &intr, pose)))
        });
        c.bench_function(&format!("render_plan_per_pixel_1920x1080_{name}"), |b| {
            b.iter(|| black_box(render_plan_per_pixel(plan, &intr, pose)))
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
