//! The per-keyframe record of the online alignment state that the runner
//! collects and alignment.json's history is written from. A module of its
//! own so that the runner (run.rs) and the writers (outputs.rs) both import
//! it and neither imports the other's internals.

use serde::Serialize;

/// One keyframe's record in alignment.json's history.
#[derive(Debug, Clone, Serialize)]
pub struct HistoryEntry {
    /// Dataset index N.
    pub scan: u64,
    /// Keyframe id.
    pub keyframe: u64,
    /// Alignment state name.
    pub state: String,
    /// Alignment epoch.
    pub epoch: u64,
    /// Live hypotheses.
    pub hypotheses: usize,
    /// RANSAC iterations spent at this keyframe.
    pub iterations: usize,
    /// Inlier ratio of the best on this pair.
    pub inlier_ratio: f64,
    /// Support of the best.
    pub support: f64,
    /// Confidence of the best.
    pub confidence: f64,
    /// The best hypothesis (d, phi, o, mirrored), if any.
    pub best: Option<(f64, f64, [f64; 2], bool)>,
    /// KLT tracks that passed the forward-backward check.
    pub tracks: usize,
    /// What the best hypothesis was assessed on at this pair (floor
    /// inliers, floor turn and `w` against the prediction, epipolar inlier
    /// ratio): why a pair did or did not support it.
    pub verdict: Option<layoutd_fusion::align::ransac::PairVerdict>,
}
