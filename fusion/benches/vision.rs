//! Vision front end on the paper's 1920x1080 keyframes, one core.
//!
//! `cargo bench -p layoutd-fusion --bench vision`. Skips (with a message)
//! when the dataset is absent, except the turn's axis, which runs on
//! synthetic tracks.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::vision::corners::{self, CornerParams};
use layoutd_fusion::vision::klt::{self, KltParams};
use layoutd_fusion::vision::lines::{self, LineParams};
use layoutd_fusion::vision::pyramid::Pyramid;
use layoutd_fusion::vision::turn_axis::{turn_axis, TurnAxisParams};
use layoutd_fusion::vision::vanishing::{estimate_vertical_vp, VpParams};
use layoutd_fusion::vision::{FrontEnd, FrontEndParams, GrayImage};
use nalgebra::{Point2, Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn load(n: usize) -> Option<GrayImage> {
    let p = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/lidar-camera-dataset/noncluttered-scene/images"
    ))
    .join(format!("undist{n}.jpg"));
    let img = image::open(&p).ok()?.to_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    GrayImage::from_vec(img.into_raw(), w, h).ok()
}

/// `n` tracks of points 1-6 m away seen by a camera tilted 10 deg that
/// turns 8 deg about the vertical and moves 12 cm along the floor, with
/// 0.3 px of noise.
fn turn_tracks(intr: &Intrinsics, n: usize) -> Vec<(Point2<f64>, Point2<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let v = Rotation3::from_euler_angles(0.1745, 0.0, 0.02) * Vector3::y();
    let r = Rotation3::from_axis_angle(&Unit::new_normalize(v), 8f64.to_radians());
    let t = v.cross(&Vector3::x()).normalize() * 0.12;
    let mut out = Vec::new();
    while out.len() < n {
        let p = Point2::new(rng.random_range(0.0..1920.0), rng.random_range(0.0..1080.0));
        let x = intr.k_inv() * Vector3::new(p.x, p.y, 1.0) * rng.random_range(1.0..6.0);
        let q = intr.k() * (r * x + t);
        if q.z <= 0.2 {
            continue;
        }
        let nz = rng.random_range(-0.3..0.3);
        out.push((p, Point2::new(q.x / q.z + nz, q.y / q.z - nz)));
    }
    out
}

fn bench(c: &mut Criterion) {
    let intr = Intrinsics::paper_dataset();
    for n in [300, 1000] {
        let tracks = turn_tracks(&intr, n);
        let tp = TurnAxisParams::default();
        c.bench_function(&format!("vision/turn_axis_{n}_tracks"), |bch| {
            bch.iter(|| turn_axis(&tracks, &intr, 8f64.to_radians(), &tp).map(|a| a.angle_rad))
        });
    }
    let (Some(a), Some(b)) = (load(60), load(61)) else {
        println!("skipped: dataset images not found");
        return;
    };
    let params = FrontEndParams::default();
    let mut g = c.benchmark_group("vision");
    g.sample_size(20);

    // The whole front end for one keyframe pair: both frames (pyramid,
    // corners, lines, vanishing point) and KLT forward + backward.
    g.bench_function("frontend_pair", |bch| {
        bch.iter(|| {
            let mut fe = FrontEnd::new(intr, params.clone());
            let fa = fe.process(&a.view()).expect("calibrated size");
            let fb = fe.process(&b.view()).expect("calibrated size");
            fe.track(&fa, &fb, None).len()
        })
    });
    // Steady state: per new keyframe, one frame processed and one pair tracked.
    let mut fe = FrontEnd::new(intr, params.clone());
    let fa = fe.process(&a.view()).expect("calibrated size");
    g.bench_function("frontend_keyframe", |bch| {
        bch.iter(|| {
            let fb = fe.process(&b.view()).expect("calibrated size");
            fe.track(&fa, &fb, None).len()
        })
    });

    let kp = KltParams::default();
    g.bench_function("pyramid", |bch| {
        bch.iter(|| Pyramid::build(&a.view(), kp.levels).num_levels())
    });
    let pa = Pyramid::build(&a.view(), kp.levels);
    let pb = Pyramid::build(&b.view(), kp.levels);
    let cp = CornerParams::default();
    g.bench_function("corners", |bch| {
        bch.iter(|| corners::detect(&pa, &cp).len())
    });
    let pts = corners::detect(&pa, &cp);
    g.bench_function("klt_forward_backward", |bch| {
        bch.iter(|| klt::track(&pa, &pb, &pts, None, &kp).len())
    });
    let lp = LineParams::default();
    g.bench_function("lines_half_size", |bch| {
        bch.iter(|| lines::detect_segments(&pa.level(1), 2.0, &lp).len())
    });
    let segs = lines::detect_segments(&pa.level(1), 2.0, &lp);
    let (vert, _) = lines::split_vertical(&segs, None, &lp);
    let vp = VpParams::default();
    g.bench_function("vanishing_point", |bch| {
        bch.iter(|| estimate_vertical_vp(&vert, &intr, None, &vp).map(|e| e.inliers.len()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
