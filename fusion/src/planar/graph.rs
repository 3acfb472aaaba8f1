//! A sliding-window pose graph over the last keyframes (drift control
//! without loop closure, docs/design.md §8.3).
//!
//! Nodes are keyframe poses in the map (`x_map = pose.apply(x_lidar)`);
//! edges are relative motions `M = pose_j^-1 * pose_i` with informations on
//! `(t_x, t_y, theta)` (see [`super`]): ICP between consecutive keyframes,
//! ICP to older keyframes of the window where it registers, and the camera's
//! planar motion. Gauss-Newton over the window with its oldest node fixed
//! (the gauge, and everything before it is final); nodes leaving the window
//! take their edges with them, so memory is bounded by the window.

use super::MotionEstimate;
use crate::geometry::{wrap_angle, Se2};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use std::collections::VecDeque;

/// Parameters of [`PoseGraph`].
#[derive(Debug, Clone, PartialEq)]
pub struct PoseGraphParams {
    /// Keyframes kept (at least 2).
    pub window: usize,
    /// Gauss-Newton iterations per optimisation.
    pub iterations: usize,
    /// Stop when the largest update is below this (m or rad).
    pub tolerance: f64,
}

impl Default for PoseGraphParams {
    fn default() -> Self {
        Self {
            window: 10,
            iterations: 5,
            tolerance: 1e-7,
        }
    }
}

/// Where an edge's measurement came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeKind {
    /// LiDAR scan matching.
    Icp,
    /// The camera's planar motion.
    Visual,
}

#[derive(Debug, Clone)]
struct Node {
    id: u64,
    pose: Se2,
}

#[derive(Debug, Clone)]
struct Edge {
    from: u64,
    to: u64,
    kind: EdgeKind,
    measurement: MotionEstimate,
}

/// What an optimisation did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraphReport {
    /// Iterations run.
    pub iterations: usize,
    /// Weighted squared error before.
    pub initial_error: f64,
    /// Weighted squared error after.
    pub final_error: f64,
}

/// The sliding-window pose graph.
#[derive(Debug, Clone)]
pub struct PoseGraph {
    params: PoseGraphParams,
    nodes: VecDeque<Node>,
    edges: Vec<Edge>,
}

/// Residual of an edge (predicted minus measured, on `(t, theta)`) and its
/// Jacobians with respect to `pose_i` and `pose_j` (additive on x, y, theta).
pub(crate) fn edge_terms(
    pi: &Se2,
    pj: &Se2,
    m: &Se2,
) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>) {
    let (s, c) = pj.theta.sin_cos();
    let dx = pi.x - pj.x;
    let dy = pi.y - pj.y;
    // Predicted t = R_j^T (t_i - t_j), theta = theta_i - theta_j.
    let tx = c * dx + s * dy;
    let ty = -s * dx + c * dy;
    let e = Vector3::new(
        tx - m.x,
        ty - m.y,
        wrap_angle(pi.theta - pj.theta - m.theta),
    );
    #[rustfmt::skip]
    let ji = Matrix3::new(
        c, s, 0.0,
        -s, c, 0.0,
        0.0, 0.0, 1.0,
    );
    #[rustfmt::skip]
    let jj = Matrix3::new(
        -c, -s, -s * dx + c * dy,
        s, -c, -c * dx - s * dy,
        0.0, 0.0, -1.0,
    );
    (e, ji, jj)
}

