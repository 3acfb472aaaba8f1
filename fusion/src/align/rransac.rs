//! Recursive RANSAC over the keyframe stream (docs/design.md §6.5): a bounded set
//! of hypotheses with decayed support; those a new keyframe pair supports are
//! refitted with their accumulated inliers (motion-cue normal equations), a new
//! one is generated ([`super::ransac::generate`]) when none is consistent,
//! duplicates merge, stale ones expire, and the best is reported with a
//! confidence, a state and an epoch. A bump (the camera moved on the robot)
//! shows as the best failing new pairs and a newly generated one winning.

use super::cue_history::{ChainSums, CueHistory};
use super::extrinsic::Hypothesis;
use super::gate::{self, ConfirmReason, Uncertainty3};
use super::joint::{floor_motion_from_turn, generate_joint, JointError};
use super::motion_cue::{FloorMotion, PairCue};
use super::params::AlignParams;
use super::ransac::{
    add_to_normal, assess, assess_tracking, generate, hypothesis_distance, solve_normal,
    stored_cue, GenerateError, PairObs, PairVerdict,
};
use super::refine::{refine, BoundaryObservation, RefineParams};
use super::similarity::MotionCueNormal;
use super::Track;
use crate::camera::Intrinsics;
use crate::geometry::{Se2, Segment2};
use nalgebra::{Matrix3, Point2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use super::free_space::RangeProfile;

/// What the alignment is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum AlignmentState {
    /// No alignment established yet.
    #[default]
    Searching,
    /// The best hypothesis explains the current keyframes and its own
    /// uncertainty is within the tolerances ([`super::gate`]): usable.
    Tracking,
    /// A hypothesis explains the current keyframes but its evidence does not
    /// yet put it within the tolerances (see
    /// [`AlignmentStatus::confirm_reason`]): not usable.
    Confirming,
    /// The established alignment lost its support (a bump?): searching anew;
    /// the old alignment must not be used for layout meanwhile.
    Realigning,
    /// No hypothesis has explained the data for a long time.
    Lost,
}

impl AlignmentState {
    /// The variant's name, as serde writes it and as trajectory.csv and the
    /// logs show it.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Searching => "Searching",
            Self::Tracking => "Tracking",
            Self::Confirming => "Confirming",
            Self::Realigning => "Realigning",
            Self::Lost => "Lost",
        }
    }
}

impl std::fmt::Display for AlignmentState {
    /// The variant's name; honours width and alignment (`{:12}`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

/// Ground-wall boundary evidence of a keyframe for the refinement.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BoundaryInput {
    /// LiDAR points of the keyframe (LiDAR frame, as reported).
    pub lidar_points: Vec<Point2<f64>>,
    /// Detected ground-wall boundary candidates (image segments, pixels).
    pub segments: Vec<Segment2>,
}

/// One keyframe: the pair it forms with the previous keyframe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyframeInput {
    /// LiDAR motion from the previous keyframe `i` to this one `j`:
    /// `x_j = R^l x_i + t^l` (ICP's output).
    pub lidar_motion_from_prev: Se2,
    /// KLT tracks from the previous keyframe's image to this one (pixels).
    pub tracks: Vec<Track>,
    /// The vision's current camera-to-top-down rotation (eq. 1).
    pub r_g: Matrix3<f64>,
    /// Optional boundary evidence for refinement.
    pub boundary: Option<BoundaryInput>,
    /// Standard error of `r_g`'s vertical (rad), as the vision's accumulator
    /// reports it ([`crate::vision::vanishing::VpAccumulator::standard_error_deg`]);
    /// `None`: the gate uses the scatter of the `R_g` measurements.
    #[serde(default)]
    pub vertical_sd: Option<f64>,
    /// The previous keyframe's LiDAR ranges: the free space this pair's
    /// floor tracks must lie in ([`super::free_space`]). `None`: no such
    /// check.
    #[serde(skip)]
    pub free_space: Option<Arc<RangeProfile>>,
}

impl KeyframeInput {
    /// The pair from LiDAR poses in the map (`pose` maps keyframe coordinates
    /// to the map): motion `= pose_j^-1 * pose_i`.
    pub fn from_poses(prev: &Se2, cur: &Se2, tracks: Vec<Track>, r_g: Matrix3<f64>) -> Self {
        Self {
            lidar_motion_from_prev: cur.inverse().compose(prev),
            tracks,
            r_g,
            boundary: None,
            vertical_sd: None,
            free_space: None,
        }
    }
}

/// A live hypothesis with its support.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackedHypothesis {
    /// Stable identifier.
    pub id: u64,
    /// The alignment.
    pub hypothesis: Hypothesis,
    /// Accumulated motion-cue information (inliers of all supported pairs).
    pub normal: MotionCueNormal,
    /// Decayed sum of the epipolar inlier ratios of supported pairs.
    pub support: f64,
    /// Epipolar inlier ratio on the latest pair.
    pub last_ratio: f64,
    /// Consecutive pairs not supported.
    pub failures: usize,
    /// Pairs that supported it.
    pub supported_pairs: u64,
    /// Keyframe it was generated at.
    pub born: u64,
    /// Number of `R_g` measurements averaged into the hypothesis' `R_g`.
    #[serde(default)]
    pub r_g_count: u32,
    /// Sum of the squared angles (rad^2) between each averaged `R_g`'s
    /// vertical and the running mean before it (the vertical's scatter).
    #[serde(default)]
    pub r_g_sq: f64,
    /// The latest standard error of the vertical the vision reported for a
    /// `R_g` that agreed with the hypothesis (rad).
    #[serde(default)]
    pub vertical_sd: Option<f64>,
    /// Distinct centres of rotation (`p_d`, robot frame, m) of the turning
    /// pairs that supported it (see `AlignParams::min_distinct_turns`).
    #[serde(default)]
    pub turns: Vec<[f64; 2]>,
    /// How well the pairs that support it fit, and whether it must prove
    /// itself again after a failure ([`FitRecord`]).
    #[serde(default)]
    pub fit: FitRecord,
    /// Its motion-cue pairs with the verticals they were measured under,
    /// from which `normal` is rebuilt as the vertical moves
    /// ([`CueHistory`]). Not persisted: a hypothesis read back without it
    /// keeps `normal` as it is (the restored prior gets one from its
    /// evidence).
    #[serde(skip)]
    pub history: Option<CueHistory>,
}

/// How closely a hypothesis' supporting pairs fit it, kept to tell a
/// transient failure (the robot rocked, a blurred image) from a changed
/// mount.
///
/// After a knock the stale alignment fails the pair that straddles it, and
/// the next pairs can still pass its support gates: a straight pair hardly
/// constrains the yaw, and a floor motion 9 % off its prediction passes a
/// 10 % gate. Its motion-cue evidence all predates the knock, so its 3 sigma
/// stays tight and it would be reported usable again while degrees off
/// (the 100-draw sweep: 4 such keyframes in 3 draws, 4-10 deg off, every
/// one with the floor's motion 8.7-9.9 % off where the hypothesis' own pairs
/// before the knock were 0.3-2.8 % off, or its turn 0.12-0.41 deg off
/// against at most 0.04 deg). So a hypothesis that fails a pair becomes
/// *suspect*, and is usable again only after
/// [`AlignParams::recovery_clean_pairs`] consecutive pairs that fit it as
/// closely as the pairs that made it usable did (within
/// [`AlignParams::clean_fit_factor`] times their running mean, never
/// stricter than the floors). A rocking robot's pairs fit as well after the
/// failure as before, so it recovers on the next pair; a knocked mount's do
/// not. A run of [`AlignParams::dirty_run_suspect`] supported but loose
/// pairs makes a hypothesis suspect too (a knock small enough never to fail
/// a pair still shifts every pair's fit).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FitRecord {
    /// Running mean of the floor motion's relative error (`|w - w0| / |w0|`)
    /// over the pairs that supported it while not suspect.
    pub w_error: f64,
    /// Running mean of |floor turn - LiDAR turn| (rad), the same pairs.
    pub turn_error: f64,
    /// Pairs in the running means.
    pub pairs: u32,
    /// Failed a pair and has not yet fitted cleanly since.
    pub suspect: bool,
    /// Consecutive clean supporting pairs.
    pub clean_run: u32,
    /// Consecutive supporting pairs that were not clean.
    pub dirty_run: u32,
}

