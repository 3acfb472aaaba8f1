//! Shared helpers of the vision integration tests: synthetic textures, warps,
//! and access to the paper's dataset.
#![allow(dead_code)]

use layoutd_fusion::vision::image::sample_bilinear;
use layoutd_fusion::vision::GrayImage;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A smooth random texture: value noise over several octaves (cells of
/// 64..4 px), bilinearly interpolated, scaled to 20..235.
pub fn texture(width: usize, height: usize, seed: u64) -> GrayImage {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut acc = vec![0.0f32; width * height];
    let mut amp = 1.0f32;
    for cell in [64usize, 32, 16, 8, 4] {
        let gw = width / cell + 2;
        let gh = height / cell + 2;
        let grid: Vec<f32> = (0..gw * gh).map(|_| rng.random::<f32>()).collect();
        for y in 0..height {
            let fy = y as f32 / cell as f32;
            let (iy, ay) = (fy as usize, fy.fract());
            for x in 0..width {
                let fx = x as f32 / cell as f32;
                let (ix, ax) = (fx as usize, fx.fract());
                let g = |i: usize, j: usize| grid[j * gw + i];
                let v = (1.0 - ay) * ((1.0 - ax) * g(ix, iy) + ax * g(ix + 1, iy))
                    + ay * ((1.0 - ax) * g(ix, iy + 1) + ax * g(ix + 1, iy + 1));
                acc[y * width + x] += amp * v;
            }
        }
        amp *= 0.7;
    }
    let (lo, hi) = acc
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
    GrayImage::from_fn(width, height, |x, y| {
        (20.0 + 215.0 * (acc[y * width + x] - lo) / (hi - lo)).round() as u8
    })
}

/// `out(x) = src(H^-1 x)` with bilinear resampling: the point p of `src`
/// appears at `H p` in the output.
pub fn warp(src: &GrayImage, h: &Matrix3<f64>) -> GrayImage {
    let hi = h.try_inverse().expect("invertible warp");
    let v = src.view();
    GrayImage::from_fn(src.width(), src.height(), |x, y| {
        let q = hi * Vector3::new(x as f64, y as f64, 1.0);
        sample_bilinear(&v, (q.x / q.z) as f32, (q.y / q.z) as f32).round() as u8
    })
}

/// The paper dataset's folder, or `None` (with a message) when absent.
pub fn dataset_dir() -> Option<std::path::PathBuf> {
    let p = std::path::PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset"
    ));
    if p.is_dir() {
        Some(p)
    } else {
        println!("skipped: dataset not found at {}", p.display());
        None
    }
}

/// Loads `images/undistN.jpg` of a scene as 8-bit gray.
pub fn load_gray(scene: &std::path::Path, n: usize) -> Option<GrayImage> {
    let path = scene.join("images").join(format!("undist{n}.jpg"));
    let img = image::open(&path).ok()?.to_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    GrayImage::from_vec(img.into_raw(), w, h).ok()
}

/// Number of images of a scene (undist1..undistN).
pub fn image_count(scene: &std::path::Path) -> usize {
    (1..)
        .take_while(|n| {
            scene
                .join("images")
                .join(format!("undist{n}.jpg"))
                .is_file()
        })
        .count()
}

/// Median of a slice (sorted copy).
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return f64::NAN;
    }
    s[s.len() / 2]
}
