//! One LiDAR revolution (1600 samples, 3 rays each for mixed pixels), at rest
//! at a keyframe and while driving, one core (target <= 1 ms, docs/design.md §13).

use criterion::{criterion_group, criterion_main, Criterion};
use layoutd_sim::{Scenario, Simulator};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    for name in ["room", "cluttered", "corridor"] {
        let sim = Simulator::new(Scenario::builtin(name).expect("builtin")).expect("builds");
        let k = sim.keyframes();
        let kf = k[k.len() / 2];
        c.bench_function(&format!("revolution_rest_{name}"), |b| {
            b.iter(|| black_box(sim.scan_at(kf.scan_start_ns)))
        });
        let moving = (kf.depart_ns + k[k.len() / 2 + 1].arrive_ns) / 2;
        c.bench_function(&format!("revolution_moving_{name}"), |b| {
            b.iter(|| black_box(sim.scan_at(moving)))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
