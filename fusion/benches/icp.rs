//! ICP of two 1600-point scans (target: at most 1 ms on one core, docs/design.md §13).
//!
//! Scans are ray-cast in a 12 x 8 m room with clutter boxes, 1.5 cm range
//! noise, 10 cm and 3 degrees apart: the keyframe spacing of the daemon.
//! `align_scans` includes building the target (index + normals), as a
//! scan-to-scan match does; `align_prepared` reuses a target, as matching
//! against the local map does.

use criterion::{criterion_group, criterion_main, Criterion};
use layoutd_dataset::Return;
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::lidar::filter::{filter_scan, FilterParams};
use layoutd_fusion::lidar::icp::{align, align_to, IcpParams, IcpTarget};
use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn walls() -> Vec<(Point2<f64>, Point2<f64>)> {
    let poly = [
        (-6.0, -4.0),
        (6.0, -4.0),
        (6.0, 1.5),
        (4.5, 1.5),
        (4.5, 4.0),
        (-6.0, 4.0),
    ];
    let mut w: Vec<(Point2<f64>, Point2<f64>)> = (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            (Point2::new(a.0, a.1), Point2::new(b.0, b.1))
        })
        .collect();
    for (cx, cy, h) in [(-4.8, -3.0, 0.35), (2.0, 3.2, 0.3), (0.5, -1.5, 0.25)] {
        let c = [
            (cx - h, cy - h),
            (cx + h, cy - h),
            (cx + h, cy + h),
            (cx - h, cy + h),
        ];
        for i in 0..4 {
            let (a, b) = (c[i], c[(i + 1) % 4]);
            w.push((Point2::new(a.0, a.1), Point2::new(b.0, b.1)));
        }
    }
    w
}

fn scan(pose: &Se2, rng: &mut ChaCha8Rng) -> Vec<Point2<f64>> {
    let walls = walls();
    let returns: Vec<Return> = (0..1600)
        .filter_map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 1600.0;
            let d = Vector2::new((pose.theta + a).cos(), (pose.theta + a).sin());
            let o = Point2::new(pose.x, pose.y);
            let mut best = f64::INFINITY;
            for (p, q) in &walls {
                let e = q - p;
                let den = d.x * e.y - d.y * e.x;
                if den.abs() < 1e-12 {
                    continue;
                }
                let w = p - o;
                let t = (w.x * e.y - w.y * e.x) / den;
                let u = (w.x * d.y - w.y * d.x) / den;
                if t > 0.0 && (0.0..=1.0).contains(&u) {
                    best = best.min(t);
                }
            }
            // Box-Muller noise, 1.5 cm.
            let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
            let n = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            best.is_finite().then_some(Return {
                angle: a,
                range: best + 0.015 * n,
                quality: 47,
            })
        })
        .collect();
    filter_scan(&returns, &FilterParams::default())
}

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let a = scan(&Se2::new(-1.0, 0.3, 0.1), &mut rng);
    let b = scan(&Se2::new(-0.9, 0.33, 0.15), &mut rng);
    assert!(
        a.len() >= 1550 && b.len() >= 1550,
        "{} {}",
        a.len(),
        b.len()
    );
    let params = IcpParams::default();
    c.bench_function("icp_align_scans_1600", |bench| {
        bench.iter(|| {
            align(black_box(&a), black_box(&b), &Se2::identity(), &params).expect("converges")
        })
    });
    let target = IcpTarget::new(&b, &params).expect("target");
    c.bench_function("icp_align_prepared_1600", |bench| {
        bench.iter(|| {
            align_to(black_box(&a), &target, &Se2::identity(), &params).expect("converges")
        })
    });
    c.bench_function("icp_target_build_1600", |bench| {
        bench.iter(|| IcpTarget::new(black_box(&b), &params).expect("target"))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
