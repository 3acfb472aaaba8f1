//! The pose graph over every keyframe, for loop closure (docs/design.md §8.4).
//!
//! Nodes are keyframe poses in the map; consecutive keyframes are joined by
//! the fused motion between them (an *odometry* edge), and a loop closure
//! adds an edge between the newest keyframe and an old one (a *loop* edge).
//! Edges use the sliding window's parameterisation ([`super::graph`]): `M =
//! pose_to^-1 * pose_from` with an information on `(t_x, t_y, theta)`.
//!
//! # Solver
//! Gauss-Newton with the first node fixed (the gauge). The normal matrix is
//! block tridiagonal (the odometry chain) plus a few off-diagonal blocks,
//! one per loop edge. Each step is solved by conjugate gradients
//! preconditioned with the exact inverse of the tridiagonal part (a block
//! Thomas sweep, `O(n)`): the preconditioned matrix differs from the
//! identity by a matrix of rank at most six per loop edge, so CG needs
//! about that many iterations whatever the number of keyframes, and memory
//! stays linear. A general sparse Cholesky without a fill-reducing ordering
//! would fill the whole envelope between a loop's two ends (quadratic in a
//! long-lived map), which is why none is used here.

use super::graph::edge_terms;
use super::MotionEstimate;
use crate::geometry::Se2;
use nalgebra::{Matrix3, Vector3};

/// A loop edge: the measured motion from node `from` to node `to`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopEdge {
    /// Index of the older node.
    pub from: usize,
    /// Index of the newer node.
    pub to: usize,
    /// The measurement.
    pub measurement: MotionEstimate,
}

/// What one optimisation did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalReport {
    /// Gauss-Newton iterations.
    pub iterations: usize,
    /// Conjugate-gradient iterations, summed over the Gauss-Newton steps.
    pub cg_iterations: usize,
    /// Weighted squared error before and after.
    pub initial_error: f64,
    /// See `initial_error`.
    pub final_error: f64,
}

/// Every keyframe's pose with its odometry chain and loop edges.
#[derive(Debug, Clone, Default)]
pub struct GlobalGraph {
    ids: Vec<u64>,
    poses: Vec<Se2>,
    /// `odometry[i]`: from node `i` to node `i + 1`.
    odometry: Vec<MotionEstimate>,
    loops: Vec<LoopEdge>,
}

