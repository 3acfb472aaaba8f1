//! The fused keyframe pose chain the engine keeps (docs/design.md §8.2, §8.3): per
//! keyframe, the ICP motion from the previous keyframe (re-derived from the
//! odometry's poses and pose information), the camera's planar motion when
//! the alignment is usable, their fusion by information to seed the new
//! node, ICP edges to older keyframes of the window, and the sliding-window
//! pose graph. The odometry itself is left alone: the fused pose is a
//! correction of the odometry's pose, `fused = correction * odometry`.

use super::fuse::{deflate_degenerate, fuse, motion_information_from_pose};
use super::graph::{EdgeKind, PoseGraph};
use super::visual::{visual_motion_in, VisualError, VisualMotion};
use super::{MotionEstimate, PlanarParams};
use crate::align::{Hypothesis, Track};
use crate::camera::Intrinsics;
use crate::geometry::Se2;
use crate::lidar::icp::{align_to, IcpError, IcpParams, IcpTarget};
use crate::lidar::motion_between;
use nalgebra::{Matrix3, Point2, Vector2};
use std::collections::VecDeque;

/// What the camera contributes to a keyframe (only with a usable alignment).
#[derive(Debug, Clone, Copy)]
pub struct VisionInput<'a> {
    /// KLT tracks from the previous keyframe's image to this one (pixels).
    pub tracks: &'a [Track],
    /// The alignment in force (estimated before this keyframe).
    pub hypothesis: &'a Hypothesis,
    /// Camera intrinsics.
    pub intrinsics: &'a Intrinsics,
    /// The previous keyframe's LiDAR ranges (`crate::align::free_space`):
    /// only tracks inside them are taken for floor.
    pub free_space: Option<&'a crate::align::free_space::RangeProfile>,
}

/// One keyframe as the odometry reported it.
#[derive(Debug, Clone, Copy)]
pub struct OdometryKeyframe<'a> {
    /// Keyframe id (increasing).
    pub id: u64,
    /// The odometry's pose in the map.
    pub pose: Se2,
    /// Information of `pose` (x, y, theta; map frame).
    pub pose_information: Matrix3<f64>,
    /// Filtered points, LiDAR frame.
    pub points: &'a [Point2<f64>],
}

/// What the tracker did with a keyframe.
#[derive(Debug, Clone)]
pub struct PlanarStep {
    /// The refined pose of this keyframe in the map.
    pub pose: Se2,
    /// Information of `pose` (x, y, theta; map frame) from the window,
    /// relative to its oldest keyframe (the odometry's for the first).
    pub information: Matrix3<f64>,
    /// ICP motion from the previous keyframe (none for the first), its
    /// information without the direction it does not constrain.
    pub icp: Option<MotionEstimate>,
    /// The translation direction (this keyframe's frame) ICP left free.
    pub icp_degenerate: Option<Vector2<f64>>,
    /// The camera's motion, or why there is none (`None`: no vision input).
    pub visual: Option<Result<VisualMotion, VisualError>>,
    /// Whether the visual motion entered the fusion (it is dropped when it
    /// contradicts ICP where ICP is certain: a wrong alignment).
    pub visual_used: bool,
    /// Chi-square of the ICP/visual disagreement.
    pub disagreement_chi2: Option<f64>,
    /// The fused motion from the previous keyframe (before the window's
    /// optimisation).
    pub fused: Option<MotionEstimate>,
    /// ICP edges to older keyframes added.
    pub older_edges: usize,
    /// The refined pose of the previous keyframe after this step's window
    /// optimisation (none for the first keyframe).
    pub prev_pose: Option<Se2>,
}

struct WindowKf {
    id: u64,
    points: Vec<Point2<f64>>,
}

/// The fused keyframe pose chain with its sliding window.
pub struct PlanarTracker {
    params: PlanarParams,
    icp: IcpParams,
    graph: PoseGraph,
    window: VecDeque<WindowKf>,
    /// Last keyframe: id, odometry pose, refined pose.
    last: Option<(u64, Se2, Se2)>,
    /// The last fused keyframe motion (constant-velocity prediction).
    last_motion: Option<Se2>,
}