/// Pairs over which [`FitRecord`]'s running means settle (an exponential
/// mean with weight `1/n` up to this many pairs).
const FIT_MEMORY: u32 = 20;

/// Pairs [`FitRecord`]'s means need before a pair is judged against them.
const MIN_FIT_PAIRS: u32 = 4;

impl FitRecord {
    /// Whether a supporting pair fits as closely as the record's pairs.
    fn is_clean(&self, v: &super::ransac::PairVerdict, params: &AlignParams) -> bool {
        let k = params.clean_fit_factor;
        let w_lim = (k * self.w_error).max(params.clean_floor_w_error);
        let t_lim = (k * self.turn_error).max(params.clean_floor_turn_error);
        let tilt = nalgebra::Vector3::from(v.tilt).norm();
        let saturated = params.epipolar_max_tilt > 0.0 && tilt >= 0.99 * params.epipolar_max_tilt;
        v.floor_w_error.is_finite()
            && v.floor_w_error <= w_lim
            && v.floor_turn_diff.abs() <= t_lim
            && !saturated
    }

    /// Records a pair's outcome for the hypothesis.
    fn note(&mut self, supported: bool, v: &super::ransac::PairVerdict, params: &AlignParams) {
        if !supported {
            // A young hypothesis' failures are its own inaccuracy, which its
            // wide 3 sigma already covers; suspicion is for an established
            // fit that stops fitting.
            self.suspect |= self.pairs >= MIN_FIT_PAIRS;
            self.clean_run = 0;
            self.dirty_run = 0;
            return;
        }
        // Until the means rest on a few pairs there is nothing to compare
        // with: every supporting pair counts as clean.
        let clean = self.pairs < MIN_FIT_PAIRS || self.is_clean(v, params);
        if !self.suspect && v.floor_w_error.is_finite() {
            self.pairs = (self.pairs + 1).min(FIT_MEMORY);
            let a = 1.0 / f64::from(self.pairs);
            self.w_error += a * (v.floor_w_error - self.w_error);
            self.turn_error += a * (v.floor_turn_diff.abs() - self.turn_error);
        }
        if clean {
            self.clean_run += 1;
            self.dirty_run = 0;
        } else {
            self.dirty_run += 1;
            self.clean_run = 0;
            if self.dirty_run >= params.dirty_run_suspect.max(1) {
                self.suspect = true;
            }
        }
        if self.suspect && self.clean_run >= params.recovery_clean_pairs {
            self.suspect = false;
        }
    }
}

/// A window pair's floor motion found without a hypothesis is found again
/// once the vertical has moved this far (rad) from the one it was found
/// under.
const JOINT_REFIT_ANGLE: f64 = 0.2 * std::f64::consts::PI / 180.0;

/// Angle (rad) between the verticals (third rows) of two `R_g`.
fn vertical_angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let (a, b) = (a.row(2), b.row(2));
    (a.dot(&b) / (a.norm() * b.norm()).max(1e-12))
        .clamp(-1.0, 1.0)
        .acos()
}

/// At most this many distinct turns are remembered per hypothesis.
const MAX_TURNS: usize = 16;

impl TrackedHypothesis {
    /// Records a supporting pair's turn when it turns enough and about a
    /// centre farther than `distinct_turn_separation` from the known ones.
    fn note_turn(&mut self, pair: &PairObs, params: &AlignParams) {
        if pair.rotation() < params.min_pair_rotation || self.turns.len() >= MAX_TURNS {
            return;
        }
        let Ok(cue) = PairCue::new(&pair.motion, false, params.min_pair_rotation) else {
            return;
        };
        let p = [cue.p_d.x, cue.p_d.y];
        let sep = params.distinct_turn_separation;
        if self
            .turns
            .iter()
            .all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > sep)
        {
            self.turns.push(p);
        }
    }

    /// The part of its evidence's vertical error no correction follows
    /// (rad, [`CueHistory::uncorrected_offset`]).
    fn evidence_vertical_offset(&self) -> f64 {
        self.history
            .as_ref()
            .map_or(0.0, |h| h.uncorrected_offset(&self.hypothesis.r_g))
    }

    /// Adds a supported pair's cue to its evidence: kept in its history
    /// (and the normal equations rebuilt from it), else added directly.
    /// `rho`: the correlation of consecutive pairs' errors
    /// ([`CueHistory::normal`]).
    fn add_cue(
        &mut self,
        pair: &PairObs,
        f: &FloorMotion,
        k: &Intrinsics,
        params: &AlignParams,
        rho: [f64; 2],
    ) {
        match &mut self.history {
            Some(hist) => {
                let cue = stored_cue(&self.hypothesis, pair, f, k, params, hist.heading());
                hist.push(cue, &self.hypothesis.r_g);
                self.normal = hist.normal(&self.hypothesis.r_g, rho);
            }
            None => add_to_normal(&mut self.normal, &self.hypothesis, pair, f, params),
        }
    }

    /// The vertical's standard deviation (rad): the vision's, else the
    /// scatter of the averaged `R_g`.
    fn vertical_sd(&self, params: &AlignParams) -> Option<f64> {
        self.vertical_sd.or_else(|| {
            gate::vertical_sigma(self.r_g_sq, self.r_g_count, params.r_g_average_window)
        })
    }
}

/// What a hypothesis has learned from the pairs that supported it, beyond
/// its parameters: persisted with it, so that a restored alignment's refits
/// add new pairs to this evidence instead of starting over from the first
/// few new pairs (two pairs fit `(d, phi, o)` poorly: centimetres).
///
/// Fixed size whatever the run length: the motion-cue normal equations
/// (their information matrix and vector, eq. 3 rearranged, see
/// [`MotionCueNormal`]) expressed in the hypothesis' above-view axes (its
/// `R_g`), and how many `R_g` measurements its `R_g` averages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HypothesisEvidence {
    /// Accumulated motion-cue normal equations of the supported pairs.
    pub normal: MotionCueNormal,
    /// Number of `R_g` measurements averaged into the hypothesis' `R_g`.
    pub r_g_count: u32,
}

/// Why persisted evidence was not accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvidenceError {
    /// A number is NaN or infinite.
    #[error("{field}: not a finite number")]
    NotFinite {
        /// Which value (`normal.n`, `normal.b`).
        field: &'static str,
    },
    /// The information matrix is not symmetric.
    #[error("normal.n: not symmetric (largest asymmetry {asymmetry:.3e})")]
    NotSymmetric {
        /// max |n_ij - n_ji|.
        asymmetry: f64,
    },
    /// The information matrix has a negative eigenvalue.
    #[error("normal.n: not positive semi-definite (smallest eigenvalue {min_eigenvalue:.3e})")]
    NotPositive {
        /// Its smallest eigenvalue.
        min_eigenvalue: f64,
    },
    /// Information without pairs, or pairs without information.
    #[error("normal.pairs is {pairs} but the information matrix is {what}")]
    PairsMismatch {
        /// The recorded pair count.
        pairs: usize,
        /// "zero" or "non-zero".
        what: &'static str,
    },
    /// The normal equations are singular or give an implausible mounting
    /// (height or offset out of the configured bounds).
    #[error("normal: its solution is singular or an implausible mounting")]
    Unsolvable,
    /// The evidence does not describe the hypothesis it was saved with.
    #[error(
        "it does not describe the alignment: its solution differs by {angle_deg:.2} deg, \
         {distance_m:.3} m, {height_ratio:.3} relative height"
    )]
    Inconsistent {
        /// Heading difference (deg).
        angle_deg: f64,
        /// Camera centre difference (m).
        distance_m: f64,
        /// Relative height difference.
        height_ratio: f64,
    },
}