impl GlobalGraph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Nodes.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no nodes.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Keyframe id of node `i`.
    pub fn id(&self, i: usize) -> u64 {
        self.ids[i]
    }

    /// The index of keyframe `id`.
    pub fn index(&self, id: u64) -> Option<usize> {
        self.ids.binary_search(&id).ok()
    }

    /// Pose of node `i`.
    pub fn pose(&self, i: usize) -> Se2 {
        self.poses[i]
    }

    /// All poses, oldest first.
    pub fn poses(&self) -> &[Se2] {
        &self.poses
    }

    /// The loop edges.
    pub fn loops(&self) -> &[LoopEdge] {
        &self.loops
    }

    /// Appends a keyframe (ids increasing) at `pose`, joined to the previous
    /// node by `odometry` (ignored for the first node).
    pub fn push(&mut self, id: u64, pose: Se2, odometry: MotionEstimate) {
        if !self.poses.is_empty() {
            self.odometry.push(odometry);
        }
        self.ids.push(id);
        self.poses.push(pose);
    }

    /// Adds a loop edge; false when an index is out of range or equal.
    pub fn add_loop(&mut self, edge: LoopEdge) -> bool {
        let n = self.poses.len();
        if edge.from >= n || edge.to >= n || edge.from == edge.to {
            return false;
        }
        self.loops.push(edge);
        true
    }

    /// Removes the newest loop edge (a closure that did not fit).
    pub fn pop_loop(&mut self) -> Option<LoopEdge> {
        self.loops.pop()
    }

    /// Replaces every pose (e.g. to undo an optimisation); lengths must match.
    pub fn set_poses(&mut self, poses: Vec<Se2>) {
        if poses.len() == self.poses.len() {
            self.poses = poses;
        }
    }

    /// Removes every node that `keep` does not hold (node 0, the gauge, is
    /// always kept), so a long-lived graph stays bounded. The odometry edges
    /// across a removed run are composed into one, its covariance propagated
    /// to first order; a loop edge whose end is removed moves to the kept
    /// node before it (the older end) or after it (the newer end), composed
    /// with the odometry between, and is dropped when both ends meet. The
    /// poses of the kept nodes do not change, and with them neither does
    /// what an optimisation finds: the composed edges carry what the removed
    /// ones said about the kept nodes (exactly for the chain, to first order
    /// for a moved loop end). Returns the old index of each kept node.
    /// The ends of a moved loop edge never meet: the older end moves back,
    /// the newer one forward; one with no kept node after it is dropped.
    pub fn prune(&mut self, keep: impl Fn(usize) -> bool) -> Vec<usize> {
        let n = self.poses.len();
        let kept: Vec<usize> = (0..n).filter(|&i| i == 0 || keep(i)).collect();
        if kept.len() == n {
            return kept;
        }
        // new index of each kept node; for each old node the kept node at or
        // before it, and at or after it.
        let mut new_index = vec![usize::MAX; n];
        for (k, &i) in kept.iter().enumerate() {
            new_index[i] = k;
        }
        let mut before = vec![0usize; n];
        let mut last = 0;
        for i in 0..n {
            if new_index[i] != usize::MAX {
                last = i;
            }
            before[i] = last;
        }
        let mut after = vec![None; n];
        let mut next = None;
        for i in (0..n).rev() {
            if new_index[i] != usize::MAX {
                next = Some(i);
            }
            after[i] = next;
        }
        let mut odometry = Vec::with_capacity(kept.len().saturating_sub(1));
        for w in kept.windows(2) {
            odometry.push(self.chain(w[0], w[1]));
        }
        let mut loops = Vec::with_capacity(self.loops.len());
        for e in &self.loops {
            let (mut from, mut to, mut m) = (e.from, e.to, e.measurement);
            if new_index[from] == usize::MAX {
                // m = p_to^-1 p_from, so p_to^-1 p_a = m * (p_from^-1 p_a).
                let a = before[from];
                m = compose_estimates(&m, &self.chain(a, from));
                from = a;
            }
            if new_index[to] == usize::MAX {
                let Some(b) = after[to] else { continue };
                // p_b^-1 p_from = (p_b^-1 p_to) m = m_(to -> b) * m.
                m = compose_estimates(&self.chain(to, b), &m);
                to = b;
            }
            // `from <= e.from < e.to <= to`: the ends never meet.
            loops.push(LoopEdge {
                from: new_index[from],
                to: new_index[to],
                measurement: m,
            });
        }
        self.ids = kept.iter().map(|&i| self.ids[i]).collect();
        self.poses = kept.iter().map(|&i| self.poses[i]).collect();
        self.odometry = odometry;
        self.loops = loops;
        kept
    }

    /// The odometry from node `from` to node `to` (`from <= to`) composed:
    /// `p_to^-1 p_from` with its information.
    fn chain(&self, from: usize, to: usize) -> MotionEstimate {
        let mut acc = MotionEstimate {
            motion: Se2::identity(),
            information: Matrix3::identity() * 1e12,
        };
        for i in from..to {
            acc = if i == from {
                self.odometry[i]
            } else {
                // m_(from -> i+1) = m_(i -> i+1) * m_(from -> i).
                compose_estimates(&self.odometry[i], &acc)
            };
        }
        acc
    }

    /// `r^T I r` of a loop edge at the current poses.
    pub fn loop_chi2(&self, edge: &LoopEdge) -> f64 {
        let (r, _, _) = edge_terms(
            &self.poses[edge.from],
            &self.poses[edge.to],
            &edge.measurement.motion,
        );
        (r.transpose() * edge.measurement.information * r)[(0, 0)]
    }

    /// The largest `r^T I r` of the odometry edges at the current poses.
    pub fn max_odometry_chi2(&self) -> f64 {
        self.odometry
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let (r, _, _) = edge_terms(&self.poses[i], &self.poses[i + 1], &m.motion);
                (r.transpose() * m.information * r)[(0, 0)]
            })
            .fold(0.0, f64::max)
    }

    fn error(&self) -> f64 {
        let odo: f64 = self
            .odometry
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let (r, _, _) = edge_terms(&self.poses[i], &self.poses[i + 1], &m.motion);
                (r.transpose() * m.information * r)[(0, 0)]
            })
            .sum();
        odo + self.loops.iter().map(|e| self.loop_chi2(e)).sum::<f64>()
    }

    /// Gauss-Newton, node 0 fixed, at most `iterations` steps, stopping when
    /// the largest update is below `tolerance` (m or rad).
    pub fn optimize(&mut self, iterations: usize, tolerance: f64) -> GlobalReport {
        let initial_error = self.error();
        let mut report = GlobalReport {
            iterations: 0,
            cg_iterations: 0,
            initial_error,
            final_error: initial_error,
        };
        let n = self.poses.len();
        if n < 2 || self.loops.is_empty() {
            return report;
        }
        for it in 0..iterations {
            let system = self.normal_equations();
            let Some((step, cg)) = system.solve() else {
                break;
            };
            report.cg_iterations += cg;
            let mut largest = 0.0f64;
            for (a, d) in step.iter().enumerate() {
                let p = &mut self.poses[a + 1];
                *p = Se2::new(p.x + d.x, p.y + d.y, p.theta + d.z);
                largest = largest.max(d.amax());
            }
            report.iterations = it + 1;
            if largest < tolerance {
                break;
            }
        }
        report.final_error = self.error();
        report
    }

    /// The normal equations over nodes `1..n` (node 0 fixed), split into the
    /// block tridiagonal part and the loop edges' off-diagonal blocks.
    fn normal_equations(&self) -> System {
        let m = self.poses.len() - 1;
        let mut s = System {
            diag: vec![Matrix3::zeros(); m],
            upper: vec![Matrix3::zeros(); m.saturating_sub(1)],
            extra: Vec::new(),
            g: vec![Vector3::zeros(); m],
        };
        let add = |i: usize, j: usize, e: &MotionEstimate, s: &mut System, chain: bool| {
            let (r, ji, jj) = edge_terms(&self.poses[i], &self.poses[j], &e.motion);
            let info = &e.information;
            // Variable index of node k is k - 1; node 0 is fixed.
            let blocks = [(i, ji), (j, jj)];
            for (a, ja) in &blocks {
                if *a == 0 {
                    continue;
                }
                s.g[a - 1] += ja.transpose() * info * r;
                s.diag[a - 1] += ja.transpose() * info * ja;
            }
            if i > 0 && j > 0 {
                let hij = ji.transpose() * info * jj;
                if chain {
                    // i + 1 == j: the block (i-1, j-1) is upper[i-1].
                    s.upper[i - 1] += hij;
                } else {
                    s.extra.push((i - 1, j - 1, hij));
                }
            }
        };
        for (i, e) in self.odometry.iter().enumerate() {
            add(i, i + 1, e, &mut s, true);
        }
        for e in &self.loops {
            // Even a loop between neighbours goes to `extra`: the
            // preconditioner only needs to be close, not exact.
            add(e.from, e.to, &e.measurement, &mut s, false);
        }
        // A tiny ridge: nodes nothing constrains in a direction stay put.
        let scale = s.diag.iter().map(|d| d.amax()).fold(0.0, f64::max) + 1.0;
        for d in &mut s.diag {
            *d += Matrix3::identity() * (1e-9 * scale);
        }
        s
    }
}

