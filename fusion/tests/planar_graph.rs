//! The sliding-window pose graph (docs/design.md §8.3): bounded memory, the
//! oldest node fixed, ICP edges to older keyframes and visual edges pulling
//! a drifting chain back, degenerate ICP edges filled by visual ones.

use layoutd_fusion::geometry::Se2;
use layoutd_fusion::lidar::motion_between;
use layoutd_fusion::planar::{
    fuse, motion_information_from_pose, EdgeKind, MotionEstimate, PoseGraph, PoseGraphParams,
};
use nalgebra::{Matrix3, Vector3};

/// A robot driving along x, turning slightly: poses in the map.
fn truth(n: usize) -> Vec<Se2> {
    (0..n)
        .map(|k| {
            let s = k as f64 * 0.18;
            Se2::new(s, 0.05 * (s * 0.7).sin(), 0.02 * (s * 0.7).cos())
        })
        .collect()
}

fn diag(x: f64, y: f64, t: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(x, y, t))
}

fn biased(m: &Se2, dx: f64) -> Se2 {
    Se2::new(m.x + dx, m.y, m.theta)
}

#[test]
fn window_is_bounded_and_oldest_node_is_fixed() {
    let poses = truth(30);
    let mut g = PoseGraph::new(PoseGraphParams {
        window: 6,
        ..PoseGraphParams::default()
    });
    for (k, p) in poses.iter().enumerate() {
        // Start every node 3 cm off; consecutive ICP edges are exact.
        g.add_node(k as u64, biased(p, 0.03));
        if k > 0 {
            let m = motion_between(&poses[k - 1], p);
            assert!(g.add_edge(
                k as u64 - 1,
                k as u64,
                EdgeKind::Icp,
                MotionEstimate {
                    motion: m,
                    information: diag(1e6, 1e6, 1e8),
                },
            ));
        }
        let oldest = g.ids().next().expect("a node");
        let before = g.pose(oldest).expect("in window");
        let rep = g.optimize();
        assert!(rep.final_error <= rep.initial_error + 1e-12);
        assert_eq!(g.pose(oldest), Some(before), "the oldest node moved");
        assert!(
            g.len() <= 6 && g.edge_count() <= 5,
            "{} {}",
            g.len(),
            g.edge_count()
        );
    }
    // The newest node's information: positive definite, and below a single
    // edge's (the chain from the fixed node accumulates uncertainty).
    let (last, _) = g.latest().expect("node");
    let info = g.information(last).expect("information");
    let eig = info.symmetric_eigen().eigenvalues;
    assert!(eig.iter().all(|e| *e > 0.0), "{eig}");
    assert!(info[(0, 0)] < 1e6 && info[(2, 2)] < 1e8, "{info}");
    assert!(g.information(g.ids().next().expect("node")).is_none());
    // Edges to nodes that left the window are refused.
    assert!(!g.add_edge(
        0,
        29,
        EdgeKind::Icp,
        MotionEstimate {
            motion: Se2::identity(),
            information: Matrix3::identity(),
        }
    ));
}

