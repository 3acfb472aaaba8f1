//! 1920x1080 camera frame and label renders of the `room` and `cluttered`
//! scenarios at a mid-path keyframe, one core (target: frame <= 100 ms, docs/design.md §13).

use criterion::{criterion_group, criterion_main, Criterion};
use layoutd_fusion::render::{render_labels_into, RenderOptions, Scene};
use layoutd_sim::{Scenario, Simulator};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    for name in ["room", "cluttered"] {
        let sim = Simulator::new(Scenario::builtin(name).expect("builtin")).expect("builds");
        let kf = sim.keyframes()[sim.keyframes().len() / 2];
        c.bench_function(&format!("frame_1920x1080_{name}"), |b| {
            b.iter(|| black_box(sim.frame_at(kf.frame_ns)))
        });
        c.bench_function(&format!("labels_1920x1080_{name}"), |b| {
            b.iter(|| black_box(sim.labels_at(kf.frame_ns)))
        });
        // The fusion's use: floor plan only, buffer reused.
        let plan = Scene::from_walls(&sim.world().plan(), 0.0, 2.5).expect("plan");
        let intr = sim.intrinsics();
        let pose = sim.t_world_cam_at(kf.frame_ns);
        let mut out = vec![0u8; (intr.width * intr.height) as usize];
        c.bench_function(&format!("plan_labels_1920x1080_{name}"), |b| {
            b.iter(|| {
                render_labels_into(
                    &plan,
                    &intr,
                    &pose,
                    &RenderOptions::default(),
                    black_box(&mut out),
                )
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