/// `H x = -g` with `H` = block tridiagonal (`diag`, `upper`) + `extra`
/// (block `(a, b)` and its transpose at `(b, a)`).
struct System {
    diag: Vec<Matrix3<f64>>,
    upper: Vec<Matrix3<f64>>,
    extra: Vec<(usize, usize, Matrix3<f64>)>,
    g: Vec<Vector3<f64>>,
}

impl System {
    fn multiply(&self, x: &[Vector3<f64>], out: &mut [Vector3<f64>]) {
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.diag[k] * x[k];
        }
        for (k, u) in self.upper.iter().enumerate() {
            out[k] += u * x[k + 1];
            out[k + 1] += u.transpose() * x[k];
        }
        for (a, b, h) in &self.extra {
            out[*a] += h * x[*b];
            out[*b] += h.transpose() * x[*a];
        }
    }

    /// Factor of the tridiagonal part for the preconditioner: per block the
    /// inverse Schur complement `S_k^-1`, `S_k = D_k - U_{k-1}^T S_{k-1}^-1
    /// U_{k-1}`.
    fn factor(&self) -> Option<Vec<Matrix3<f64>>> {
        let mut inv = Vec::with_capacity(self.diag.len());
        for k in 0..self.diag.len() {
            let mut s = self.diag[k];
            if k > 0 {
                let u = &self.upper[k - 1];
                s -= u.transpose() * inv[k - 1] * u;
            }
            inv.push(s.try_inverse()?);
        }
        Some(inv)
    }

    /// `z = T^-1 r` for the tridiagonal part `T` (block Thomas sweep).
    fn precondition(&self, inv: &[Matrix3<f64>], r: &[Vector3<f64>], z: &mut [Vector3<f64>]) {
        let n = r.len();
        let mut y: Vec<Vector3<f64>> = Vec::with_capacity(n);
        for k in 0..n {
            let mut v = r[k];
            if k > 0 {
                v -= self.upper[k - 1].transpose() * (inv[k - 1] * y[k - 1]);
            }
            y.push(v);
        }
        for k in (0..n).rev() {
            let mut v = y[k];
            if k + 1 < n {
                v -= self.upper[k] * z[k + 1];
            }
            z[k] = inv[k] * v;
        }
    }

    /// Preconditioned conjugate gradients; the step and the iterations.
    fn solve(&self) -> Option<(Vec<Vector3<f64>>, usize)> {
        let n = self.diag.len();
        let inv = self.factor()?;
        let b: Vec<Vector3<f64>> = self.g.iter().map(|g| -g).collect();
        let mut x = vec![Vector3::zeros(); n];
        // x0 = T^-1 b: exact when there is no loop edge.
        self.precondition(&inv, &b, &mut x);
        let mut ax = vec![Vector3::zeros(); n];
        self.multiply(&x, &mut ax);
        let mut r: Vec<Vector3<f64>> = b.iter().zip(&ax).map(|(b, a)| b - a).collect();
        let dot = |u: &[Vector3<f64>], v: &[Vector3<f64>]| -> f64 {
            u.iter().zip(v).map(|(a, b)| a.dot(b)).sum()
        };
        let b_norm = dot(&b, &b).sqrt().max(1e-300);
        let mut z = vec![Vector3::zeros(); n];
        self.precondition(&inv, &r, &mut z);
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        let mut ap = vec![Vector3::zeros(); n];
        let max_iter = 50 + 6 * self.extra.len();
        let mut it = 0;
        while it < max_iter && dot(&r, &r).sqrt() > 1e-8 * b_norm {
            self.multiply(&p, &mut ap);
            let pap = dot(&p, &ap);
            if pap.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                break;
            }
            let alpha = rz / pap;
            for k in 0..n {
                x[k] += p[k] * alpha;
                r[k] -= ap[k] * alpha;
            }
            self.precondition(&inv, &r, &mut z);
            let rz_new = dot(&r, &z);
            let beta = rz_new / rz;
            rz = rz_new;
            for k in 0..n {
                p[k] = z[k] + p[k] * beta;
            }
            it += 1;
        }
        x.iter()
            .all(|v| v.iter().all(|c| c.is_finite()))
            .then_some((x, it))
    }
}