#[test]
fn older_icp_edges_reduce_chain_drift() {
    // Consecutive ICP edges biased by +4 mm each (a typical slow drift),
    // edges to the keyframes 2 and 4 back unbiased: the graph spreads the
    // disagreement and drifts far less than the chain.
    let poses = truth(60);
    let info = diag(4e4, 4e4, 1e6);
    let run = |older: bool| -> f64 {
        let mut g = PoseGraph::new(PoseGraphParams::default());
        let mut finals = Vec::new();
        for (k, p) in poses.iter().enumerate() {
            let id = k as u64;
            if k > 0 {
                let m = biased(&motion_between(&poses[k - 1], p), 0.004);
                let (_, prev) = g.latest().expect("node");
                g.add_node(id, prev.compose(&m.inverse()));
                g.add_edge(
                    id - 1,
                    id,
                    EdgeKind::Icp,
                    MotionEstimate {
                        motion: m,
                        information: info,
                    },
                );
                if older {
                    for back in [2u64, 4] {
                        if id >= back {
                            let m = motion_between(&poses[k - back as usize], p);
                            g.add_edge(
                                id - back,
                                id,
                                EdgeKind::Icp,
                                MotionEstimate {
                                    motion: m,
                                    information: info,
                                },
                            );
                        }
                    }
                }
                g.optimize();
            } else {
                g.add_node(id, *p);
            }
            // The pose a node had when it left the window is final.
            if let Some(first) = g.ids().next() {
                if finals.len() as u64 <= first {
                    finals.push(g.pose(first).expect("node"));
                }
            }
        }
        let (_, last) = g.latest().expect("node");
        (last.translation() - poses[poses.len() - 1].translation()).norm()
    };
    let chain_only = run(false);
    let with_older = run(true);
    eprintln!(
        "drift after 60 keyframes: chain {chain_only:.4} m, with older edges {with_older:.4} m"
    );
    assert!(chain_only > 0.2, "{chain_only}");
    assert!(
        with_older < 0.5 * chain_only,
        "{with_older} vs {chain_only}"
    );
}

#[test]
fn degenerate_icp_is_filled_by_visual_edges() {
    // A corridor along x: ICP knows nothing along the axis (its motions
    // there are 5 cm short), the camera knows it to 2 mm; across the axis
    // and in rotation ICP is far better than the camera.
    let poses = truth(40);
    let mut g = PoseGraph::new(PoseGraphParams::default());
    g.add_node(0, poses[0]);
    for k in 1..poses.len() {
        let id = k as u64;
        let m = motion_between(&poses[k - 1], &poses[k]);
        let icp = MotionEstimate {
            motion: biased(&m, -0.05),
            information: diag(1.0, 1e7, 1e8),
        };
        let vis = MotionEstimate {
            motion: Se2::new(m.x + 0.001, m.y - 0.002, m.theta + 0.001),
            information: diag(2.5e5, 2.5e5, 1e5),
        };
        let fused = fuse(&icp, &vis).estimate.motion;
        let (_, prev) = g.latest().expect("node");
        g.add_node(id, prev.compose(&fused.inverse()));
        g.add_edge(id - 1, id, EdgeKind::Icp, icp);
        g.add_edge(id - 1, id, EdgeKind::Visual, vis);
        g.optimize();
    }
    let (_, last) = g.latest().expect("node");
    let end = poses[poses.len() - 1];
    let travelled = 0.18 * (poses.len() - 1) as f64;
    let along = (last.x - end.x).abs();
    eprintln!("corridor: error along the axis {along:.4} m over {travelled:.1} m");
    // 5 cm per keyframe from ICP alone would be 1.95 m; vision's 1 mm bias
    // per keyframe is all that is left.
    assert!(along < 0.01 * travelled, "{along}");
    assert_eq!(g.edges_of(EdgeKind::Visual), g.params().window - 1);
}

#[test]
fn motion_information_of_a_pose_matches_odometry_convention() {
    // Propagating a pose information to the motion and back by the
    // numerical Jacobian gives the same covariance.
    let pi = Se2::new(0.4, -0.2, 0.3);
    let pj = Se2::new(1.0, 0.5, 0.8);
    let info = diag(1e4, 4e4, 1e6);
    let im = motion_information_from_pose(&pi, &pj, &info);
    let f = |p: &Se2| {
        let m = motion_between(&pi, p);
        Vector3::new(m.x, m.y, m.theta)
    };
    let h = 1e-6;
    let mut j = Matrix3::zeros();
    for k in 0..3 {
        let mut d = [pj.x, pj.y, pj.theta];
        d[k] += h;
        let plus = f(&Se2::new(d[0], d[1], d[2]));
        d[k] -= 2.0 * h;
        let minus = f(&Se2::new(d[0], d[1], d[2]));
        j.set_column(k, &((plus - minus) / (2.0 * h)));
    }
    let cov = j * info.try_inverse().expect("invertible") * j.transpose();
    let got = im.try_inverse().expect("invertible");
    assert!((got - cov).norm() < 1e-9, "{got} vs {cov}");
}
