//! Planar localisation where the LiDAR alone fails (docs/design.md §8;
//! the paper's section III, "the localization and mapping is refined using
//! the fused data").
//!
//! In a corridor with parallel walls point-to-line ICP constrains nothing
//! along the axis. Once the camera is aligned (eq. 2: `x_w = d R_phi q + o`),
//! floor features seen top-down and scaled by `d` give metric planar motion
//! ([`visual`]); it is fused with the ICP motion by information, not by
//! switching ([`fuse`]), and the keyframe poses are kept consistent over a
//! sliding window by a small pose graph ([`graph`]) with bounded memory.
//!
//! # Motion parameterisation (shared by every estimate here)
//! A relative motion between keyframes `i` and `j` is `M = (t_x, t_y, theta)`
//! with `x_j = R(theta) x_i + t` for a static point (docs/design.md §4.5,
//! [`crate::lidar::odometry::OdometryUpdate::motion`]), in the LiDAR frame as
//! reported (mirrored LiDARs included). Informations are 3x3 on exactly these
//! three numbers (translation in keyframe `j`'s frame, additive perturbation),
//! as [`crate::lidar::odometry::OdometryUpdate::motion_information`], so that
//! ICP and camera estimates can be added.

pub mod fuse;
pub mod global;
pub mod graph;
pub mod loops;
pub mod tracker;
pub mod visual;

pub use fuse::{deflate_degenerate, fuse, motion_information_from_pose, FusedMotion};
pub use global::{GlobalGraph, GlobalReport, LoopEdge};
pub use graph::{EdgeKind, GraphReport, PoseGraph, PoseGraphParams};
pub use loops::{LoopCloser, LoopOutcome, LoopParams, LoopRejection, LoopStats};
pub use tracker::{OdometryKeyframe, PlanarStep, PlanarTracker, VisionInput};
pub use visual::{visual_motion, VisualError, VisualMotion, VisualParams};

use crate::geometry::Se2;
use nalgebra::{Matrix3, Vector3};

/// A relative motion `x_j = R x_i + t` with its information on `(t_x, t_y, theta)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionEstimate {
    /// The motion.
    pub motion: Se2,
    /// Information (inverse covariance) of `(t_x, t_y, theta)`.
    pub information: Matrix3<f64>,
}

impl MotionEstimate {
    /// The motion as the parameter vector `(t_x, t_y, theta)`.
    pub fn vector(&self) -> Vector3<f64> {
        Vector3::new(self.motion.x, self.motion.y, self.motion.theta)
    }

    /// The estimate expressed in the mirrored frame (`S M S`, `S = diag(1,
    /// -1)`): y and theta change sign, so the information becomes `S3 I S3`
    /// with `S3 = diag(1, -1, -1)`. Used both ways (its own inverse).
    pub fn mirrored(&self, mirrored: bool) -> Self {
        if !mirrored {
            return *self;
        }
        let s = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        Self {
            motion: Se2::new(self.motion.x, -self.motion.y, -self.motion.theta),
            information: s * self.information * s,
        }
    }
}

/// Settings of the fused planar localisation in the engine.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarParams {
    /// Fuse the camera's planar motion at all (`false`: LiDAR-only poses, for
    /// comparison runs).
    pub enabled: bool,
    /// The visual odometry.
    pub visual: VisualParams,
    /// The sliding-window pose graph.
    pub graph: PoseGraphParams,
    /// ICP informations whose weakest translation direction has less than
    /// this share of the strongest's are discounted along it
    /// ([`fuse::deflate_degenerate`]).
    pub icp_soft_ratio: f64,
    /// Below this share ICP is degenerate along that direction (nothing is
    /// left of it; the pair is not shown to the aligner unless the camera
    /// measured the motion).
    pub icp_degenerate_ratio: f64,
    /// Reject a visual motion whose disagreement with ICP, `(x_v - x_l)^T
    /// (C_l + C_v)^-1 (x_v - x_l)`, exceeds this (3 dof): the alignment is
    /// then wrong, not the LiDAR. Directions ICP does not constrain have a
    /// large `C_l`, so a corridor's sliding axis is never the reason.
    pub max_disagreement_chi2: f64,
    /// ICP edges to older keyframes of the window, at these index offsets
    /// (1 = the previous keyframe, whose edge the odometry already gives).
    pub older_edge_offsets: Vec<usize>,
    /// An ICP edge to an older keyframe is kept only with at least this
    /// inlier fraction ...
    pub older_edge_min_inliers: f64,
    /// ... and at most this point-to-line RMSE (m).
    pub older_edge_max_rmse: f64,
    /// Keep using the last usable alignment for this many keyframes while
    /// the aligner is not usable (it re-establishes itself after losing
    /// support for a few keyframes; the camera is rigid on the robot, and a
    /// visual motion from a stale alignment after a bump is still gated by
    /// its floor inliers and its agreement with ICP).
    pub hold_alignment_keyframes: u64,
    /// Feed the aligner the fused keyframe motion instead of the raw ICP
    /// motion (in a corridor the ICP motion along the axis is wrong and the
    /// hypothesis would lose its epipolar support, switching vision off).
    pub fused_motion_to_aligner: bool,
}

impl Default for PlanarParams {
    fn default() -> Self {
        Self {
            enabled: true,
            visual: VisualParams::default(),
            graph: PoseGraphParams::default(),
            icp_soft_ratio: 0.2,
            icp_degenerate_ratio: 0.05,
            max_disagreement_chi2: 200.0,
            older_edge_offsets: vec![2, 4, 8],
            older_edge_min_inliers: 0.6,
            older_edge_max_rmse: 0.03,
            hold_alignment_keyframes: 40,
            fused_motion_to_aligner: true,
        }
    }
}
