//! A loop closure's graph update (`layoutd_fusion::planar::global`; the
//! target: under 50 ms at 2000 keyframes, docs/design.md §8.4): one new loop
//! edge and the Gauss-Newton optimisation of the pose graph over every
//! keyframe.
//!
//! The graph is what the 10-lap soak measurement builds
//! (`cargo run --release -p layoutd-sim --example loop_closure`): 2000
//! keyframes round a 5 x 3 m loop, 0.15 m apart, the odometry over-turning
//! by 0.4 %, and a closure to the same place on an earlier lap every third
//! keyframe after the first lap (about 600 loop edges), already optimised.
//! Also the pruning at the bound (5000 nodes, docs/design.md §8.4): the same
//! loop at 5000 keyframes, pruned to one node in three (the places) and the
//! newest 200.

use criterion::{criterion_group, criterion_main, Criterion};
use layoutd_fusion::geometry::Se2;
use layoutd_fusion::lidar::motion_between;
use layoutd_fusion::planar::{GlobalGraph, LoopEdge, MotionEstimate};
use nalgebra::{Matrix3, Vector3};
use std::hint::black_box;

fn info(st: f64, sr: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(
        1.0 / (st * st),
        1.0 / (st * st),
        1.0 / (sr * sr),
    ))
}

/// True and odometry poses round the loop.
fn trajectory(n: usize) -> (Vec<Se2>, Vec<Se2>) {
    let side = [5.0, 3.0, 5.0, 3.0];
    let mut steps = Vec::new();
    for s in side {
        let k = (s / 0.15f64).round() as usize;
        for i in 0..k {
            let turn = if i + 1 == k {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            };
            steps.push(Se2::new(0.15, 0.0, turn));
        }
    }
    let mut truth = vec![Se2::identity()];
    let mut odo = vec![Se2::identity()];
    for i in 1..n {
        let s = steps[(i - 1) % steps.len()];
        truth.push(truth[i - 1].compose(&s));
        odo.push(odo[i - 1].compose(&Se2::new(s.x, s.y, s.theta * 1.004)));
    }
    (truth, odo)
}

fn graph(n: usize) -> (GlobalGraph, Vec<Se2>) {
    let (truth, odo) = trajectory(n);
    let mut g = GlobalGraph::new();
    for i in 0..n {
        let m = if i == 0 {
            Se2::identity()
        } else {
            motion_between(&odo[i - 1], &odo[i])
        };
        g.push(
            i as u64,
            odo[i],
            MotionEstimate {
                motion: m,
                information: info(0.013, 0.003),
            },
        );
    }
    let laps_len = trajectory_lap_len();
    for i in (laps_len..n).step_by(3) {
        g.add_loop(LoopEdge {
            from: i - laps_len,
            to: i,
            measurement: MotionEstimate {
                motion: motion_between(&truth[i - laps_len], &truth[i]),
                information: info(0.02, 0.3f64.to_radians()),
            },
        });
    }
    g.optimize(20, 1e-9);
    (g, truth)
}

/// Keyframes per lap of [`trajectory`].
fn trajectory_lap_len() -> usize {
    [5.0f64, 3.0, 5.0, 3.0]
        .iter()
        .map(|s| (s / 0.15).round() as usize)
        .sum()
}

fn bench(c: &mut Criterion) {
    for n in [500usize, 2000] {
        let (base, truth) = graph(n);
        let lap = trajectory_lap_len();
        let last = n - 1;
        let edge = LoopEdge {
            from: last - lap,
            to: last,
            measurement: MotionEstimate {
                // A closure 3 cm and 0.3 deg off where the graph has it.
                motion: motion_between(&truth[last - lap], &truth[last]).compose(&Se2::new(
                    0.03,
                    0.0,
                    0.3f64.to_radians(),
                )),
                information: info(0.02, 0.3f64.to_radians()),
            },
        };
        {
            let mut g = base.clone();
            g.add_loop(edge);
            eprintln!(
                "{n} keyframes, {} loop edges: {:?}",
                g.loops().len(),
                g.optimize(10, 1e-4)
            );
        }
        c.bench_function(&format!("loop_closure_graph_update_{n}_keyframes"), |b| {
            b.iter_batched(
                || base.clone(),
                |mut g| {
                    g.add_loop(edge);
                    black_box(g.optimize(10, 1e-4))
                },
                criterion::BatchSize::LargeInput,
            )
        });
    }
}

fn prune(c: &mut Criterion) {
    let n = 5000;
    let (base, _) = graph(n);
    c.bench_function("loop_closure_prune_5000_keyframes", |b| {
        b.iter_batched(
            || base.clone(),
            |mut g| black_box(g.prune(|i| i % 3 == 0 || i + 200 >= n).len()),
            criterion::BatchSize::LargeInput,
        )
    });
}

criterion_group!(benches, bench, prune);
criterion_main!(benches);
