//! Scoring a draw against the simulator's truth, with docs/design.md §9.4's
//! definitions (its "Must show"):
//! - the error of an alignment, against the truth of its keyframe: the
//!   geodesic rotation angle of the camera, its horizontal offset and its
//!   height ([`alignment_error`]);
//! - within tolerance: at most 0.3 deg / 2 cm / 1 cm ([`TOLERANCE`]);
//! - a turn: a heading change of at least 15 deg within 10 keyframes
//!   ([`first_turn`]);
//! - a false-valid keyframe: one marked usable (what becomes `camera_valid`)
//!   whose alignment is more than 1 deg / 6 cm / 3 cm off or of the wrong
//!   handedness ([`FALSE_VALID`]), counted from the second keyframe after a
//!   knock ([`KNOCK_GRACE`]).

use super::generate::DrawFacts;
use crate::simulator::Extrinsic;
use layoutd_fusion::align::Hypothesis;
use serde::Serialize;

/// Within tolerance: rotation (deg), horizontal offset (m), height (m).
pub const TOLERANCE: [f64; 3] = [0.3, 0.02, 0.01];
/// A usable alignment further off than this in any part is false-valid.
pub const FALSE_VALID: [f64; 3] = [1.0, 0.06, 0.03];
/// A turn: at least this heading change (deg) ...
pub const TURN_DEG: f64 = 15.0;
/// ... within this many keyframes.
pub const TURN_WINDOW: usize = 10;
/// Aligned in time: within this many keyframes of the first turn (textured
/// walls), and of the first turn after a knock (re-alignment).
pub const ALIGN_WITHIN: usize = 10;
/// Aligned in time with plain painted walls.
pub const ALIGN_WITHIN_PLAIN: usize = 20;
/// Keyframes at and after a knock not counted as false-valid: the first
/// keyframe after it (the engine sees the moved camera there for the first
/// time); counting starts at the second.
pub const KNOCK_GRACE: usize = 1;

/// The first keyframe index `k >= from` at which the heading has changed by
/// at least [`TURN_DEG`] within the last [`TURN_WINDOW`] keyframes, counting
/// only keyframes from `from` on (`headings` unwrapped, radians).
pub fn first_turn(headings: &[f64], from: usize) -> Option<usize> {
    let need = TURN_DEG.to_radians();
    (from..headings.len()).find(|&k| {
        let lo = from.max(k.saturating_sub(TURN_WINDOW));
        headings[lo..k]
            .iter()
            .any(|h| (headings[k] - h).abs() >= need)
    })
}

/// Error of a hypothesis against the truth: the camera's geodesic rotation
/// angle (deg), its horizontal position (m) and its height (m), as absolute
/// values. Both camera poses are in the physical (un-mirrored) LiDAR frame.
pub fn alignment_error(h: &Hypothesis, truth: &Extrinsic) -> [f64; 3] {
    let ours = h.camera_pose_in_lidar();
    let t = &truth.t_lidar_cam;
    [
        (t.rotation.inverse() * ours.rotation).angle().to_degrees(),
        (t.translation.vector.xy() - ours.translation.vector.xy()).norm(),
        (h.d - truth.camera_height).abs(),
    ]
}

/// The error split for diagnostics (not scored): the signed heading error of
/// the camera's optical axis on the floor (deg), the angle between the two
/// verticals in the camera frame (deg), and the horizontal position error
/// along and across the true optical axis's floor direction (m), and the
/// signed height error (m, ours minus the truth).
pub fn error_parts(h: &Hypothesis, truth: &Extrinsic) -> [f64; 5] {
    let ours = h.camera_pose_in_lidar();
    let t = &truth.t_lidar_cam;
    let up = nalgebra::Vector3::z();
    let vertical = (t.rotation.inverse() * up)
        .angle(&(ours.rotation.inverse() * up))
        .to_degrees();
    let axis = nalgebra::Vector3::z();
    let (ft, fo) = (t.rotation * axis, ours.rotation * axis);
    let (ht, ho) = (ft.y.atan2(ft.x), fo.y.atan2(fo.x));
    let heading = nalgebra::Rotation2::new(ho - ht).angle().to_degrees();
    let e = ours.translation.vector.xy() - t.translation.vector.xy();
    let fwd = nalgebra::Vector2::new(ht.cos(), ht.sin());
    let left = nalgebra::Vector2::new(-fwd.y, fwd.x);
    [
        heading,
        vertical,
        e.dot(&fwd),
        e.dot(&left),
        h.d - truth.camera_height,
    ]
}

/// Whether every part of `e` is at most the bound's.
pub fn within(e: &[f64; 3], bound: &[f64; 3]) -> bool {
    e.iter().zip(bound).all(|(v, b)| *v <= *b)
}