impl HypothesisEvidence {
    /// Checks what can be checked without the hypothesis: finite numbers, a
    /// symmetric positive semi-definite information matrix, a pair count
    /// that matches it. Persisted files are checked with this at load.
    pub fn validate(&self) -> Result<(), EvidenceError> {
        let n = &self.normal.n;
        if n.iter().any(|v| !v.is_finite()) {
            return Err(EvidenceError::NotFinite { field: "normal.n" });
        }
        if self.normal.b.iter().any(|v| !v.is_finite()) {
            return Err(EvidenceError::NotFinite { field: "normal.b" });
        }
        if self.normal.n_along.iter().any(|v| !v.is_finite())
            || self.normal.b_along.iter().any(|v| !v.is_finite())
            || !self.normal.c.is_finite()
            || !self.normal.c_along.is_finite()
        {
            return Err(EvidenceError::NotFinite {
                field: "normal.n_along, b_along, c or c_along",
            });
        }
        let scale = n.amax().max(1e-300);
        let asymmetry = (n - n.transpose()).amax();
        if asymmetry > 1e-9 * scale {
            return Err(EvidenceError::NotSymmetric { asymmetry });
        }
        let zero = n.amax() == 0.0;
        match (self.normal.pairs, zero) {
            (0, false) => {
                return Err(EvidenceError::PairsMismatch {
                    pairs: 0,
                    what: "non-zero",
                })
            }
            (p, true) if p > 0 => {
                return Err(EvidenceError::PairsMismatch {
                    pairs: p,
                    what: "zero",
                })
            }
            _ => {}
        }
        let min_eigenvalue = n.symmetric_eigenvalues().min();
        if min_eigenvalue < -1e-9 * scale {
            return Err(EvidenceError::NotPositive { min_eigenvalue });
        }
        Ok(())
    }

    /// Checks that the evidence describes `h`: the normal equations, solved
    /// around `h` like a refit does, must land within the duplicate-merge
    /// distances of `h` (the same mounting).
    pub fn check_against(&self, h: &Hypothesis, params: &AlignParams) -> Result<(), EvidenceError> {
        self.validate()?;
        if self.normal.pairs == 0 {
            return Ok(());
        }
        let Some(s) = solve_normal(h, &self.normal, params) else {
            return Err(EvidenceError::Unsolvable);
        };
        let (ang, dist, dh) = hypothesis_distance(h, &s);
        if ang < params.merge_angle
            && dist < params.merge_distance
            && dh < params.merge_height_ratio
        {
            Ok(())
        } else {
            Err(EvidenceError::Inconsistent {
                angle_deg: ang.to_degrees(),
                distance_m: dist,
                height_ratio: dh,
            })
        }
    }
}

impl TrackedHypothesis {
    /// Its evidence, to persist with the hypothesis.
    pub fn evidence(&self) -> HypothesisEvidence {
        HypothesisEvidence {
            normal: self.normal,
            r_g_count: self.r_g_count,
        }
    }
}

/// Status after each keyframe (what the daemon publishes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct AlignmentStatus {
    /// Keyframes pushed so far.
    pub keyframe: u64,
    /// State machine.
    pub state: AlignmentState,
    /// Best hypothesis (kept while realigning, but then not usable).
    pub best: Option<Hypothesis>,
    /// Its id.
    pub best_id: Option<u64>,
    /// Whether the best may be used for outputs (state Tracking: it passed
    /// the gate of [`super::gate`]).
    pub usable: bool,
    /// Confidence in [0, 1]: decayed inlier ratio times dominance over rivals.
    pub confidence: f64,
    /// The best's support (decayed sum of inlier ratios).
    pub support: f64,
    /// The best's inlier ratio on the latest pair.
    pub inlier_ratio: f64,
    /// Live hypotheses.
    pub hypotheses: usize,
    /// Increments each time a different hypothesis becomes best.
    pub epoch: u64,
    /// Keyframes since the epoch changed.
    pub keyframes_since_change: u64,
    /// RANSAC iterations run on this keyframe (0 when none).
    pub ransac_iterations: usize,
    /// Why generation failed on this keyframe, if it was attempted and failed.
    pub generation_error: Option<String>,
    /// How the hypothesis that was best before this keyframe fared on its
    /// pair (diagnostics; `None` without a best or without tracks).
    #[serde(default)]
    pub best_pair: Option<PairVerdict>,
    /// Why the best is not usable yet (state `Confirming`), else `None`.
    #[serde(default)]
    pub confirm_reason: Option<ConfirmReason>,
    /// The best's 3-sigma uncertainty that the gate judged (`None` without
    /// a best or before its fit has one).
    #[serde(default)]
    pub sigma3: Option<Uncertainty3>,
    /// Distinct turns among the best's supporting pairs.
    #[serde(default)]
    pub distinct_turns: usize,
}

/// The recursive-RANSAC alignment tracker.
#[derive(Debug, Clone)]
pub struct Aligner {
    params: AlignParams,
    refine_params: RefineParams,
    k: Intrinsics,
    rng: ChaCha8Rng,
    window: VecDeque<PairObs>,
    hyps: Vec<TrackedHypothesis>,
    next_id: u64,
    best_id: Option<u64>,
    epoch: u64,
    keyframe: u64,
    epoch_keyframe: u64,
    /// Pairs at or before this index are not used to generate (the best
    /// stopped explaining the data there: a bump).
    break_index: u64,
    was_established: bool,
    unsupported_run: usize,
    /// The vision's `R_g` of the previous keyframe (a jump of its vertical
    /// means the camera moved on the robot).
    prev_r_g: Option<Matrix3<f64>>,
    status: AlignmentStatus,
    /// Recent keyframes' boundary evidence (keyframe index, data).
    boundaries: VecDeque<(u64, BoundaryInput)>,
    /// Id of the hypothesis restored from a saved state, if any.
    prior_id: Option<u64>,
    /// The window pairs' floor motions found without a hypothesis
    /// ([`super::joint`]), by pair index: the vertical they were found
    /// under, and one per handedness (upright, mirrored).
    joint_floors: BTreeMap<u64, (Matrix3<f64>, [Option<FloorMotion>; 2])>,
    /// The lag-1 sums of the residuals of the chained pairs of every usable
    /// alignment of the run, each product counted once (at the usable
    /// hypothesis of its keyframe): the correlation of consecutive pairs'
    /// errors is a property of the LiDAR's odometry and the scene, not of
    /// one hypothesis, so every hypothesis' normal equations are
    /// decorrelated with it ([`CueHistory::normal`]), a re-alignment's from
    /// its first pairs.
    chain_sums: ChainSums,
    /// The newest pair counter whose product is in `chain_sums`.
    chain_pooled_through: u64,
}

