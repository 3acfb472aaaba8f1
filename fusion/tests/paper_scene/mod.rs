//! The paper's scenes through the pipeline as the offline runner feeds them
//! (every scan a keyframe, with its undistorted image): shared by
//! `align_dataset_handedness.rs` and `pipeline_restore.rs`.
#![allow(dead_code)]

use layoutd_dataset::parse_scan;
use layoutd_fusion::pipeline::{FrameRef, Pipeline, PoseSource};
use std::path::{Path, PathBuf};

/// The scene's folder, or `None` (with a line saying so) when the paper's
/// data is not present.
pub fn scene(name: &str) -> Option<PathBuf> {
    let p = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset"
    ))
    .join(name);
    if p.is_dir() {
        Some(p)
    } else {
        println!("skipped: dataset not found at {}", p.display());
        None
    }
}

/// Feeds the scene's keyframe `n` (1-based: `lidar/N.txt`,
/// `images/undistN.jpg`) to `pipeline`; it must be fused.
pub fn feed(pipeline: &mut Pipeline, scene: &Path, n: usize) {
    let scan_path = scene.join("lidar").join(format!("{n}.txt"));
    let text = std::fs::read_to_string(&scan_path).expect("scan file");
    let returns = parse_scan(&scan_path.display().to_string(), &text).expect("scan parses");
    let img = image::open(scene.join("images").join(format!("undist{n}.jpg")))
        .expect("image decodes")
        .to_luma8();
    let (width, height) = (img.width(), img.height());
    let raw = img.into_raw();
    let frame = FrameRef {
        pixels: &raw,
        width,
        height,
    };
    let report = pipeline
        .push(&returns, n as u64, Some(frame), false)
        .expect("scan registers")
        .expect("every scan is a keyframe");
    assert_eq!(report.pose.source, PoseSource::Fused, "keyframe {n}");
}