/// One keyframe as the engine left it, against the truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KeyframeScore {
    /// 0-based keyframe index (the simulator's keyframe `index + 1`).
    pub index: usize,
    /// The truth's mount epoch (0 before the first knock).
    pub truth_epoch: usize,
    /// Alignment state (serialised as its name, e.g. `"Tracking"`).
    pub state: layoutd_fusion::align::AlignmentState,
    /// The engine's epoch.
    pub epoch: u64,
    /// Marked usable (what becomes `camera_valid`).
    pub usable: bool,
    /// Whether the best hypothesis has the LiDAR's true handedness.
    pub handedness_right: Option<bool>,
    /// Error of the best hypothesis (see [`alignment_error`]).
    pub error: Option<[f64; 3]>,
    /// [`error_parts`] of the best hypothesis (diagnostics).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_parts: Option<[f64; 5]>,
    /// The reported 3 sigma's heading and vertical shares, and that of the
    /// verticals its evidence was measured under (deg).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma3_parts: Option<[f64; 3]>,
    /// The 3-sigma bounds the status reports for rotation (deg), position
    /// (m) and height (m), when it reports any.
    pub sigma3: Option<[f64; 3]>,
    /// KLT tracks.
    pub tracks: usize,
    /// The numbers the best hypothesis was judged on at this pair
    /// (diagnostics; absent without a best or a pair).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub best_pair: Option<layoutd_fusion::align::ransac::PairVerdict>,
    /// Why the best is not usable yet, while `Confirming`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub confirm_reason: Option<layoutd_fusion::align::ConfirmReason>,
}

impl KeyframeScore {
    /// Usable and within tolerance with the right handedness.
    pub fn aligned(&self) -> bool {
        self.usable
            && self.handedness_right == Some(true)
            && self.error.is_some_and(|e| within(&e, &TOLERANCE))
    }

    /// Usable and off by more than [`FALSE_VALID`], of the wrong
    /// handedness, or without a hypothesis at all.
    pub fn false_valid(&self) -> bool {
        self.usable
            && (self.handedness_right != Some(true)
                || self.error.is_none_or(|e| !within(&e, &FALSE_VALID)))
    }
}

/// How a knock was recovered from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KnockScore {
    /// The knock happens just before this keyframe (1-based, as in the file).
    pub at_keyframe: usize,
    /// 0-based index of the first turn after it.
    pub turn: Option<usize>,
    /// 0-based index of the first keyframe after it aligned within
    /// tolerance of the new mount.
    pub realigned_at: Option<usize>,
    /// Keyframes from that turn to the re-alignment (0 when it came before
    /// the turn).
    pub keyframes_to_realign: Option<usize>,
    /// Re-aligned within [`ALIGN_WITHIN`] keyframes of that turn.
    pub in_time: bool,
}

/// A draw's figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DrawScore {
    /// Keyframes the engine processed.
    pub keyframes: usize,
    /// Keyframes the engine failed on (skipped, as the offline runner does).
    pub skipped: usize,
    /// 0-based index of the first turn.
    pub first_turn: usize,
    /// 0-based index of the first keyframe aligned within tolerance (before
    /// any knock).
    pub aligned_at: Option<usize>,
    /// Keyframes from the first turn to that (0 when it came before it).
    pub keyframes_to_align: Option<usize>,
    /// Aligned within [`ALIGN_WITHIN`] keyframes of the first turn.
    pub aligned_within_10: bool,
    /// Aligned within the limit for its walls: [`ALIGN_WITHIN`]
    /// textured, [`ALIGN_WITHIN_PLAIN`] plain.
    pub aligned_in_time: bool,
    /// Each knock's recovery.
    pub knocks: Vec<KnockScore>,
    /// False-valid keyframes (see the module doc).
    pub false_valid: usize,
    /// Their 0-based indices.
    pub false_valid_at: Vec<usize>,
    /// The worst error among them.
    pub false_valid_worst: Option<[f64; 3]>,
    /// `Some(true)` when every usable keyframe had the right handedness,
    /// `Some(false)` when one had the wrong one, `None` when none was usable.
    pub handedness_right: Option<bool>,
    /// Keyframes marked usable.
    pub usable: usize,
    /// Usable keyframes with a reported 3 sigma.
    pub sigma_reported: usize,
    /// Of those, the ones whose true error is inside it in every part.
    pub sigma_inside: usize,
    /// Error of the best hypothesis at the last keyframe.
    pub final_error: Option<[f64; 3]>,
    /// State at the last keyframe.
    pub final_state: String,
}

