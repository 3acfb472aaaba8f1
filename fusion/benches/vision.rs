//! Vision front end on the paper's 1920x1080 keyframes, one core.
//!
//! `cargo bench -p layoutd-fusion --bench vision`. Skips (with a message)
//! when the dataset is absent.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use layoutd_fusion::camera::Intrinsics;
use layoutd_fusion::vision::corners::{self, CornerParams};
use layoutd_fusion::vision::klt::{self, KltParams};
use layoutd_fusion::vision::lines::{self, LineParams};
use layoutd_fusion::vision::pyramid::Pyramid;
use layoutd_fusion::vision::vanishing::{estimate_vertical_vp, VpParams};
use layoutd_fusion::vision::{FrontEnd, FrontEndParams, GrayImage};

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

fn bench(c: &mut Criterion) {
    let (Some(a), Some(b)) = (load(60), load(61)) else {
        println!("skipped: dataset images not found");
        return;
    };
    let intr = Intrinsics::paper_dataset();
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