/// `a * b` (motions in [`edge_terms`]' convention, `t = t_a + R_a t_b`,
/// `theta = theta_a + theta_b`) with the covariance propagated to first order
/// from independent errors of `a` and `b`.
fn compose_estimates(a: &MotionEstimate, b: &MotionEstimate) -> MotionEstimate {
    let (s, c) = a.motion.theta.sin_cos();
    let rtb = nalgebra::Vector2::new(
        c * b.motion.x - s * b.motion.y,
        s * b.motion.x + c * b.motion.y,
    );
    #[rustfmt::skip]
    let ja = Matrix3::new(
        1.0, 0.0, -rtb.y,
        0.0, 1.0, rtb.x,
        0.0, 0.0, 1.0,
    );
    #[rustfmt::skip]
    let jb = Matrix3::new(
        c, -s, 0.0,
        s, c, 0.0,
        0.0, 0.0, 1.0,
    );
    let cov = ja * covariance(a) * ja.transpose() + jb * covariance(b) * jb.transpose();
    MotionEstimate {
        motion: a.motion.compose(&b.motion),
        information: information(&cov),
    }
}

fn covariance(m: &MotionEstimate) -> Matrix3<f64> {
    m.information
        .try_inverse()
        .unwrap_or_else(|| Matrix3::identity() * 1e6)
}

