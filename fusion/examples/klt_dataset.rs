//! Forward-backward KLT track counts over all consecutive keyframe pairs of
//! the paper's scenes (the reference is OpenCV goodFeaturesToTrack with 1000
//! corners + calcOpticalFlowPyrLK 21x21, 3 levels: median 318 / p10 103 on the
//! non-cluttered scene, 117 / 46 on the cluttered one).
//!
//! Run: `cargo run --release -p layoutd-fusion --example klt_dataset [DATASET_DIR] [--prior HEIGHT_M [--yaw DEG]]`
//!
//! `--prior HEIGHT_M` adds the experiment with a floor-homography motion prior
//! built from the authors' pose.txt, the vanishing point and an assumed camera
//! height (camera at the LiDAR origin, looking along the LiDAR's x axis
//! turned by `--yaw`, default 0).

use std::path::{Path, PathBuf};
use std::time::Instant;

use layoutd_dataset::parse_poses;
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::vision::corners::{self, CornerParams};
use layoutd_fusion::vision::klt::{self, KltParams};
use layoutd_fusion::vision::lines::{self, LineParams};
use layoutd_fusion::vision::pyramid::Pyramid;
use layoutd_fusion::vision::topdown::{floor_homography, TopDown};
use layoutd_fusion::vision::vanishing::{estimate_vertical_vp, VpAccumulator, VpParams};
use layoutd_fusion::vision::GrayImage;
use nalgebra::{Matrix2, Vector2};

fn load_gray(scene: &Path, n: usize) -> Option<GrayImage> {
    let img = image::open(scene.join("images").join(format!("undist{n}.jpg")))
        .ok()?
        .to_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    GrayImage::from_vec(img.into_raw(), w, h).ok()
}

fn percentile(v: &[usize], q: f64) -> usize {
    let mut s = v.to_vec();
    s.sort_unstable();
    s[((s.len() - 1) as f64 * q).round() as usize]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let mut root = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset"
    ));
    let mut height: Option<f64> = None;
    let mut yaw_deg = 0.0f64;
    let mut i = 1;
    while i < args.len() {
        if args[i] == "--yaw" {
            yaw_deg = args.get(i + 1).ok_or("--yaw needs degrees")?.parse()?;
            i += 2;
        } else if args[i] == "--prior" {
            height = Some(args.get(i + 1).ok_or("--prior needs a height")?.parse()?);
            i += 2;
        } else {
            root = PathBuf::from(&args[i]);
            i += 1;
        }
    }
    if !root.is_dir() {
        println!("skipped: dataset not found at {}", root.display());
        return Ok(());
    }
    let intr = Intrinsics::paper_dataset();
    let cp = CornerParams::default();
    let kp = KltParams::default();
    for scene in ["noncluttered-scene", "cluttered-scene"] {
        let dir = root.join(scene);
        let n = (1..)
            .take_while(|k| dir.join("images").join(format!("undist{k}.jpg")).is_file())
            .count();
        if n < 2 {
            println!("{scene}: no images");
            continue;
        }
        let poses: Vec<Se2> = match &height {
            Some(_) => parse_poses("pose.txt", &std::fs::read_to_string(dir.join("pose.txt"))?)?
                .into_iter()
                .map(layoutd_fusion::geometry::Se2::from)
                .collect(),
            None => Vec::new(),
        };
        // Vertical direction for the prior: accumulated over the scene.
        let mut topdown: Option<TopDown> = None;
        if height.is_some() {
            let mut acc = VpAccumulator::new(VpParams::default());
            for k in (1..=n).step_by(3) {
                let Some(img) = load_gray(&dir, k) else {
                    continue;
                };
                let pyr = Pyramid::build(&img.view(), 2);
                let segs = lines::detect_segments(&pyr.level(1), 2.0, &LineParams::default());
                let (vert, _) = lines::split_vertical(&segs, None, &LineParams::default());
                if let Ok(e) = estimate_vertical_vp(&vert, &intr, None, &VpParams::default()) {
                    acc.push(&e);
                }
            }
            topdown = acc
                .direction()
                .and_then(|d| TopDown::from_vertical(&intr, &d));
        }
        let mut counts = Vec::new();
        let mut counts_prior = Vec::new();
        let mut times = Vec::new();
        let mut prev = load_gray(&dir, 1).map(|im| Pyramid::build(&im.view(), kp.levels));
        for k in 2..=n {
            let Some(img) = load_gray(&dir, k) else {
                continue;
            };
            let next = Pyramid::build(&img.view(), kp.levels);
            if let Some(p) = &prev {
                let t0 = Instant::now();
                let pts = corners::detect(p, &cp);
                let tr = klt::track(p, &next, &pts, None, &kp);
                times.push(t0.elapsed().as_secs_f64() * 1e3);
                counts.push(tr.iter().filter(|t| t.is_ok()).count());
                if let (Some(h), Some(td)) = (height, &topdown) {
                    if k - 1 < poses.len() && k >= 2 {
                        // Motion of points from keyframe i to j: x_j = R^l x_i + t^l.
                        let rel = poses[k - 1].inverse().compose(&poses[k - 2]);
                        // Camera looks along the LiDAR x axis rotated by `yaw`
                        // (top-down X = -y_l, Y = -x_l for yaw 0: a mirror).
                        let (sy, cy) = yaw_deg.to_radians().sin_cos();
                        let m = Matrix2::new(cy, -sy, sy, cy) * Matrix2::new(0.0, -1.0, -1.0, 0.0);
                        let hf = floor_homography(
                            td,
                            &rel.rotation(),
                            &rel.translation(),
                            h,
                            &m,
                            &Vector2::zeros(),
                        );
                        let trp = klt::track(p, &next, &pts, hf.as_ref(), &kp);
                        counts_prior.push(trp.iter().filter(|t| t.is_ok()).count());
                    }
                }
            }
            prev = Some(next);
        }
        times.sort_by(f64::total_cmp);
        println!(
            "{scene}: {} pairs, tracks passing 1 px FB: median {} p10 {} min {} max {}; corners+KLT(fwd+bwd) median {:.1} ms",
            counts.len(),
            percentile(&counts, 0.5),
            percentile(&counts, 0.1),
            counts.iter().min().copied().unwrap_or(0),
            counts.iter().max().copied().unwrap_or(0),
            times[times.len() / 2]
        );
        if !counts_prior.is_empty() {
            println!(
                "{scene}: with pose.txt floor prior (height {:.2} m): median {} p10 {}",
                height.unwrap_or(0.0),
                percentile(&counts_prior, 0.5),
                percentile(&counts_prior, 0.1)
            );
        }
    }
    Ok(())
}