impl PoseGraph {
    /// An empty graph.
    pub fn new(params: PoseGraphParams) -> Self {
        Self {
            params,
            nodes: VecDeque::new(),
            edges: Vec::new(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &PoseGraphParams {
        &self.params
    }

    /// Nodes in the window.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the window is empty.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Edges in the window.
    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// Ids in the window, oldest first.
    pub fn ids(&self) -> impl Iterator<Item = u64> + '_ {
        self.nodes.iter().map(|n| n.id)
    }

    /// The current estimate of a node in the window.
    pub fn pose(&self, id: u64) -> Option<Se2> {
        self.nodes.iter().find(|n| n.id == id).map(|n| n.pose)
    }

    /// The newest node.
    pub fn latest(&self) -> Option<(u64, Se2)> {
        self.nodes.back().map(|n| (n.id, n.pose))
    }

    /// Drops everything (e.g. after a registration failure broke the chain).
    pub fn clear(&mut self) {
        self.nodes.clear();
        self.edges.clear();
    }

    /// Adds a keyframe with its initial pose; the oldest node leaves the
    /// window (with its edges) when the window is full. Ids must increase.
    pub fn add_node(&mut self, id: u64, pose: Se2) {
        self.nodes.push_back(Node { id, pose });
        let window = self.params.window.max(2);
        while self.nodes.len() > window {
            if let Some(old) = self.nodes.pop_front() {
                self.edges.retain(|e| e.from != old.id && e.to != old.id);
            }
        }
    }

    /// Adds a relative motion from node `from` to node `to` (`x_to = R
    /// x_from + t`); ignored (returns false) if either node is not in the
    /// window or the information is not finite.
    pub fn add_edge(&mut self, from: u64, to: u64, kind: EdgeKind, m: MotionEstimate) -> bool {
        let known = |id| self.nodes.iter().any(|n| n.id == id);
        if from == to || !known(from) || !known(to) || !m.information.iter().all(|v| v.is_finite())
        {
            return false;
        }
        self.edges.push(Edge {
            from,
            to,
            kind,
            measurement: m,
        });
        true
    }

    /// Edges of a kind in the window.
    pub fn edges_of(&self, kind: EdgeKind) -> usize {
        self.edges.iter().filter(|e| e.kind == kind).count()
    }

    fn index(&self, id: u64) -> Option<usize> {
        self.nodes.iter().position(|n| n.id == id)
    }

    fn error(&self) -> f64 {
        self.edges
            .iter()
            .filter_map(|e| {
                let (i, j) = (self.index(e.from)?, self.index(e.to)?);
                let (r, _, _) = edge_terms(
                    &self.nodes[i].pose,
                    &self.nodes[j].pose,
                    &e.measurement.motion,
                );
                Some((r.transpose() * e.measurement.information * r)[(0, 0)])
            })
            .sum()
    }

    /// The normal equations `(H, g)` over the free nodes (all but the oldest).
    fn normal_equations(&self) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.nodes.len();
        let dim = 3 * n.saturating_sub(1);
        let mut h = DMatrix::<f64>::zeros(dim, dim);
        let mut g = DVector::<f64>::zeros(dim);
        for e in &self.edges {
            let (Some(i), Some(j)) = (self.index(e.from), self.index(e.to)) else {
                continue;
            };
            let (r, ji, jj) = edge_terms(
                &self.nodes[i].pose,
                &self.nodes[j].pose,
                &e.measurement.motion,
            );
            let info = &e.measurement.information;
            // Node 0 is fixed: its block is dropped.
            let blocks = [(i, ji), (j, jj)];
            for (a, ja) in &blocks {
                if *a == 0 {
                    continue;
                }
                let ra = 3 * (a - 1);
                let ga = ja.transpose() * info * r;
                for k in 0..3 {
                    g[ra + k] += ga[k];
                }
                for (b, jb) in &blocks {
                    if *b == 0 {
                        continue;
                    }
                    let rb = 3 * (b - 1);
                    let hab = ja.transpose() * info * jb;
                    for p in 0..3 {
                        for q in 0..3 {
                            h[(ra + p, rb + q)] += hab[(p, q)];
                        }
                    }
                }
            }
        }
        (h, g)
    }

    /// Information of a node's pose (x, y, theta; map frame) relative to the
    /// fixed oldest node: the inverse of its marginal covariance block.
    /// `None` for the oldest node, unknown ids or a singular system.
    pub fn information(&self, id: u64) -> Option<Matrix3<f64>> {
        let a = self.index(id)?;
        if a == 0 {
            return None;
        }
        let (mut h, _) = self.normal_equations();
        let ridge = 1e-9 * (h.diagonal().amax() + 1.0);
        for d in 0..h.nrows() {
            h[(d, d)] += ridge;
        }
        let cov = h.cholesky()?.inverse();
        let r = 3 * (a - 1);
        let block: Matrix3<f64> = cov.fixed_view::<3, 3>(r, r).into_owned();
        block.try_inverse()
    }

    /// Gauss-Newton over the window, the oldest node fixed.
    pub fn optimize(&mut self) -> GraphReport {
        let n = self.nodes.len();
        let initial_error = self.error();
        let mut report = GraphReport {
            iterations: 0,
            initial_error,
            final_error: initial_error,
        };
        if n < 2 || self.edges.is_empty() {
            return report;
        }
        let dim = 3 * (n - 1);
        for it in 0..self.params.iterations {
            let (mut h, g) = self.normal_equations();
            // A tiny ridge keeps nodes that nothing constrains in a direction
            // where they are.
            let ridge = 1e-9 * (h.diagonal().amax() + 1.0);
            for d in 0..dim {
                h[(d, d)] += ridge;
            }
            let Some(chol) = h.cholesky() else {
                break;
            };
            let step = chol.solve(&(-g));
            for a in 1..n {
                let p = &mut self.nodes[a].pose;
                *p = Se2::new(
                    p.x + step[3 * (a - 1)],
                    p.y + step[3 * (a - 1) + 1],
                    p.theta + step[3 * (a - 1) + 2],
                );
            }
            report.iterations = it + 1;
            if step.amax() < self.params.tolerance {
                break;
            }
        }
        report.final_error = self.error();
        report
    }
}