impl PlanarTracker {
    /// A tracker; `icp` are the scan-matching settings for the edges to
    /// older keyframes (the odometry's).
    pub fn new(params: PlanarParams, icp: IcpParams) -> Self {
        let graph = PoseGraph::new(params.graph.clone());
        Self {
            params,
            icp,
            graph,
            window: VecDeque::new(),
            last: None,
            last_motion: None,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &PlanarParams {
        &self.params
    }

    /// The refined pose of a keyframe still in the window.
    pub fn pose(&self, id: u64) -> Option<Se2> {
        self.graph.pose(id)
    }

    /// The window's graph.
    pub fn graph(&self) -> &PoseGraph {
        &self.graph
    }

    /// `correction` with `refined = correction * odometry` for the last
    /// keyframe (identity before the first).
    pub fn correction(&self) -> Se2 {
        match self.last {
            Some((_, odom, refined)) => refined.compose(&odom.inverse()),
            None => Se2::identity(),
        }
    }

    /// The refined pose of a pose the odometry reports after the last
    /// keyframe (a non-keyframe scan), by the last correction.
    pub fn correct(&self, odometry_pose: &Se2) -> Se2 {
        self.correction().compose(odometry_pose)
    }

    /// A prediction of the motion from the last keyframe to a new one with
    /// odometry pose `pose` (information `info`): the ICP motion, with the
    /// directions it leaves free taken from the last fused motion (constant
    /// velocity, a few centimetres uncertain). The KLT's floor-homography
    /// prior; `None` before the first keyframe.
    pub fn predict(&self, pose: &Se2, info: &Matrix3<f64>) -> Option<Se2> {
        let (_, prev_odom, _) = self.last?;
        let icp = MotionEstimate {
            motion: motion_between(&prev_odom, pose),
            information: motion_information_from_pose(&prev_odom, pose, info),
        };
        let Some(v) = self.last_motion else {
            return Some(icp.motion);
        };
        let velocity = MotionEstimate {
            motion: v,
            information: Matrix3::from_diagonal(&nalgebra::Vector3::new(
                1.0 / (0.03 * 0.03),
                1.0 / (0.03 * 0.03),
                1.0 / (0.03 * 0.03),
            )),
        };
        Some(fuse(&icp, &velocity).estimate.motion)
    }

    /// Processes one keyframe.
    pub fn step(&mut self, kf: &OdometryKeyframe, vision: Option<VisionInput>) -> PlanarStep {
        let Some((prev_id, prev_odom, _)) = self.last else {
            self.graph.add_node(kf.id, kf.pose);
            self.push_window(kf);
            self.last = Some((kf.id, kf.pose, kf.pose));
            return PlanarStep {
                pose: kf.pose,
                information: kf.pose_information,
                icp: None,
                icp_degenerate: None,
                visual: None,
                visual_used: false,
                disagreement_chi2: None,
                fused: None,
                older_edges: 0,
                prev_pose: None,
            };
        };
        let (information, degenerate) = deflate_degenerate(
            &motion_information_from_pose(&prev_odom, &kf.pose, &kf.pose_information),
            self.params.icp_soft_ratio,
            self.params.icp_degenerate_ratio,
        );
        let icp = MotionEstimate {
            motion: motion_between(&prev_odom, &kf.pose),
            information,
        };
        let visual = vision.map(|v| {
            visual_motion_in(
                v.tracks,
                v.hypothesis,
                v.intrinsics,
                Some(&icp.motion),
                &self.params.visual,
                v.free_space,
            )
        });
        let (mut fused, mut chi2, mut used) = (icp, None, false);
        if let Some(Ok(v)) = &visual {
            let f = fuse(&icp, &v.estimate);
            chi2 = Some(f.chi2);
            if f.chi2 <= self.params.max_disagreement_chi2 {
                fused = f.estimate;
                used = true;
            } else {
                tracing::debug!(
                    keyframe = kf.id,
                    chi2 = f.chi2,
                    "visual motion contradicts ICP; not fused"
                );
            }
        }
        // Seed the new node from the previous node's refined pose.
        let prev_refined = self
            .graph
            .pose(prev_id)
            .unwrap_or_else(|| self.last.map(|(_, _, refined)| refined).unwrap_or(kf.pose));
        let seed = prev_refined.compose(&fused.motion.inverse());
        if self.graph.pose(prev_id).is_none() {
            // The chain broke (e.g. a window of one): restart it here.
            self.graph.clear();
            self.window.clear();
        }
        self.graph.add_node(kf.id, seed);
        self.graph.add_edge(prev_id, kf.id, EdgeKind::Icp, icp);
        if used {
            if let Some(Ok(v)) = &visual {
                self.graph
                    .add_edge(prev_id, kf.id, EdgeKind::Visual, v.estimate);
            }
        }
        let older_edges = self.older_edges(kf, &seed);
        self.push_window(kf);
        self.graph.optimize();
        let pose = self.graph.pose(kf.id).unwrap_or(seed);
        self.last = Some((kf.id, kf.pose, pose));
        let pose_information = self.graph.information(kf.id).unwrap_or(kf.pose_information);
        self.last_motion = Some(fused.motion);
        PlanarStep {
            pose,
            information: pose_information,
            icp: Some(icp),
            icp_degenerate: degenerate,
            visual,
            visual_used: used,
            disagreement_chi2: chi2,
            fused: Some(fused),
            older_edges,
            prev_pose: Some(self.graph.pose(prev_id).unwrap_or(prev_refined)),
        }
    }

    fn push_window(&mut self, kf: &OdometryKeyframe) {
        self.window.push_back(WindowKf {
            id: kf.id,
            points: kf.points.to_vec(),
        });
        let keep = self.params.graph.window.max(2);
        while self.window.len() > keep {
            self.window.pop_front();
        }
    }

    /// ICP edges from older keyframes of the window to this one.
    fn older_edges(&mut self, kf: &OdometryKeyframe, seed: &Se2) -> usize {
        if self.params.older_edge_offsets.iter().all(|o| *o < 2) {
            return 0;
        }
        let target = match IcpTarget::new(kf.points, &self.icp) {
            Ok(t) => t,
            Err(e) => {
                tracing::debug!(keyframe = kf.id, %e, "no target for older edges");
                return 0;
            }
        };
        let n = self.window.len();
        let mut added = 0;
        for &off in &self.params.older_edge_offsets {
            // The window holds the keyframes before this one: offset 1 is
            // the last of them.
            if off < 2 || off > n {
                continue;
            }
            let old = &self.window[n - off];
            let Some(old_pose) = self.graph.pose(old.id) else {
                continue;
            };
            let initial = motion_between(&old_pose, seed);
            let r = match align_to(&old.points, &target, &initial, &self.icp) {
                Ok(r) => r,
                Err(IcpError::NotConverged { result }) => *result,
                Err(_) => continue,
            };
            if r.inlier_fraction < self.params.older_edge_min_inliers
                || r.rmse > self.params.older_edge_max_rmse
            {
                continue;
            }
            let (information, _) = deflate_degenerate(
                &r.information,
                self.params.icp_soft_ratio,
                self.params.icp_degenerate_ratio,
            );
            let m = MotionEstimate {
                motion: r.motion,
                information,
            };
            if self.graph.add_edge(old.id, kf.id, EdgeKind::Icp, m) {
                added += 1;
            }
        }
        added
    }
}