impl Aligner {
    /// A tracker for a camera with intrinsics `k`.
    pub fn new(params: AlignParams, k: Intrinsics) -> Self {
        let rng = ChaCha8Rng::seed_from_u64(params.seed);
        Self {
            params,
            refine_params: RefineParams::default(),
            k,
            rng,
            window: VecDeque::new(),
            hyps: Vec::new(),
            next_id: 1,
            best_id: None,
            epoch: 0,
            keyframe: 0,
            epoch_keyframe: 0,
            break_index: 0,
            was_established: false,
            unsupported_run: 0,
            prev_r_g: None,
            status: AlignmentStatus::default(),
            boundaries: VecDeque::new(),
            prior_id: None,
            joint_floors: BTreeMap::new(),
            chain_sums: ChainSums::default(),
            chain_pooled_through: 0,
        }
    }

    /// Changes the tuning while running (a config reload): the RANSAC
    /// budget, the thresholds, the hypothesis bound. The handedness mode is
    /// kept, since changing it invalidates every hypothesis (a restart); an
    /// over-full hypothesis set shrinks at the next keyframe.
    pub fn set_tuning(&mut self, p: AlignParams) {
        let handedness = self.params.handedness;
        self.params = AlignParams { handedness, ..p };
    }

    /// Sets the refinement parameters used when keyframes carry boundaries.
    pub fn set_refine_params(&mut self, p: RefineParams) {
        self.refine_params = p;
    }

    /// Restores a persisted alignment as a prior without its evidence (a
    /// state file from before evidence was saved): it starts with little
    /// support, so new keyframes must confirm it (or a new one wins), and its
    /// first refits rest on the new pairs alone.
    pub fn with_prior(self, h: Hypothesis) -> Self {
        self.with_prior_evidence(h, None)
    }

    /// Restores a persisted alignment as a prior with the evidence it had
    /// accumulated ([`HypothesisEvidence`]).
    ///
    /// The prior semantics are those of [`Self::with_prior`]: no support and
    /// no supporting pairs, so it is reported `Tracking` only after
    /// `min_supported_pairs` new pairs support it, and a prior the new pairs
    /// contradict (the camera moved while the robot was off) fails, expires
    /// and a newly generated hypothesis wins. The evidence only changes its
    /// refits: the new pairs' motion-cue equations are added to the restored
    /// ones instead of replacing them. The restored information is capped at
    /// `prior_evidence_pairs` pairs' worth (scaled down, not truncated), so
    /// that evidence from before an unknown time off cannot outweigh fresh
    /// data indefinitely. Evidence that does not describe `h` (see
    /// [`HypothesisEvidence::check_against`]) is dropped with a warning.
    pub fn with_prior_evidence(
        mut self,
        h: Hypothesis,
        evidence: Option<HypothesisEvidence>,
    ) -> Self {
        let id = self.next_id;
        self.next_id += 1;
        let (mut normal, r_g_count) = match evidence {
            Some(e) => match e.check_against(&h, &self.params) {
                Ok(()) => {
                    let mut n = e.normal;
                    if n.c == 0.0 && n.pairs > 0 {
                        // Saved before the residual was kept: assume the
                        // noise model held for it.
                        let ab = h.similarity_ab();
                        n.assume_unit_variance_factor(&nalgebra::Vector4::new(
                            ab.x, ab.y, h.o.x, h.o.y,
                        ));
                    }
                    (n, e.r_g_count.max(1))
                }
                Err(err) => {
                    tracing::warn!("alignment: restored evidence dropped: {err}");
                    (MotionCueNormal::default(), 1)
                }
            },
            None => (MotionCueNormal::default(), 1),
        };
        let cap = self.params.prior_evidence_pairs;
        if normal.pairs > cap {
            let f = cap as f64 / normal.pairs as f64;
            normal.scale(f);
            normal.pairs = cap;
        }
        tracing::info!(
            evidence_pairs = normal.pairs,
            r_g_count,
            "alignment: prior restored (evidence_pairs: motion-cue pairs its refits build on)"
        );
        self.prior_id = Some(id);
        let r_g = h.r_g;
        self.hyps.push(TrackedHypothesis {
            id,
            hypothesis: h,
            normal,
            support: 0.0,
            last_ratio: 0.0,
            failures: 0,
            supported_pairs: 0,
            born: 0,
            r_g_count,
            // The vertical's scatter and the turns must come from new
            // keyframes: the prior is confirmed like any hypothesis.
            r_g_sq: 0.0,
            vertical_sd: None,
            turns: Vec::new(),
            fit: FitRecord::default(),
            // The restored evidence was measured under (about) the prior's
            // vertical: it was saved with it.
            history: Some(CueHistory::new(normal, &r_g)),
        });
        self
    }

    /// The best guess of the mounting for what only needs a starting point
    /// (the KLT's floor prediction), never for outputs: the usable best, a
    /// best that explains the current keyframes while it is being confirmed,
    /// or a restored prior awaiting confirmation ([`Self::pending_prior`]).
    pub fn prediction(&self) -> Option<&Hypothesis> {
        match self.status.state {
            AlignmentState::Tracking | AlignmentState::Confirming => self.best(),
            _ => self.pending_prior(),
        }
    }

    /// The restored prior while it awaits confirmation and no new pair has
    /// contradicted it: not usable for outputs, but the best guess of the
    /// mounting for what only needs a starting point (the KLT's floor
    /// prediction), so that the pairs that are to confirm it are tracked
    /// as well as those of a confirmed alignment. `None` once it failed a
    /// pair, expired, lost to another hypothesis, once any alignment was
    /// established (confirmed), or without a prior.
    pub fn pending_prior(&self) -> Option<&Hypothesis> {
        let id = self.prior_id?;
        if self.was_established || self.best_id.is_some_and(|b| b != id) {
            return None;
        }
        self.hyps
            .iter()
            .find(|t| t.id == id && t.failures == 0)
            .map(|t| &t.hypothesis)
    }

    /// The parameters.
    pub fn params(&self) -> &AlignParams {
        &self.params
    }

    /// The best hypothesis, if any.
    pub fn best(&self) -> Option<&Hypothesis> {
        self.best_tracked().map(|t| &t.hypothesis)
    }

    /// The best hypothesis with its support record.
    pub fn best_tracked(&self) -> Option<&TrackedHypothesis> {
        self.best_id
            .and_then(|id| self.hyps.iter().find(|h| h.id == id))
    }

    /// All live hypotheses.
    pub fn hypotheses(&self) -> &[TrackedHypothesis] {
        &self.hyps
    }

    /// The status after the latest keyframe.
    pub fn status(&self) -> &AlignmentStatus {
        &self.status
    }

    /// Drops every hypothesis and the window: the next keyframes search anew
    /// (state Realigning if an alignment had been established).
    pub fn force_realign(&mut self) {
        self.hyps.clear();
        self.window.clear();
        self.break_index = self.keyframe;
        self.status.state = if self.was_established {
            AlignmentState::Realigning
        } else {
            AlignmentState::Searching
        };
        self.status.usable = false;
    }