/// Scores a draw's keyframes (`rows`, in order, one per processed
/// keyframe); `headings` are the true LiDAR headings of all keyframes.
pub fn score_draw(facts: &DrawFacts, headings: &[f64], rows: &[KeyframeScore]) -> DrawScore {
    let knock_idx: Vec<usize> = facts
        .knocks
        .iter()
        .map(|k| k.at_keyframe.saturating_sub(1))
        .collect();
    let first_knock = knock_idx.first().copied().unwrap_or(usize::MAX);
    let first_turn_k = first_turn(headings, 0).unwrap_or(facts.first_turn);
    let aligned_at = rows
        .iter()
        .take_while(|r| r.index < first_knock)
        .find(|r| r.aligned())
        .map(|r| r.index);
    let keyframes_to_align = aligned_at.map(|a| a.saturating_sub(first_turn_k));
    let limit = if facts.plain_walls {
        ALIGN_WITHIN_PLAIN
    } else {
        ALIGN_WITHIN
    };
    let knocks = facts
        .knocks
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let b = knock_idx[i];
            let end = knock_idx.get(i + 1).copied().unwrap_or(usize::MAX);
            let turn = first_turn(headings, b);
            let realigned_at = rows
                .iter()
                .filter(|r| r.index >= b && r.index < end)
                .find(|r| r.aligned())
                .map(|r| r.index);
            let keyframes_to_realign = match (realigned_at, turn) {
                (Some(a), Some(t)) => Some(a.saturating_sub(t)),
                _ => None,
            };
            KnockScore {
                at_keyframe: k.at_keyframe,
                turn,
                realigned_at,
                keyframes_to_realign,
                in_time: keyframes_to_realign.is_some_and(|n| n <= ALIGN_WITHIN),
            }
        })
        .collect();
    let graced = |i: usize| knock_idx.iter().any(|&b| i >= b && i < b + KNOCK_GRACE);
    let fv: Vec<&KeyframeScore> = rows
        .iter()
        .filter(|r| r.false_valid() && !graced(r.index))
        .collect();
    let false_valid_worst = fv
        .iter()
        .filter_map(|r| r.error)
        .reduce(|a, b| [a[0].max(b[0]), a[1].max(b[1]), a[2].max(b[2])]);
    let usable: Vec<&KeyframeScore> = rows.iter().filter(|r| r.usable).collect();
    let handedness_right = if usable.is_empty() {
        None
    } else {
        Some(usable.iter().all(|r| r.handedness_right == Some(true)))
    };
    let with_sigma: Vec<(&[f64; 3], &[f64; 3])> = usable
        .iter()
        .filter_map(|r| Some((r.error.as_ref()?, r.sigma3.as_ref()?)))
        .collect();
    let last = rows.last();
    DrawScore {
        keyframes: rows.len(),
        skipped: facts.keyframes.saturating_sub(rows.len()),
        first_turn: first_turn_k,
        aligned_at,
        keyframes_to_align,
        aligned_within_10: keyframes_to_align.is_some_and(|n| n <= ALIGN_WITHIN),
        aligned_in_time: keyframes_to_align.is_some_and(|n| n <= limit),
        knocks,
        false_valid: fv.len(),
        false_valid_at: fv.iter().map(|r| r.index).collect(),
        false_valid_worst,
        handedness_right,
        usable: usable.len(),
        sigma_reported: with_sigma.len(),
        sigma_inside: with_sigma.iter().filter(|(e, s)| within(e, s)).count(),
        final_error: last.and_then(|r| r.error),
        final_state: last.map_or_else(String::new, |r| r.state.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_turn_needs_15_degrees_within_10_keyframes() {
        let d = |v: f64| v.to_radians();
        // 2 deg per keyframe: 15 deg is reached over 8 keyframes (at 8).
        let h: Vec<f64> = (0..30).map(|k| d(2.0 * k as f64)).collect();
        assert_eq!(first_turn(&h, 0), Some(8));
        // 1 deg per keyframe: 10 keyframes give only 10 deg, never a turn.
        let slow: Vec<f64> = (0..30).map(|k| d(k as f64)).collect();
        assert_eq!(first_turn(&slow, 0), None);
        // Counting from a knock at 20 ignores the heading before it.
        let mut step = vec![0.0; 20];
        step.extend((0..10).map(|_| d(40.0)));
        assert_eq!(first_turn(&step, 0), Some(20));
        assert_eq!(first_turn(&step, 21), None);
    }

    fn row(index: usize, usable: bool, e: [f64; 3], right: bool) -> KeyframeScore {
        KeyframeScore {
            index,
            truth_epoch: 0,
            state: layoutd_fusion::align::AlignmentState::default(),
            epoch: 0,
            usable,
            handedness_right: Some(right),
            error: Some(e),
            error_parts: None,
            sigma3_parts: None,
            sigma3: None,
            tracks: 0,
            best_pair: None,
            confirm_reason: None,
        }
    }

    #[test]
    fn false_valid_is_usable_and_far_off_or_mirrored() {
        assert!(!row(0, true, [0.9, 0.05, 0.02], true).false_valid());
        assert!(row(0, true, [1.1, 0.0, 0.0], true).false_valid());
        assert!(row(0, true, [0.0, 0.07, 0.0], true).false_valid());
        assert!(row(0, true, [0.0, 0.0, 0.031], true).false_valid());
        assert!(row(0, true, [0.0, 0.0, 0.0], false).false_valid());
        assert!(!row(0, false, [9.0, 9.0, 9.0], false).false_valid());
        assert!(row(0, true, [0.29, 0.019, 0.009], true).aligned());
        assert!(!row(0, true, [0.31, 0.0, 0.0], true).aligned());
        assert!(!row(0, false, [0.0, 0.0, 0.0], true).aligned());
    }
}
