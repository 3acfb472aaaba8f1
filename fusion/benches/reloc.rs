//! One global relocalisation attempt (`layoutd_fusion::map::reloc`; the
//! target: under 200 ms per attempt) and building the relocaliser
//! (the likelihood pyramid, once per restored map).
//!
//! The map is a 12 x 8 m L-shaped room with three boxes; the scan is
//! 1600 samples ray-cast from inside it with 1.5 cm range noise, as the
//! daemon's first keyframe after a restart gives it.

use criterion::{criterion_group, criterion_main, Criterion};
use layoutd_fusion::geometry::{Se2, Segment2};
use layoutd_fusion::map::reloc::{RelocParams, Relocaliser};
use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn walls() -> Vec<Segment2> {
    let poly = [
        (-6.0, -4.0),
        (6.0, -4.0),
        (6.0, 1.5),
        (4.5, 1.5),
        (4.5, 4.0),
        (-6.0, 4.0),
    ];
    let mut w: Vec<Segment2> = (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1))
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
            w.push(Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1)));
        }
    }
    w
}

fn scan(walls: &[Segment2], pose: &Se2, seed: u64) -> Vec<Point2<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let o = Point2::new(pose.x, pose.y);
    (0..1600)
        .filter_map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 1600.0;
            let dir = Vector2::new((pose.theta + a).cos(), (pose.theta + a).sin());
            let t = walls
                .iter()
                .filter_map(|s| {
                    let e = s.b - s.a;
                    let den = dir.x * e.y - dir.y * e.x;
                    if den == 0.0 {
                        return None;
                    }
                    let q = s.a - o;
                    let t = (q.x * e.y - q.y * e.x) / den;
                    let u = (q.x * dir.y - q.y * dir.x) / den;
                    (t > 1e-9 && (0.0..=1.0).contains(&u)).then_some(t)
                })
                .fold(f64::INFINITY, f64::min);
            let r = t + 0.015 * (rng.random::<f64>() - 0.5) * 2.0 * 1.7;
            (t.is_finite() && r > 0.5).then(|| Point2::new(r * a.cos(), r * a.sin()))
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let w = walls();
    let reloc = Relocaliser::new(&w, RelocParams::default());
    let truth = Se2::new(-2.3, 1.1, 2.4);
    let points = scan(&w, &truth, 7);
    let found = reloc.localise(&points).pose().expect("localised");
    assert!((found.x - truth.x).hypot(found.y - truth.y) < 0.05);
    c.bench_function("reloc/global_attempt_12x8m", |b| {
        b.iter(|| black_box(reloc.localise(black_box(&points))))
    });
    c.bench_function("reloc/localise_near_1m_30deg", |b| {
        let guess = Se2::new(-2.0, 1.5, 2.2);
        b.iter(|| black_box(reloc.localise_near(black_box(&points), &guess, 1.0, 0.5)))
    });
    // What the daemon does at every keyframe while localised: the
    // point-to-wall refinement from the predicted pose.
    c.bench_function("reloc/track_refine", |b| {
        let predicted = Se2::new(truth.x + 0.05, truth.y - 0.03, truth.theta + 0.01);
        b.iter(|| black_box(reloc.refine(black_box(&points), &predicted)))
    });
    c.bench_function("reloc/build_pyramid_12x8m", |b| {
        b.iter(|| black_box(Relocaliser::new(black_box(&w), RelocParams::default())))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