    /// Processes one keyframe (the pair with the previous one).
    pub fn push(&mut self, input: KeyframeInput) -> AlignmentStatus {
        self.keyframe += 1;
        let mut generation_error = None;
        let mut iterations = 0;
        let pair = PairObs::new(
            self.keyframe,
            input.lidar_motion_from_prev,
            input.tracks,
            input.r_g,
            &self.k,
            &self.params,
        )
        .with_free_space(input.free_space);
        let has_data = !pair.tracks.is_empty();
        let decay = self.params.support_decay;

        // 1. Average the vision's R_g into each hypothesis whose vertical
        //    agrees (the camera is rigid on the robot, so R_g is constant until
        //    a bump; a running geodesic mean beats any single frame's estimate).
        let cap = self.params.r_g_average_window.max(1) as u32;
        let rho = self.chain_sums.correlation();
        for t in &mut self.hyps {
            let angle = vertical_angle(&t.hypothesis.r_g, &input.r_g);
            // The hypothesis' own vertical is a running mean: after the
            // vertical's source changes (the floor's normals, then vanishing
            // points again) it still differs from the one measured now,
            // and that difference is error the gate must count until the
            // mean has caught up, whatever the new source's precision. A
            // hypothesis the measured vertical contradicts (beyond the adopt
            // angle: born from pairs of before the vision declared a knock,
            // or the stale mount) keeps its vertical but carries the whole
            // disagreement: its own earlier precision no longer describes it
            // (docs/design.md §6.8).
            t.vertical_sd = input.vertical_sd.map(|sd| sd.hypot(angle));
            if angle >= self.params.r_g_adopt_angle {
                continue;
            }
            if t.hypothesis.r_g == input.r_g {
                continue;
            }
            t.r_g_sq += angle.powi(2);
            let target =
                if (t.hypothesis.r_g.determinant() > 0.0) == (input.r_g.determinant() > 0.0) {
                    let rel = nalgebra::Rotation3::from_matrix_unchecked(
                        t.hypothesis.r_g.transpose() * input.r_g,
                    );
                    let step = nalgebra::Rotation3::new(
                        rel.scaled_axis() / f64::from(t.r_g_count.min(cap) + 1),
                    );
                    t.hypothesis.r_g * step.matrix()
                } else {
                    input.r_g
                };
            let (h, alpha) = t.hypothesis.with_r_g(target);
            t.hypothesis = h;
            t.normal.rotate_heading(alpha);
            // Its pairs re-expressed under the new vertical. The hypothesis
            // is refitted to them with the next pair that supports it:
            // refitted here, before the pair is judged, a young hypothesis'
            // few pairs swung it by degrees (`fusion/tests/align_tracking.rs`,
            // the bump of seed 912: 0.6 to 2.8 deg, where its next pair,
            // judged first, brings it to 0.15 deg).
            if let Some(hist) = &mut t.history {
                hist.rotate_heading(alpha);
                t.normal = hist.normal(&t.hypothesis.r_g, rho);
            }
            t.r_g_count = t.r_g_count.saturating_add(1);
        }

        // 2. Evaluate and update every hypothesis on the new pair.
        let mut any_supported = false;
        let mut best_pair = None;
        if has_data {
            for t in &mut self.hyps {
                // A hypothesis that failed its last pair gets no tilt
                // allowance until a pair supports it plainly again: after a
                // bump the stale alignment fails the pair that straddles the
                // knock, and the allowance must not keep it alive on later
                // pairs (it would absorb part of its wrong vertical).
                let a = if t.failures == 0 {
                    assess_tracking(&t.hypothesis, &pair, &self.k, &self.params)
                } else {
                    assess(&t.hypothesis, &pair, &self.k, &self.params)
                };
                if Some(t.id) == self.best_id {
                    best_pair = Some(a.verdict);
                    let v = &a.verdict;
                    tracing::debug!(
                        keyframe = self.keyframe,
                        id = t.id,
                        supported = a.supported,
                        floor_ok = v.floor_ok,
                        floor = format!("{}/{}", v.floor_inliers, v.floor_usable),
                        turn_diff_deg = v.floor_turn_diff.to_degrees(),
                        w_error = v.floor_w_error,
                        epipolar = v.epipolar_ratio,
                        rotation_deg = v.rotation.to_degrees(),
                        "alignment: the best on this pair"
                    );
                }
                t.last_ratio = a.epipolar.ratio();
                if a.no_floor {
                    // The camera sees no floor under it: no evidence either
                    // way. Where it is the best's, the pair does not count
                    // towards losing the alignment nor asks for a new one.
                    if Some(t.id) == self.best_id {
                        any_supported = true;
                    }
                    continue;
                }
                t.support *= decay;
                if a.supported {
                    if let Some(f) = &a.floor {
                        t.add_cue(&pair, f, &self.k, &self.params, rho);
                        if t.normal.pairs >= 2 {
                            if let Some(h) = solve_normal(&t.hypothesis, &t.normal, &self.params) {
                                t.hypothesis = h;
                            }
                        }
                    }
                    t.support += t.last_ratio;
                    t.failures = 0;
                    t.supported_pairs += 1;
                    t.note_turn(&pair, &self.params);
                    any_supported = true;
                } else {
                    t.failures += 1;
                }
                t.fit.note(a.supported, &a.verdict, &self.params);
            }
        }

        // A best that stops explaining the data marks a break: older pairs
        // are not mixed with newer ones when generating. The failing pair
        // itself is left out too: after a bump it is the one whose two images
        // straddle the knock, which no rigid mount explains.
        if let Some(best) = self.best_tracked() {
            if best.failures == 1 && has_data {
                self.break_index = self.break_index.max(pair.index);
            }
        }

        // The vision's vertical jumped (its accumulator declared a change of
        // the mount): the camera moved on the robot. Unless a loss of support
        // already marked that break (the vision needs a few frames to declare
        // a change), pairs before the jump are not mixed with later ones:
        // without an established alignment nothing else would separate them.
        let r_g_jump = self.prev_r_g.is_some_and(|prev| {
            let (a, b) = (prev.row(2), input.r_g.row(2));
            let c = (a.dot(&b) / (a.norm() * b.norm()).max(1e-12)).clamp(-1.0, 1.0);
            c.acos() > self.params.r_g_adopt_angle
        });
        self.prev_r_g = Some(input.r_g);
        if r_g_jump {
            let recent = self.params.generation_lookback.max(1) as u64;
            if self.break_index + recent < pair.index {
                tracing::info!(
                    keyframe = self.keyframe,
                    "alignment: the camera's vertical changed; older pairs set aside"
                );
                self.break_index = pair.index - 1;
            }
        }

        // 3. Generate when nothing explains the pair (or nothing is established).
        // A best the measured vertical contradicts is not established
        // either: it may be supported by the pairs (the tilt allowance and a
        // refit of (d, phi, o) let a vertical a few degrees off explain planar
        // motion) but it can never become usable, so hypotheses are generated
        // from the pairs under the vertical measured now.
        let best_ok = self.best_tracked().is_some_and(|b| {
            b.failures == 0
                && !b.fit.suspect
                && b.support >= self.params.min_tracking_support
                && vertical_angle(&b.hypothesis.r_g, &input.r_g) < self.params.r_g_adopt_angle
        });
        if has_data && (!any_supported || !best_ok) {
            match self.try_generate(&pair, input.vertical_sd) {
                Ok(Some((t, its))) => {
                    iterations = its;
                    self.hyps.push(t);
                    // A hypothesis generated here explains this pair.
                    any_supported = true;
                }
                minimal => {
                    // No two pairs made a minimal sample: all the pairs
                    // since the break, jointly.
                    let minimal_error = match minimal {
                        Err((e, its)) => {
                            iterations = its;
                            Some(e.to_string())
                        }
                        _ => None,
                    };
                    match self.try_generate_joint(&pair, input.vertical_sd) {
                        Ok(found) => {
                            tracing::info!(
                                keyframe = self.keyframe,
                                hypotheses = found.len(),
                                "alignment: hypothesis from all the pairs since the break"
                            );
                            self.hyps.extend(found);
                            any_supported = true;
                        }
                        Err(e) => {
                            let e = match minimal_error {
                                Some(m) => format!("{m}; {e}"),
                                None => e.to_string(),
                            };
                            tracing::debug!(keyframe = self.keyframe, error = %e, "alignment: no hypothesis generated");
                            generation_error = Some(e);
                        }
                    }
                }
            }
        }

        if has_data {
            self.window.push_back(pair);
            while self.window.len() > self.params.window.max(2) {
                self.window.pop_front();
            }
        }

        // 4. Merge duplicates, expire stale, bound the set.
        self.merge_duplicates();
        let expire = self.params.expire_after;
        self.hyps.retain(|t| t.failures <= expire);
        self.hyps.sort_by(|a, b| {
            b.support
                .partial_cmp(&a.support)
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        if self.hyps.len() > self.params.max_hypotheses.max(1) {
            let keep = self.best_id;
            let max = self.params.max_hypotheses.max(1);
            let mut kept = 0;
            self.hyps.retain(|t| {
                kept += 1;
                kept <= max || Some(t.id) == keep
            });
        }

        // 5. Refine the best against ground-wall boundaries when given.
        if let Some(b) = input.boundary {
            if !b.lidar_points.is_empty() && !b.segments.is_empty() {
                self.boundaries.push_back((self.keyframe, b));
            }
        }
        let brk = self.break_index;
        self.boundaries.retain(|(i, _)| *i > brk);
        while self.boundaries.len() > self.refine_params.keyframes.max(1) {
            self.boundaries.pop_front();
        }
        if let Some(id) = self.best_id {
            if !self.boundaries.is_empty() {
                self.refine_best(id);
            }
        }

        // 6. Select the best, update the epoch and the state.
        self.select_best();
        if any_supported {
            self.unsupported_run = 0;
        } else if has_data {
            self.unsupported_run += 1;
        }
        self.status = self.make_status(iterations, generation_error);
        self.status.best_pair = best_pair;
        self.status.clone()
    }

    /// Generates a hypothesis from two pairs after the break: the later pair
    /// `b` is this keyframe's, or, when it turns too little for the motion
    /// cue (eq. 3-5 need `R != I`), the latest window pair that turns enough,
    /// so a keyframe without rotation still spends its RANSAC budget on the
    /// freshest usable pairs while an alignment is sought (after a bump every
    /// keyframe counts). `R_g` is always this keyframe's: the vision's latest
    /// estimate of the vertical.
    fn try_generate(
        &mut self,
        pair: &PairObs,
        input_vertical_sd: Option<f64>,
    ) -> Result<Option<(TrackedHypothesis, usize)>, (GenerateError, usize)> {
        let min_rot = self.params.min_pair_rotation;
        let brk = self.break_index;
        let mut pool: Vec<&PairObs> = self.window.iter().filter(|p| p.index > brk).collect();
        pool.push(pair);
        let turning = |p: &&PairObs| p.rotation() >= min_rot;
        let degenerate = || {
            (
                GenerateError::Degenerate(super::motion_cue::MotionCueError::Degenerate {
                    rotation: pair.rotation(),
                    min: min_rot,
                }),
                0,
            )
        };
        let Some(b_at) = pool.iter().rposition(turning) else {
            return Err(degenerate());
        };
        if b_at + 1 != pool.len() && !pool[..b_at].iter().any(turning) {
            return Err(degenerate());
        }
        let b = pool[b_at];
        let mut candidates: Vec<usize> = (0..b_at)
            .rev()
            .filter(|&i| turning(&pool[i]))
            .take(self.params.generation_lookback.max(1))
            .collect();
        // Best-conditioned partner first (centres of rotation far apart).
        let snr: Vec<f64> = candidates
            .iter()
            .map(|&i| super::ransac::cue_snr(pool[i], b, &self.params))
            .collect();
        let mut order: Vec<usize> = (0..candidates.len()).collect();
        order.sort_by(|&x, &y| {
            snr[y]
                .partial_cmp(&snr[x])
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        candidates = order.into_iter().map(|o| candidates[o]).collect();
        let decay = self.params.support_decay;
        let age = |p: &PairObs| (pair.index - p.index) as i32;
        let mut last_err = None;
        for i in candidates {
            let partner = pool[i];
            let g = match generate(partner, b, &pair.r_g, &self.k, &self.params, &mut self.rng) {
                Ok(g) => g,
                Err(e) => {
                    last_err = Some((e, self.params.ransac_iterations));
                    continue;
                }
            };
            let its = g.iterations;
            if !(g.assess_a.supported && g.assess_b.supported) {
                last_err = Some((GenerateError::NoHypothesis(its), its));
                continue;
            }
            let mut normal = g.normal;
            let mut h = g.hypothesis;
            // The minimal pairs' evidence is its base; the other pairs are
            // kept to follow the vertical.
            let mut history = CueHistory::new(g.normal, &h.r_g);
            let mut support = g.assess_a.epipolar.ratio() * decay
                + g.assess_b.epipolar.ratio() * decay.powi(age(b));
            let mut supported = 2;
            let mut turns = TrackedHypothesis {
                id: 0,
                hypothesis: h.clone(),
                normal: MotionCueNormal::default(),
                support: 0.0,
                last_ratio: 0.0,
                failures: 0,
                supported_pairs: 0,
                born: 0,
                r_g_count: 1,
                r_g_sq: 0.0,
                vertical_sd: input_vertical_sd,
                turns: Vec::new(),
                fit: FitRecord::default(),
                history: None,
            };
            turns.note_turn(partner, &self.params);
            turns.note_turn(b, &self.params);
            // Gather support from the other pairs after the break.
            for (j, p) in pool.iter().enumerate() {
                if j == i || j == b_at {
                    continue;
                }
                let a = assess(&h, p, &self.k, &self.params);
                if a.supported {
                    turns.note_turn(p, &self.params);
                    if let Some(f) = &a.floor {
                        add_to_normal(&mut normal, &h, p, f, &self.params);
                        let cue = stored_cue(&h, p, f, &self.k, &self.params, 0.0);
                        history.push(cue, &h.r_g);
                    }
                    support += a.epipolar.ratio() * decay.powi(age(p));
                    supported += 1;
                }
            }
            if let Some(h2) = solve_normal(&h, &normal, &self.params) {
                h = h2;
            }
            let id = self.next_id;
            self.next_id += 1;
            return Ok(Some((
                TrackedHypothesis {
                    id,
                    hypothesis: h,
                    normal,
                    support,
                    last_ratio: g.assess_b.epipolar.ratio(),
                    failures: 0,
                    supported_pairs: supported,
                    born: pair.index,
                    r_g_count: 1,
                    r_g_sq: 0.0,
                    vertical_sd: input_vertical_sd,
                    turns: turns.turns,
                    fit: FitRecord::default(),
                    history: Some(history),
                },
                its,
            )));
        }
        match last_err {
            Some(e) => Err(e),
            None => Ok(None),
        }
    }

    /// Generates from all the pairs after the break at once
    /// ([`super::joint`]): one hypothesis per handedness the pairs bound
    /// and support (both, where both do: the gate then waits for the pairs
    /// to tell them apart).
    fn try_generate_joint(
        &mut self,
        pair: &PairObs,
        input_vertical_sd: Option<f64>,
    ) -> Result<Vec<TrackedHypothesis>, JointError> {
        let brk = self.break_index;
        let r_g = pair.r_g;
        let mut pool: Vec<&PairObs> = self.window.iter().filter(|p| p.index > brk).collect();
        pool.push(pair);
        self.joint_floors
            .retain(|i, _| pool.iter().any(|p| p.index == *i));
        for p in &pool {
            let fresh = self
                .joint_floors
                .get(&p.index)
                .is_some_and(|(rg, _)| vertical_angle(rg, &r_g) < JOINT_REFIT_ANGLE);
            if fresh {
                continue;
            }
            let mut floors = [None, None];
            for &m in self.params.handedness.candidates() {
                let theta = super::extrinsic::unmirror_se2(&p.motion, m).theta;
                floors[usize::from(m)] =
                    floor_motion_from_turn(p, &r_g, theta, &self.k, &self.params, &mut self.rng);
            }
            self.joint_floors.insert(p.index, (r_g, floors));
        }
        let decay = self.params.support_decay;
        let rho = self.chain_sums.correlation();
        let mut found = Vec::new();
        let mut last_err = None;
        for &m in self.params.handedness.candidates() {
            let floors: Vec<Option<FloorMotion>> = pool
                .iter()
                .map(|p| {
                    self.joint_floors
                        .get(&p.index)
                        .and_then(|(_, f)| f[usize::from(m)])
                })
                .collect();
            let (h, normal, used) =
                match generate_joint(&pool, &floors, &r_g, m, &self.k, &self.params) {
                    Ok(g) => g,
                    Err(e) => {
                        last_err = Some(e);
                        continue;
                    }
                };
            let h = solve_normal(&h, &normal, &self.params).unwrap_or(h);
            let mut t = TrackedHypothesis {
                id: self.next_id,
                hypothesis: h.clone(),
                normal,
                support: 0.0,
                last_ratio: 0.0,
                failures: 0,
                supported_pairs: used.len() as u64,
                born: pair.index,
                r_g_count: 1,
                r_g_sq: 0.0,
                vertical_sd: input_vertical_sd,
                turns: Vec::new(),
                fit: FitRecord::default(),
                history: None,
            };
            // Its pairs are kept one by one (not folded into a base) so
            // that they follow its vertical and consecutive ones are
            // decorrelated, as a RANSAC hypothesis' pool pairs are.
            let mut history = CueHistory::new(MotionCueNormal::default(), &h.r_g);
            let mut kept = 0;
            for &i in &used {
                let a = assess(&h, pool[i], &self.k, &self.params);
                let age = (pair.index - pool[i].index) as i32;
                t.support += a.epipolar.ratio() * decay.powi(age);
                t.note_turn(pool[i], &self.params);
                if pool[i].index == pair.index {
                    t.last_ratio = a.epipolar.ratio();
                }
                if let Some(f) = &a.floor {
                    let cue = stored_cue(&h, pool[i], f, &self.k, &self.params, 0.0);
                    history.push(cue, &h.r_g);
                    kept += 1;
                }
            }
            // The evidence as found when its pairs' floors no longer pass
            // under the solved hypothesis (never expected: it was fitted
            // to them).
            if kept == normal.pairs {
                t.normal = history.normal(&h.r_g, rho);
                t.history = Some(history);
            } else {
                t.history = Some(CueHistory::new(normal, &h.r_g));
            }
            self.next_id += 1;
            found.push(t);
        }
        match (found.is_empty(), last_err) {
            (true, Some(e)) => Err(e),
            (true, None) => Err(JointError::TooFewPairs {
                floors: 0,
                turning: 0,
            }),
            (false, _) => Ok(found),
        }
    }

    fn merge_duplicates(&mut self) {
        let p = &self.params;
        let p_sep = p.distinct_turn_separation;
        let mut i = 0;
        while i < self.hyps.len() {
            let mut j = i + 1;
            while j < self.hyps.len() {
                let (a, b) = (&self.hyps[i], &self.hyps[j]);
                let (ang, dist, dh) = hypothesis_distance(&a.hypothesis, &b.hypothesis);
                let dup = a.hypothesis.mirrored == b.hypothesis.mirrored
                    && ang < p.merge_angle
                    && dist < p.merge_distance
                    && dh < p.merge_height_ratio;
                if dup {
                    // Keep the best's identity, else the stronger one.
                    let keep_j = Some(b.id) == self.best_id
                        || (Some(a.id) != self.best_id && b.support > a.support);
                    let (keep, drop) = if keep_j { (j, i) } else { (i, j) };
                    let dropped = self.hyps[drop].clone();
                    let k = &mut self.hyps[keep];
                    k.support = k.support.max(dropped.support);
                    k.failures = k.failures.min(dropped.failures);
                    // Either one suspect keeps the merged one suspect:
                    // neither is known to fit the pairs since the failure
                    // as closely as before.
                    k.fit.suspect |= dropped.fit.suspect;
                    if dropped.normal.pairs > k.normal.pairs {
                        k.normal = dropped.normal;
                        k.history = dropped.history;
                    }
                    for p in &dropped.turns {
                        let sep = p_sep;
                        if k.turns.len() < MAX_TURNS
                            && k.turns
                                .iter()
                                .all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) > sep)
                        {
                            k.turns.push(*p);
                        }
                    }
                    self.hyps.remove(drop);
                    if drop == i {
                        j = i + 1;
                        continue;
                    }
                } else {
                    j += 1;
                }
            }
            i += 1;
        }
    }

    fn refine_best(&mut self, id: u64) {
        let k = self.k;
        let Some(t) = self.hyps.iter_mut().find(|t| t.id == id) else {
            return;
        };
        if t.failures > 0 {
            return;
        }
        // Only evidence gathered since this hypothesis was generated.
        let obs: Vec<BoundaryObservation<'_>> = self
            .boundaries
            .iter()
            .filter(|(i, _)| *i >= t.born)
            .map(|(_, b)| BoundaryObservation {
                lidar_points: &b.lidar_points,
                segments: &b.segments,
            })
            .collect();
        if obs.is_empty() {
            return;
        }
        let prior = (t.normal.pairs >= 2).then_some(&t.normal);
        if let Ok(r) = refine(&t.hypothesis, &k, &obs, &[], prior, &self.refine_params) {
            if r.boundary_inliers >= self.refine_params.min_boundary_inliers {
                let (h, alpha) = t.hypothesis.with_r_g(r.hypothesis.r_g);
                // Keep the accumulated information in the refined heading.
                t.normal.rotate_heading(alpha);
                t.hypothesis = Hypothesis {
                    d: r.hypothesis.d,
                    phi: r.hypothesis.phi,
                    o: r.hypothesis.o,
                    ..h
                };
            }
        }
    }

    fn select_best(&mut self) {
        let p = &self.params;
        let cand = self
            .hyps
            .iter()
            .filter(|t| t.failures == 0)
            .max_by(|a, b| {
                a.support
                    .partial_cmp(&b.support)
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .map(|t| (t.id, t.support));
        let current = self.best_tracked().map(|t| (t.id, t.support, t.failures));
        let new_best = match (current, cand) {
            (None, Some((id, _))) => Some(id),
            (None, None) => None,
            (Some((cid, cs, cf)), Some((id, s))) if id != cid => {
                let lost = cf >= p.lost_support_after;
                if (lost && s > cs) || s > cs * p.switch_margin {
                    Some(id)
                } else {
                    Some(cid)
                }
            }
            (Some((cid, _, _)), _) => Some(cid),
        };
        if new_best != self.best_id {
            if new_best.is_some() {
                self.epoch += 1;
                self.epoch_keyframe = self.keyframe;
                tracing::info!(
                    keyframe = self.keyframe,
                    epoch = self.epoch,
                    id = new_best,
                    previous = self.best_id,
                    "alignment: new best hypothesis"
                );
            }
            self.best_id = new_best;
        }
    }

    fn make_status(
        &mut self,
        iterations: usize,
        generation_error: Option<String>,
    ) -> AlignmentStatus {
        let p = &self.params;
        let best = self.best_tracked().cloned();
        let total: f64 = self.hyps.iter().map(|t| t.support).sum();
        let verdict = best.as_ref().map(|b| self.judge(b));
        let state = match (&best, &verdict) {
            (Some(b), Some(_)) if b.fit.suspect && self.was_established && b.failures == 0 => {
                // The alignment that was usable fits less closely since a
                // failed pair: a knock is suspected.
                AlignmentState::Realigning
            }
            (Some(b), Some(v))
                if b.failures == 0
                    && b.support >= p.min_tracking_support
                    && b.supported_pairs >= p.min_supported_pairs =>
            {
                if v.reason.is_none() && !b.fit.suspect {
                    self.was_established = true;
                    AlignmentState::Tracking
                } else {
                    AlignmentState::Confirming
                }
            }
            _ if self.was_established => {
                if self.unsupported_run >= p.lost_after {
                    AlignmentState::Lost
                } else {
                    AlignmentState::Realigning
                }
            }
            _ => AlignmentState::Searching,
        };
        let (confidence, support, ratio) = match &best {
            Some(b) => {
                let dominance = if total > 0.0 { b.support / total } else { 0.0 };
                let mean_ratio = (b.support * (1.0 - p.support_decay)).clamp(0.0, 1.0);
                (dominance * mean_ratio, b.support, b.last_ratio)
            }
            None => (0.0, 0.0, 0.0),
        };
        if state == AlignmentState::Tracking {
            if let Some((b, h)) = best.as_ref().and_then(|b| Some((b, b.history.as_ref()?))) {
                let x0 = b.hypothesis.normal_x();
                let new = h.chain_sums(&b.hypothesis.r_g, &x0, self.chain_pooled_through);
                self.chain_sums.merge(&new);
                self.chain_pooled_through = self.chain_pooled_through.max(h.last_index());
                tracing::debug!(
                    keyframe = self.keyframe,
                    count = self.chain_sums.count,
                    along = self.chain_sums.s01[0] / self.chain_sums.s00[0],
                    across = self.chain_sums.s01[1] / self.chain_sums.s00[1],
                    rho = ?self.chain_sums.correlation(),
                    "alignment: chained pairs' correlation"
                );
            }
        }
        AlignmentStatus {
            keyframe: self.keyframe,
            state,
            usable: state == AlignmentState::Tracking,
            best: best.as_ref().map(|b| b.hypothesis.clone()),
            best_id: best.as_ref().map(|b| b.id),
            confidence,
            support,
            inlier_ratio: ratio,
            hypotheses: self.hyps.len(),
            epoch: self.epoch,
            keyframes_since_change: self.keyframe - self.epoch_keyframe,
            ransac_iterations: iterations,
            generation_error,
            best_pair: None,
            confirm_reason: if state == AlignmentState::Confirming {
                let suspect = best.as_ref().is_some_and(|b| b.fit.suspect);
                verdict
                    .and_then(|v| v.reason)
                    .or(suspect.then_some(ConfirmReason::FitChanged))
            } else {
                None
            },
            sigma3: verdict.and_then(|v| v.sigma3),
            distinct_turns: best.as_ref().map_or(0, |b| b.turns.len()),
        }
    }

    /// The usability gate on one hypothesis ([`super::gate`]).
    fn judge(&self, t: &TrackedHypothesis) -> gate::Verdict {
        let p = &self.params;
        // Before the vertical has a spread (three measurements), its
        // uncertainty is unbounded.
        let vertical = t.vertical_sd(p).unwrap_or(f64::INFINITY);
        let evidence = vertical.hypot(t.evidence_vertical_offset());
        let sigma3 = gate::uncertainty(&t.hypothesis, &t.normal, vertical, evidence, p);
        let undecided = self.params.handedness == super::params::HandednessMode::Auto
            && self.hyps.iter().any(|r| {
                r.id != t.id
                    && r.hypothesis.mirrored != t.hypothesis.mirrored
                    && r.failures == 0
                    && r.support * p.handedness_margin > t.support
            });
        // Hysteresis: the hypothesis usable at the last keyframe stays so
        // while its 3 sigma is within `usable_hysteresis` times the
        // tolerances (a pair that adds residual raises the variance factor
        // by a few percent; flapping between Tracking and Confirming would
        // switch the outputs on and off for nothing). The other conditions
        // hold as they are.
        let held = self.status.usable && self.status.best_id == Some(t.id);
        let widened;
        let p = if held {
            let f = p.usable_hysteresis.max(1.0);
            widened = AlignParams {
                usable_rotation_3sigma: p.usable_rotation_3sigma * f,
                usable_position_3sigma: p.usable_position_3sigma * f,
                usable_height_3sigma: p.usable_height_3sigma * f,
                ..p.clone()
            };
            &widened
        } else {
            p
        };
        gate::judge(
            sigma3,
            gate::Evidence {
                distinct_turns: t.turns.len(),
                handedness_undecided: undecided,
            },
            p,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::align::ransac::PairVerdict;

    /// A supporting pair whose floor motion is `w` (relative) and whose turn
    /// is `turn_deg` off the prediction.
    fn pair(w: f64, turn_deg: f64) -> PairVerdict {
        PairVerdict {
            floor_ok: true,
            floor_w_error: w,
            floor_turn_diff: turn_deg.to_radians(),
            ..PairVerdict::default()
        }
    }

    /// A record established on pairs 1 % and 0.02 deg off.
    fn established(p: &AlignParams) -> FitRecord {
        let mut f = FitRecord::default();
        for _ in 0..10 {
            f.note(true, &pair(0.01, 0.02), p);
        }
        assert!(!f.suspect);
        f
    }

    #[test]
    fn a_failure_needs_clean_pairs_to_be_forgiven() {
        let p = AlignParams::default();
        let mut f = established(&p);
        f.note(false, &PairVerdict::default(), &p);
        assert!(f.suspect);
        // The pairs after a knock: supported, but 9 % and 0.35 deg off.
        f.note(true, &pair(0.09, 0.02), &p);
        f.note(true, &pair(0.012, 0.35), &p);
        assert!(f.suspect, "loose pairs do not clear it");
        f.note(true, &pair(0.012, 0.03), &p);
        assert!(f.suspect, "one clean pair is not enough");
        f.note(true, &pair(0.008, 0.01), &p);
        assert!(!f.suspect, "two clean pairs in a row clear it");
        // The loose pairs while suspect did not widen what counts as clean.
        assert!(f.w_error < 0.015 && f.turn_error < 0.03f64.to_radians());
    }

    #[test]
    fn a_run_of_loose_pairs_makes_it_suspect_without_a_failure() {
        let p = AlignParams::default();
        let mut f = established(&p);
        for i in 0..p.dirty_run_suspect {
            assert!(!f.suspect, "after {i} loose pairs");
            f.note(true, &pair(0.07, 0.02), &p);
        }
        assert!(f.suspect);
    }

    #[test]
    fn clean_is_relative_to_the_hypothesis_own_pairs() {
        let p = AlignParams::default();
        // A noisy but right hypothesis (a rocking robot): pairs 4 % off.
        let mut f = FitRecord::default();
        for _ in 0..10 {
            f.note(true, &pair(0.04, 0.08), &p);
        }
        f.note(false, &PairVerdict::default(), &p);
        f.note(true, &pair(0.09, 0.1), &p);
        f.note(true, &pair(0.05, 0.15), &p);
        assert!(!f.suspect, "as close as its own pairs: {f:?}");
        // A young hypothesis' failure is not suspicion.
        let mut young = FitRecord::default();
        young.note(true, &pair(0.01, 0.01), &p);
        young.note(false, &PairVerdict::default(), &p);
        assert!(!young.suspect);
        // A tilt at the allowance's bound is not a clean fit.
        let mut g = established(&p);
        g.note(false, &PairVerdict::default(), &p);
        for _ in 0..2 {
            let mut v = pair(0.01, 0.01);
            v.tilt = [p.epipolar_max_tilt, 0.0, 0.0];
            g.note(true, &v, &p);
        }
        assert!(g.suspect);
    }
}
