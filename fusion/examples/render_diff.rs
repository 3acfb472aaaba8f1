//! The scanline segmentation renderer against the per-pixel reference on the
//! paper's scenes (docs/design.md §7.4): the LiDAR-only floor plan of each scene (the
//! engine's wall map and plan builder, as `tests/layout_scenes.rs`), a camera
//! on the robot at every scan (0.73 m up, pitched down 25 degrees, looking
//! forward, left, back and right of the LiDAR), both renderers at 1920x1080;
//! prints the pixels that differ (and how many of them are floor against
//! beyond, the grown region's outline) and the time of each renderer.
//!
//! `cargo run -p layoutd-fusion --release --example render_diff -- [SCENE|DIR...]`
//! (a SCENE of the paper's dataset, or a DIR in its format, e.g. one the
//! simulator wrote with `layoutctl sim`).

#[path = "../tests/scene_plan/mod.rs"]
mod scene_plan;

use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::engine::layout::{render_plan, render_plan_per_pixel, FloorPlan, BEYOND_LABEL};
use layoutd_fusion::geometry::Se2;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use scene_plan::scene_plan;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The LiDAR-only plan of a scene and the LiDAR pose of every scan.
fn plan_of(root: &std::path::Path, name: &str) -> Option<(FloorPlan, Vec<Se2>)> {
    let scene = scene_plan(root, name).ok()?;
    let poses = scene.scans.iter().map(|(p, _)| *p).collect();
    Some((scene.plan, poses))
}

/// A camera on the robot at `pose`, `yaw` from the LiDAR's x axis.
fn camera(pose: &Se2, yaw: f64) -> Isometry3<f64> {
    let (pitch, height) = (25f64.to_radians(), 0.73);
    let a = pose.theta + yaw;
    let z = Vector3::new(a.cos() * pitch.cos(), a.sin() * pitch.cos(), -pitch.sin());
    let x = Vector3::new(a.sin(), -a.cos(), 0.0);
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::new(pose.x, pose.y, height),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

fn main() {
    let root = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset"
    ));
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scenes: Vec<String> = if args.is_empty() {
        vec!["noncluttered-scene".into(), "cluttered-scene".into()]
    } else {
        args
    };
    let intr = Intrinsics::paper_dataset();
    for name in scenes {
        let dir = if name.contains('/') {
            PathBuf::from(&name)
        } else {
            root.join(&name)
        };
        let Some((plan, poses)) = plan_of(&dir, &name) else {
            println!("skipped: no scans under {}", dir.display());
            continue;
        };
        let (mut frames, mut pixels, mut differ, mut region_band) =
            (0usize, 0usize, 0usize, 0usize);
        let mut worst = 0usize;
        let mut t_ref = Duration::ZERO;
        let mut t_fast: Vec<Duration> = Vec::new();
        for pose in &poses {
            for k in 0..4 {
                let t = camera(pose, k as f64 * std::f64::consts::FRAC_PI_2);
                let t0 = Instant::now();
                let fast = render_plan(&plan, &intr, &t);
                let t1 = Instant::now();
                let reference = render_plan_per_pixel(&plan, &intr, &t);
                t_ref += t1.elapsed();
                t_fast.push(t1 - t0);
                let (Some(fast), Some(reference)) = (fast, reference) else {
                    continue;
                };
                frames += 1;
                pixels += fast.len();
                let mut here = 0;
                for (f, r) in fast.iter().zip(&reference) {
                    if f != r {
                        here += 1;
                        let pair = (*f.min(r), *f.max(r));
                        region_band += usize::from(pair == (0, BEYOND_LABEL));
                    }
                }
                differ += here;
                worst = worst.max(here);
            }
        }
        t_fast.sort();
        if frames == 0 {
            println!("{name}: no frame rendered");
            continue;
        }
        println!(
            "{name}: {} walls, region of {} vertices, {frames} frames 1920x1080: \
             {differ} of {pixels} pixels differ ({:.5} %), {region_band} of them floor/beyond; \
             worst frame {worst} ({:.4} %); scanline median {:.2} ms (max {:.2}), \
             per pixel mean {:.2} ms",
            plan.walls.len(),
            plan.region.len(),
            100.0 * differ as f64 / pixels as f64,
            100.0 * worst as f64 / (intr.width * intr.height) as f64,
            t_fast[t_fast.len() / 2].as_secs_f64() * 1e3,
            t_fast[t_fast.len() - 1].as_secs_f64() * 1e3,
            t_ref.as_secs_f64() * 1e3 / frames as f64,
        );
    }
}