fn information(cov: &Matrix3<f64>) -> Matrix3<f64> {
    let sym = (cov + cov.transpose()) * 0.5;
    sym.try_inverse()
        .unwrap_or_else(|| Matrix3::identity() * 1e-6)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::motion_between;

    fn info(st: f64, sr: f64) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(
            1.0 / (st * st),
            1.0 / (st * st),
            1.0 / (sr * sr),
        ))
    }

    /// A square loop driven with a biased turn: the closure brings the end
    /// back onto the start and spreads the error along the chain.
    #[test]
    fn a_loop_edge_pulls_a_drifted_square_closed() {
        let mut g = GlobalGraph::new();
        let mut truth = vec![Se2::identity()];
        let mut odo = vec![Se2::identity()];
        // 4 sides of 10 steps of 0.2 m, a 90 deg turn after each side, the
        // odometry turning 3 % too far.
        for k in 1..=40 {
            let turn = if k % 10 == 0 {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            };
            let step = Se2::new(0.2, 0.0, turn);
            let biased = Se2::new(0.2, 0.0, turn * 1.03);
            truth.push(truth[k - 1].compose(&step));
            odo.push(odo[k - 1].compose(&biased));
        }
        for k in 0..=40 {
            let m = if k == 0 {
                MotionEstimate {
                    motion: Se2::identity(),
                    information: info(0.01, 0.01),
                }
            } else {
                MotionEstimate {
                    motion: motion_between(&odo[k - 1], &odo[k]),
                    information: info(0.01, 0.005),
                }
            };
            g.push(k as u64, odo[k], m);
        }
        let end_before = (g.pose(40).translation() - truth[40].translation()).norm();
        assert!(end_before > 0.2, "the bias drifts: {end_before}");
        assert!(g.add_loop(LoopEdge {
            from: 0,
            to: 40,
            measurement: MotionEstimate {
                motion: motion_between(&truth[0], &truth[40]),
                information: info(0.005, 0.002),
            },
        }));
        let r = g.optimize(10, 1e-9);
        let end_after = (g.pose(40).translation() - truth[40].translation()).norm();
        assert!(end_after < 0.01, "closed: {end_after} ({r:?})");
        assert!(r.final_error < r.initial_error);
        // Every pose, not only the end, comes closer to the truth.
        let worst = (0..=40)
            .map(|k| (g.pose(k).translation() - truth[k].translation()).norm())
            .fold(0.0, f64::max);
        assert!(worst < 0.6 * end_before, "{worst} vs {end_before}");
        assert!(r.cg_iterations <= 10 * r.iterations, "{r:?}");
    }

    /// Two laps of a drifted square with closures between them: the graph
    /// pruned to every third node (some loop ends among the removed) finds
    /// the kept nodes where the full graph does.
    #[test]
    fn a_pruned_graph_finds_what_the_full_one_does() {
        let mut truth = vec![Se2::identity()];
        let mut odo = vec![Se2::identity()];
        for k in 1..=80 {
            let turn = if k % 10 == 0 {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            };
            truth.push(truth[k - 1].compose(&Se2::new(0.2, 0.0, turn)));
            odo.push(odo[k - 1].compose(&Se2::new(0.2, 0.01 * (k % 3) as f64, turn * 1.03)));
        }
        let mut full = GlobalGraph::new();
        for k in 0..=80 {
            let motion = if k == 0 {
                Se2::identity()
            } else {
                motion_between(&odo[k - 1], &odo[k])
            };
            let information = info(0.01 + 0.02 * 0.2, 0.002 + 0.02 * motion.theta.abs());
            full.push(
                k as u64,
                odo[k],
                MotionEstimate {
                    motion,
                    information,
                },
            );
        }
        for (a, b) in [(1, 41), (5, 45), (17, 57), (25, 65), (0, 80)] {
            assert!(full.add_loop(LoopEdge {
                from: a,
                to: b,
                measurement: MotionEstimate {
                    motion: motion_between(&truth[a], &truth[b]),
                    information: info(0.02, 0.3f64.to_radians()),
                },
            }));
        }
        let mut pruned = full.clone();
        let kept = pruned.prune(|i| i % 3 == 0 || i > 75);
        assert_eq!(pruned.len(), kept.len());
        assert_eq!(pruned.loops().len(), 5);
        // Pruning moves nothing; a chain's composed motion is exact.
        for (k, &i) in kept.iter().enumerate() {
            assert_eq!(pruned.pose(k), full.pose(i));
            assert_eq!(pruned.id(k), i as u64);
        }
        let chain = pruned.odometry[1].motion;
        let direct = motion_between(&odo[3], &odo[6]);
        assert!((chain.translation() - direct.translation()).norm() < 1e-12);
        assert!((chain.theta - direct.theta).abs() < 1e-12);
        full.optimize(20, 1e-10);
        pruned.optimize(20, 1e-10);
        let (mut worst, mut worst_angle) = (0.0f64, 0.0f64);
        for (k, &i) in kept.iter().enumerate() {
            worst = worst.max((pruned.pose(k).translation() - full.pose(i).translation()).norm());
            worst_angle = worst_angle
                .max(crate::geometry::wrap_angle(pruned.pose(k).theta - full.pose(i).theta).abs());
        }
        let end = (full.pose(80).translation() - truth[80].translation()).norm();
        assert!(end < 0.05, "the full graph closes: {end}");
        assert!(
            worst < 0.005 && worst_angle < 0.05f64.to_radians(),
            "{worst} m, {worst_angle} rad"
        );
    }

    /// The conjugate-gradient step equals a dense solve of the same system.
    #[test]
    fn the_preconditioned_step_equals_a_dense_solve() {
        let mut g = GlobalGraph::new();
        let mut pose = Se2::identity();
        for k in 0..30u64 {
            let m = Se2::new(0.3, 0.02 * (k as f64).sin(), 0.2);
            let noisy = Se2::new(m.x + 0.01, m.y, m.theta + 0.01);
            if k > 0 {
                pose = pose.compose(&noisy);
            }
            g.push(
                k,
                pose,
                MotionEstimate {
                    motion: motion_between(&Se2::identity(), &m).inverse(),
                    information: info(0.02, 0.01),
                },
            );
        }
        for (a, b) in [(0usize, 29usize), (5, 20), (3, 27)] {
            g.add_loop(LoopEdge {
                from: a,
                to: b,
                measurement: MotionEstimate {
                    motion: motion_between(&g.pose(a), &g.pose(b))
                        .compose(&Se2::new(0.05, -0.02, 0.03)),
                    information: info(0.01, 0.005),
                },
            });
        }
        let s = g.normal_equations();
        let (x, _) = s.solve().expect("solvable");
        let m = s.diag.len();
        let mut h = nalgebra::DMatrix::<f64>::zeros(3 * m, 3 * m);
        let mut rhs = nalgebra::DVector::<f64>::zeros(3 * m);
        for k in 0..m {
            h.fixed_view_mut::<3, 3>(3 * k, 3 * k).copy_from(&s.diag[k]);
            rhs.fixed_rows_mut::<3>(3 * k).copy_from(&(-s.g[k]));
        }
        for (k, u) in s.upper.iter().enumerate() {
            h.fixed_view_mut::<3, 3>(3 * k, 3 * k + 3).copy_from(u);
            h.fixed_view_mut::<3, 3>(3 * k + 3, 3 * k)
                .copy_from(&u.transpose());
        }
        for (a, b, blk) in &s.extra {
            let cur = h.fixed_view::<3, 3>(3 * a, 3 * b).into_owned();
            h.fixed_view_mut::<3, 3>(3 * a, 3 * b)
                .copy_from(&(cur + blk));
            let cur = h.fixed_view::<3, 3>(3 * b, 3 * a).into_owned();
            h.fixed_view_mut::<3, 3>(3 * b, 3 * a)
                .copy_from(&(cur + blk.transpose()));
        }
        let dense = h.lu().solve(&rhs).expect("dense solve");
        let worst = (0..m)
            .map(|k| (x[k] - dense.fixed_rows::<3>(3 * k)).amax())
            .fold(0.0, f64::max);
        assert!(worst < 1e-8, "{worst}");
    }
}
