//! Hypothesis generation: RANSAC over KLT tracks with the paper's budget
//! (25 iterations), minimal samples from motion cues (eq. 3-5, eq. 2),
//! evaluation by the epipolar constraint (eq. 6-7), then a local refit on the
//! floor tracks of the sampled pairs.

use super::epipolar::{evaluate, evaluate_with_tilt, EpipolarResult, NormalisedTracks};
use super::extrinsic::{rot2, Hypothesis};
use super::motion_cue::{
    bottom_weight, fit_floor_motion_adaptive, fit_rigid2, q_weight, transfer_error, FloorMotion,
    PairCue,
};
use super::params::AlignParams;
use super::similarity::{MotionCueNormal, Similarity2};
use super::topdown::TopDown;
use super::Track;
use crate::camera::Intrinsics;
use crate::geometry::{wrap_angle, Se2};
use nalgebra::{Matrix3, Point2, Vector2, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::sync::Arc;

use super::free_space::RangeProfile;

/// One keyframe pair as the alignment sees it.
#[derive(Debug, Clone)]
pub struct PairObs {
    /// Keyframe counter of the later keyframe.
    pub index: u64,
    /// LiDAR motion `x_j = R^l x_i + t^l`, as the LiDAR reports it.
    pub motion: Se2,
    /// KLT tracks (pixel in `i`, pixel in `j`).
    pub tracks: Vec<Track>,
    /// The same in normalised camera coordinates.
    pub norm: NormalisedTracks,
    /// Sampling weights (towards the bottom of the image).
    pub weights: Vec<f64>,
    /// `R_g` reported with the later keyframe.
    pub r_g: Matrix3<f64>,
    /// The earlier keyframe's LiDAR ranges: what of the floor it saw
    /// ([`super::free_space`]); `None` without a scan.
    pub free_space: Option<Arc<RangeProfile>>,
}

impl PairObs {
    /// Prepares a pair.
    pub fn new(
        index: u64,
        motion: Se2,
        tracks: Vec<Track>,
        r_g: Matrix3<f64>,
        k: &Intrinsics,
        params: &AlignParams,
    ) -> Self {
        let norm = NormalisedTracks::new(k, &tracks);
        let h = k.height as f64;
        let weights = tracks
            .iter()
            .map(|t| bottom_weight(&t.0, h, params.bottom_weight_power))
            .collect();
        Self {
            index,
            motion,
            tracks,
            norm,
            weights,
            r_g,
            free_space: None,
        }
    }

    /// The pair with the earlier keyframe's LiDAR ranges.
    pub fn with_free_space(mut self, free_space: Option<Arc<RangeProfile>>) -> Self {
        self.free_space = free_space;
        self
    }

    /// Absolute rotation of the pair (rad).
    pub fn rotation(&self) -> f64 {
        self.motion.theta.abs()
    }

    /// Of `tracks` (this pair's, possibly with the later ends turned), those
    /// that may be on the floor under `h` in the view `td`: whose floor
    /// point in the earlier keyframe lies inside the free space its LiDAR
    /// saw. All of them without a scan; a track above the horizon is left
    /// to the floor fit, which drops it.
    pub fn floor_candidates<'a>(
        &self,
        h: &Hypothesis,
        td: &TopDown,
        tracks: &'a [Track],
    ) -> Cow<'a, [Track]> {
        let Some(fs) = &self.free_space else {
            return Cow::Borrowed(tracks);
        };
        // `floor_to_world` and the mirror, with the rotation computed once.
        let r = rot2(h.phi) * h.d;
        let flip = if h.mirrored { -1.0 } else { 1.0 };
        Cow::Owned(
            tracks
                .iter()
                .filter(|t| {
                    td.to_q(&t.0).is_none_or(|q| {
                        let x = r * q + h.o;
                        fs.admits(&Point2::new(x.x, flip * x.y))
                    })
                })
                .copied()
                .collect(),
        )
    }
}

/// How well a hypothesis explains a pair.
#[derive(Debug, Clone)]
pub struct Assessment {
    /// Epipolar inliers (eq. 6-7).
    pub epipolar: EpipolarResult,
    /// The floor's above-view motion gated around the hypothesis' prediction.
    pub floor: Option<FloorMotion>,
    /// Both tests passed.
    pub supported: bool,
    /// The pair shows too little floor to test the hypothesis' floor motion
    /// (fewer than `min_floor_inliers` tracks may be on the floor under
    /// it: the camera sees only wall), and its tracks pass the epipolar
    /// test: it neither supports nor contradicts it.
    pub no_floor: bool,
    /// The numbers the decision was made on.
    pub verdict: PairVerdict,
}

/// Why a hypothesis was or was not supported by a pair (diagnostics: the
/// numbers [`assess`] decided on).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PairVerdict {
    /// Keyframe counter of the pair's later keyframe.
    pub index: u64,
    /// |rotation| of the pair's LiDAR motion (rad).
    pub rotation: f64,
    /// Length of the pair's LiDAR translation (m).
    pub translation: f64,
    /// The pair's LiDAR motion `(x, y, theta)` as given (m, m, rad).
    pub motion: [f64; 3],
    /// KLT tracks of the pair.
    pub tracks: usize,
    /// Tracks with both ends below the horizon under the hypothesis.
    pub floor_usable: usize,
    /// Floor inliers of the floor-motion fit (0 without a fit).
    pub floor_inliers: usize,
    /// The floor's turn minus the LiDAR's under the hypothesis (rad).
    pub floor_turn_diff: f64,
    /// |w_floor - w_predicted| / max(|w_predicted|, 0.02).
    pub floor_w_error: f64,
    /// |w_predicted| (above-view units).
    pub predicted_w: f64,
    /// The floor test passed.
    pub floor_ok: bool,
    /// Epipolar inlier ratio (eq. 6-7).
    pub epipolar_ratio: f64,
    /// The floor was fitted again from the prediction at the final gate
    /// (the loose-gate fit failed the floor test).
    pub floor_retried: bool,
    /// The loose-gate fit: inliers, turn difference (rad), relative `w` error.
    pub loose_floor: (usize, f64, f64),
    /// The later camera's tilt estimated from the tracks (rotation vector,
    /// rad, in the later camera's frame; zero when none was allowed or
    /// found; `evaluate_with_tilt`).
    #[serde(default)]
    pub tilt: [f64; 3],
}

/// The floor must turn like the LiDAR (within this, rad) for support.
pub(crate) const MAX_FLOOR_TURN_DIFF: f64 = 0.035;

/// A loose-gate floor fit whose turn differs from the LiDAR's by more than
/// this (rad; five times the LiDAR's noise per pair) was pulled by tracks
/// off the floor: [`assess`] refits from the prediction at the final gate.
const PULLED_TURN_DIFF: f64 = 0.25 * std::f64::consts::PI / 180.0;

/// Evaluates a hypothesis on a pair: epipolar inliers and floor consistency.
///
/// The floor tracks' own motion (the camera's turn about the vertical and the
/// above-view translation `w`) is measured first; where it agrees with the
/// hypothesis' prediction from the LiDAR motion (the floor test), it replaces
/// the LiDAR motion in eq. 7, because ICP noise of 0.05 degrees or 2 mm
/// already moves predicted epipolar lines by a pixel or more at f = 1000 px.
/// (`motion_to_world` is its own inverse, so it also maps back to the LiDAR.)
///
/// Candidates scored while generating are assessed this way, without a tilt
/// allowance; live hypotheses are assessed by [`assess_tracking`].
pub fn assess(h: &Hypothesis, pair: &PairObs, k: &Intrinsics, params: &AlignParams) -> Assessment {
    assess_with_tilt(h, pair, k, params, 0.0)
}

/// [`assess`] for a live hypothesis: the pair may also be explained with
/// the later camera tilted by up to `AlignParams::epipolar_max_tilt` (the
/// robot rocking on the floor, see [`evaluate_with_tilt`]).
///
/// Only for hypotheses already alive: a tilt allowance also absorbs part of
/// a wrong vertical (turning by theta about an axis that is off by e looks
/// like a tilt of about theta sin e), so scoring candidates with it lets
/// wrong candidates win more often; in the synthetic bump streams it
/// delayed the new alignment from at most 5 to 8 keyframes.
pub fn assess_tracking(
    h: &Hypothesis,
    pair: &PairObs,
    k: &Intrinsics,
    params: &AlignParams,
) -> Assessment {
    assess_with_tilt(h, pair, k, params, params.epipolar_max_tilt)
}

fn assess_with_tilt(
    h: &Hypothesis,
    pair: &PairObs,
    k: &Intrinsics,
    params: &AlignParams,
    max_tilt: f64,
) -> Assessment {
    // The later camera's tilt that the planar motion does not model (the
    // robot rocking), estimated from all tracks under the LiDAR's motion;
    // the later image's points are turned back by it before the floor fit
    // and the epipolar test, both of which a fraction of a degree of tilt
    // would otherwise fail (`evaluate_with_tilt`).
    let (_, tilt) = evaluate_with_tilt(h, k, &pair.motion, &pair.norm, &params.epipolar, max_tilt);
    let untilted;
    let tilted = tilt != Vector3::zeros();
    let (tracks, norm) = if !tilted {
        (&pair.tracks, &pair.norm)
    } else {
        let back = *nalgebra::Rotation3::new(-tilt).matrix();
        let (kk, k_inv) = (k.k(), k.k_inv());
        let turned: Vec<Track> = pair
            .tracks
            .iter()
            .map(|(a, b)| {
                let p = kk * back * k_inv * Vector3::new(b.x, b.y, 1.0);
                let b = if p.z.abs() > 1e-12 {
                    nalgebra::Point2::new(p.x / p.z, p.y / p.z)
                } else {
                    *b
                };
                (*a, b)
            })
            .collect();
        untilted = (NormalisedTracks::new(k, &turned), turned);
        (&untilted.1, &untilted.0)
    };
    let td = h.topdown(k);
    let m_w = h.motion_to_world(&pair.motion);
    let w0 = h.predicted_w(&m_w);
    let g = params.floor_gate_px;
    let gates = [(8.0 * g).max(25.0), 3.0 * g, g];
    let turn_ok = |f: &FloorMotion| wrap_angle(f.theta - m_w.theta).abs() < MAX_FLOOR_TURN_DIFF;
    let floor_test = |f: &FloorMotion| {
        f.inliers >= params.min_floor_inliers
            && f.inliers as f64 >= params.min_floor_ratio * f.usable as f64
            && turn_ok(f)
            && (f.w - w0).norm() < 0.1 * w0.norm().max(0.02)
    };
    let fit = |tracks: &[Track]| {
        let mut floor = fit_floor_motion_adaptive(&td, tracks, m_w.theta, w0, &gates);
        // The loose first gate (tens of pixels) admits, in a pair that turns
        // far, mistracked features and points above the floor as well as the
        // floor: their least-squares fit can be pulled a degree off the floor's
        // motion, and the tighter gates then keep only what agrees with that
        // wrong fit (the simulator's `bump` corridor at the daemon's keyframe
        // spacing: 45 of 320 floor tracks, 1 deg off the LiDAR's turn, where the
        // LiDAR's own motion is 0.04 deg from the truth). When that fit fails,
        // the floor is fitted again from the prediction at the final gate
        // alone: under a correct hypothesis the floor tracks are within it.
        // Nothing that passed the floor test before changes.
        let mut retried = false;
        let loose_floor = floor.map_or((0, f64::NAN, f64::NAN), |f| {
            (
                f.inliers,
                wrap_angle(f.theta - m_w.theta),
                (f.w - w0).norm() / w0.norm().max(0.02),
            )
        });
        if !floor.is_some_and(|f| floor_test(&f)) {
            let tight = fit_floor_motion_adaptive(&td, tracks, m_w.theta, w0, &[g]);
            // Taken when it is the larger consensus, or when the loose fit
            // turned visibly off the LiDAR's turn (a pulled fit; the LiDAR's
            // own turn is good to about 0.05 deg a pair).
            let pulled =
                floor.is_some_and(|l| wrap_angle(l.theta - m_w.theta).abs() > PULLED_TURN_DIFF);
            let better = |t: &FloorMotion| pulled || floor.is_none_or(|l| t.inliers > l.inliers);
            if tight.is_some_and(|f| floor_test(&f) && better(&f)) {
                floor = tight;
                retried = true;
            }
        }
        (floor, retried, loose_floor)
    };
    // The cue (the pair's floor motion, added to the hypothesis' normal
    // equations) comes from the images as they are, as before; the tilt
    // only decides whether the pair still supports the hypothesis when the
    // floor test fails on them. A tilt estimated under a slightly wrong
    // hypothesis can absorb part of its error, so feeding the un-tilted
    // floor into the refit would let the hypothesis confirm itself (on
    // the paper's scenes it moved the heading by 1.4 deg and cost 1-2 %
    // of segmentation).
    // Only tracks whose floor point lies where the LiDAR saw floor: a wall
    // read as floor lies beyond the wall.
    let candidates = pair.floor_candidates(h, &td, &pair.tracks);
    let (plain, plain_retried, plain_loose) = fit(&candidates);
    let plain_ok = plain.is_some_and(|f| floor_test(&f));
    let (floor, retried, loose_floor, floor_ok) = if plain_ok || !tilted {
        (plain, plain_retried, plain_loose, plain_ok)
    } else {
        let (f, r, l) = fit(&pair.floor_candidates(h, &td, tracks));
        if f.is_some_and(|f| floor_test(&f)) {
            (f, r, l, true)
        } else {
            (plain, plain_retried, plain_loose, false)
        }
    };
    let motion = match &floor {
        Some(f) if floor_ok => {
            // The pair's motion as the floor measured it under this hypothesis:
            // R from the floor's turn, the camera displacement d R_phi w (eq. 3).
            let r = rot2(f.theta);
            let t = rot2(h.phi) * f.w * h.d - r * h.o + h.o;
            h.motion_to_world(&Se2::new(t.x, t.y, f.theta))
        }
        Some(f) if turn_ok(f) => {
            let th = if h.mirrored { -f.theta } else { f.theta };
            Se2::new(pair.motion.x, pair.motion.y, th)
        }
        _ => pair.motion,
    };
    // The tilt was found under the LiDAR's motion; under the floor's it
    // may help less, and it never counts against the pair.
    let mut epipolar = evaluate(h, k, &motion, &pair.norm, &params.epipolar, None);
    if tilted {
        let e = evaluate(h, k, &motion, norm, &params.epipolar, None);
        if e.inliers > epipolar.inliers {
            epipolar = e;
        }
    }
    let supported = floor_ok && epipolar.ratio() >= params.min_inlier_ratio;
    let verdict = PairVerdict {
        index: pair.index,
        rotation: pair.rotation(),
        translation: pair.motion.translation().norm(),
        motion: [pair.motion.x, pair.motion.y, pair.motion.theta],
        tracks: pair.tracks.len(),
        floor_usable: floor.map_or(0, |f| f.usable),
        floor_inliers: floor.map_or(0, |f| f.inliers),
        floor_turn_diff: floor.map_or(f64::NAN, |f| wrap_angle(f.theta - m_w.theta)),
        floor_w_error: floor.map_or(f64::NAN, |f| (f.w - w0).norm() / w0.norm().max(0.02)),
        predicted_w: w0.norm(),
        floor_ok,
        epipolar_ratio: epipolar.ratio(),
        floor_retried: retried,
        loose_floor,
        tilt: [tilt.x, tilt.y, tilt.z],
    };
    // Counted only for a pair that does not support the hypothesis.
    let no_floor = !supported
        && epipolar.ratio() >= params.min_inlier_ratio
        && candidates
            .iter()
            .filter(|t| td.to_q(&t.0).is_some() && td.to_q(&t.1).is_some())
            .take(params.min_floor_inliers)
            .count()
            < params.min_floor_inliers;
    Assessment {
        epipolar,
        floor: floor.filter(|_| plain_ok),
        supported,
        no_floor,
        verdict,
    }
}

/// Weight (1/m^2) of a pair's motion-cue equation for the normal equations.
pub fn cue_weight(h: &Hypothesis, f: &FloorMotion, params: &AlignParams) -> f64 {
    let s2 = params.lidar_translation_sigma.powi(2) + h.d * h.d * 2.0 * f.w_variance;
    1.0 / s2.max(1e-12)
}

/// Tilt of the top-down view (rad) for [`floor_tilt_jacobian`]'s finite
/// differences: far above the floor fit's round-off, far below any tilt
/// whose effect is not linear.
const TILT_STEP: f64 = 1e-3;

/// The derivative of a pair's floor translation `w` with the vertical:
/// the floor motion's inliers under `h` (transfer error below the floor
/// gate), fitted again in the top-down views of `R(e) R_g` for small
/// rotations `e` about the view's x and y axes. Columns: `dw/de_x`,
/// `dw/de_y` (above-view units per radian). `None` with fewer than three
/// inliers or a fit that fails.
pub fn floor_tilt_jacobian(
    h: &Hypothesis,
    tracks: &[Track],
    f: &FloorMotion,
    k: &Intrinsics,
    params: &AlignParams,
) -> Option<nalgebra::Matrix2<f64>> {
    let td = h.topdown(k);
    let r = rot2(f.theta);
    let gate = params.floor_gate_px;
    let inliers: Vec<&Track> = tracks
        .iter()
        .filter(|tr| transfer_error(&td, &r, &f.w, tr).is_some_and(|e| e < gate))
        .collect();
    if inliers.len() < 3 {
        return None;
    }
    let fit_under = |td: &TopDown| -> Option<Vector2<f64>> {
        let (mut a, mut b, mut wt) = (Vec::new(), Vec::new(), Vec::new());
        for tr in &inliers {
            let (Some(qi), Some(qj)) = (td.to_q(&tr.0), td.to_q(&tr.1)) else {
                return None;
            };
            wt.push(q_weight(&qi).min(q_weight(&qj)));
            a.push(qi);
            b.push(qj);
        }
        fit_rigid2(&a, &b, &wt).map(|(_, w)| w)
    };
    let w0 = fit_under(&td)?;
    let mut j = nalgebra::Matrix2::zeros();
    for (col, axis) in [Vector3::x(), Vector3::y()].iter().enumerate() {
        let turn = nalgebra::Rotation3::new(axis * TILT_STEP);
        let w = fit_under(&TopDown::new(k, &(turn.matrix() * h.r_g)))?;
        j.set_column(col, &((w - w0) / TILT_STEP));
    }
    Some(j)
}

/// A supported pair's motion cue with what [`super::cue_history`] needs to
/// follow the vertical (`heading`: the history's heading accumulator).
pub fn stored_cue(
    h: &Hypothesis,
    pair: &PairObs,
    f: &FloorMotion,
    k: &Intrinsics,
    params: &AlignParams,
    heading: f64,
) -> super::cue_history::StoredCue {
    let m_w = h.motion_to_world(&pair.motion);
    super::cue_history::StoredCue {
        index: pair.index,
        theta: f.theta,
        t: m_w.translation(),
        w: f.w,
        jacobian: floor_tilt_jacobian(
            h,
            &pair.floor_candidates(h, &h.topdown(k), &pair.tracks),
            f,
            k,
            params,
        )
        .unwrap_or_else(nalgebra::Matrix2::zeros),
        weight: cue_weight(h, f, params),
        r_g: h.r_g,
        heading,
    }
}

/// Adds a supported pair's floor motion to a hypothesis' normal equations.
pub fn add_to_normal(
    normal: &mut MotionCueNormal,
    h: &Hypothesis,
    pair: &PairObs,
    f: &FloorMotion,
    params: &AlignParams,
) {
    let m_w = h.motion_to_world(&pair.motion);
    normal.add(f.theta, &m_w.translation(), &f.w, cue_weight(h, f, params));
}

/// Solves the normal equations around a hypothesis (weak prior on it).
pub fn solve_normal(
    h: &Hypothesis,
    normal: &MotionCueNormal,
    params: &AlignParams,
) -> Option<Hypothesis> {
    let (d, phi, o) = normal.solve(&h.normal_x(), 1.0).ok()?;
    plausible(d, &o, params).then(|| Hypothesis {
        d,
        phi,
        o,
        ..h.clone()
    })
}

fn plausible(d: f64, o: &Vector2<f64>, params: &AlignParams) -> bool {
    d.is_finite()
        && d >= params.min_height
        && d <= params.max_height
        && o.norm() <= params.max_offset
}

/// Why no hypothesis was generated.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GenerateError {
    /// A pair turns too little for the motion cue.
    #[error(transparent)]
    Degenerate(#[from] super::motion_cue::MotionCueError),
    /// The two pairs' centres of rotation are too close for their noise
    /// (eq. 2 ill-conditioned).
    #[error("centres of rotation {sep:.3} m apart (snr {snr:.1}): ill-conditioned pair of pairs")]
    CloseCentres {
        /// |p_d1 - p_d2| (m).
        sep: f64,
        /// Separation over its standard deviation.
        snr: f64,
    },
    /// Too few tracks below the horizon in a pair.
    #[error("only {0} usable tracks in a pair")]
    TooFewTracks(usize),
    /// No sample gave a plausible, supported hypothesis.
    #[error("no plausible hypothesis in {0} iterations")]
    NoHypothesis(usize),
}

/// A generated hypothesis with its evidence.
#[derive(Debug, Clone)]
pub struct Generated {
    /// The refitted hypothesis.
    pub hypothesis: Hypothesis,
    /// Its motion-cue normal equations over the two pairs.
    pub normal: MotionCueNormal,
    /// Epipolar inliers over both pairs, minimal-sample hypothesis.
    pub sample_score: usize,
    /// Assessment on the earlier pair after the refit.
    pub assess_a: Assessment,
    /// Assessment on the later pair after the refit.
    pub assess_b: Assessment,
    /// 0-based iteration whose sample won.
    pub found_at: usize,
    /// Iterations run.
    pub iterations: usize,
}

struct Sampler {
    idx: Vec<usize>,
    q: Vec<(Vector2<f64>, Vector2<f64>)>,
    cum: Vec<f64>,
}

impl Sampler {
    fn new(pair: &PairObs, td: &TopDown) -> Self {
        let (mut idx, mut q, mut cum) = (Vec::new(), Vec::new(), Vec::new());
        let mut acc = 0.0;
        for (i, t) in pair.tracks.iter().enumerate() {
            if let (Some(a), Some(b)) = (td.to_q(&t.0), td.to_q(&t.1)) {
                acc += pair.weights[i];
                idx.push(i);
                q.push((a, b));
                cum.push(acc);
            }
        }
        Self { idx, q, cum }
    }

    fn sample<R: Rng>(&self, rng: &mut R) -> usize {
        let total = self.cum.last().copied().unwrap_or(0.0);
        let u = rng.random::<f64>() * total;
        self.cum
            .partition_point(|c| *c <= u)
            .min(self.cum.len() - 1)
    }
}

/// Conditioning of two pairs for the minimal solver: the distance of their
/// centres of rotation `p_d` over its standard deviation (the same for both
/// handednesses; `sigma(p_d) = sigma_t / (2 sin(|theta|/2))` per pair).
pub fn cue_snr(a: &PairObs, b: &PairObs, params: &AlignParams) -> f64 {
    let (Ok(ca), Ok(cb)) = (
        PairCue::new(&a.motion, false, 1e-6),
        PairCue::new(&b.motion, false, 1e-6),
    ) else {
        return 0.0;
    };
    let sig = |p: &PairObs| params.lidar_translation_sigma / (2.0 * (p.rotation() * 0.5).sin());
    (ca.p_d - cb.p_d).norm() / sig(a).hypot(sig(b)).max(1e-12)
}

/// RANSAC with `params.ransac_iterations` over tracks of two pairs (`a`
/// earlier, `b` later), sampling one track per pair towards the bottom of the
/// image, for each allowed handedness, scored by epipolar inliers on both
/// pairs; the winner is refitted on the pairs' floor tracks.
pub fn generate<R: Rng>(
    a: &PairObs,
    b: &PairObs,
    r_g: &Matrix3<f64>,
    k: &Intrinsics,
    params: &AlignParams,
    rng: &mut R,
) -> Result<Generated, GenerateError> {
    let td = TopDown::new(k, r_g);
    let mut cues = Vec::new();
    for &m in params.handedness.candidates() {
        let ca = PairCue::new(&a.motion, m, params.min_pair_rotation)?;
        let cb = PairCue::new(&b.motion, m, params.min_pair_rotation)?;
        let sep = (ca.p_d - cb.p_d).norm();
        let snr = cue_snr(a, b, params);
        if sep < params.min_center_separation || snr < params.min_cue_snr {
            return Err(GenerateError::CloseCentres { sep, snr });
        }
        cues.push((m, ca, cb));
    }
    let sa = Sampler::new(a, &td);
    let sb = Sampler::new(b, &td);
    let min_tracks = 5;
    for s in [&sa, &sb] {
        if s.idx.len() < min_tracks {
            return Err(GenerateError::TooFewTracks(s.idx.len()));
        }
    }
    let iterations = params.ransac_iterations.max(1);
    let mut best: Option<(Hypothesis, usize, usize)> = None;
    for it in 0..iterations {
        let (ia, ib) = (sa.sample(rng), sb.sample(rng));
        let (qa, qb) = (sa.q[ia], sb.q[ib]);
        for (m, ca, cb) in &cues {
            let ps_a = ca.p_s(&qa.0, &qa.1);
            let ps_b = cb.p_s(&qb.0, &qb.1);
            let Ok(sim) = Similarity2::from_two_points(
                &ps_a,
                &ps_b,
                &ca.p_d,
                &cb.p_d,
                params.min_center_separation,
            ) else {
                continue;
            };
            if !plausible(sim.scale, &sim.t, params) {
                continue;
            }
            let h = Hypothesis {
                d: sim.scale,
                phi: sim.angle,
                o: sim.t,
                mirrored: *m,
                r_g: *r_g,
            };
            let score = evaluate(&h, k, &a.motion, &a.norm, &params.epipolar, None).inliers
                + evaluate(&h, k, &b.motion, &b.norm, &params.epipolar, None).inliers;
            if best.as_ref().is_none_or(|(_, s, _)| score > *s) {
                best = Some((h, score, it));
            }
        }
    }
    let (h0, sample_score, found_at) = best.ok_or(GenerateError::NoHypothesis(iterations))?;
    let (hypothesis, normal) =
        local_refit(&h0, &[a, b], k, params).ok_or(GenerateError::NoHypothesis(iterations))?;
    let assess_a = assess(&hypothesis, a, k, params);
    let assess_b = assess(&hypothesis, b, k, params);
    Ok(Generated {
        hypothesis,
        normal,
        sample_score,
        assess_a,
        assess_b,
        found_at,
        iterations,
    })
}

/// Local optimisation of a minimal-sample hypothesis: gate the floor tracks
/// of each pair around its prediction (loose to tight), fit the floor motion,
/// and solve the motion-cue equations of all pairs.
///
/// The first schedule runs one gate per round (loose, then tight), each
/// round predicting from the last solution; it uses the most floor tracks
/// early and is the more accurate. When its solution leaves one of the pairs
/// unsupported ([`assess`]), a second schedule is tried that fits every
/// pair's floor motion through all the gates in every round, keeping tracks
/// off the floor (walls close to the camera in a turn) out of the first
/// solve: with the first alone, a few such tracks can bias a good minimal
/// sample enough that the later rounds lose the floor tracks (seen after
/// the simulator's bump). The one explaining more pairs wins.
pub fn local_refit(
    h0: &Hypothesis,
    pairs: &[&PairObs],
    k: &Intrinsics,
    params: &AlignParams,
) -> Option<(Hypothesis, MotionCueNormal)> {
    let g = params.floor_gate_px;
    let gates = [(8.0 * g).max(25.0), 3.0 * g, g];
    let per_round: Vec<&[f64]> = gates.iter().map(std::slice::from_ref).collect();
    let nested: Vec<&[f64]> = vec![&gates[..]; gates.len()];
    let supported = |h: &Hypothesis| {
        pairs
            .iter()
            .filter(|p| assess(h, p, k, params).supported)
            .count()
    };
    let a = refit_schedule(h0, pairs, k, params, &per_round);
    if let Some(a) = &a {
        if supported(&a.0) == pairs.len() {
            return Some(a.clone());
        }
    }
    let b = refit_schedule(h0, pairs, k, params, &nested);
    match (a, b) {
        (Some(a), Some(b)) => Some(if supported(&b.0) > supported(&a.0) {
            b
        } else {
            a
        }),
        (a, b) => a.or(b),
    }
}

/// One schedule of [`local_refit`]: round `r` fits each pair's floor motion
/// through `rounds[r]`'s gates around the current prediction, then solves.
fn refit_schedule(
    h0: &Hypothesis,
    pairs: &[&PairObs],
    k: &Intrinsics,
    params: &AlignParams,
    rounds: &[&[f64]],
) -> Option<(Hypothesis, MotionCueNormal)> {
    let mut h = h0.clone();
    let mut out = None;
    for gates in rounds {
        let td = h.topdown(k);
        let mut normal = MotionCueNormal::default();
        for p in pairs {
            let m_w = h.motion_to_world(&p.motion);
            let w0 = h.predicted_w(&m_w);
            let tracks = p.floor_candidates(&h, &td, &p.tracks);
            let f = fit_floor_motion_adaptive(&td, &tracks, m_w.theta, w0, gates)?;
            if f.inliers < params.min_floor_inliers.min(8) {
                return None;
            }
            add_to_normal(&mut normal, &h, p, &f, params);
        }
        h = solve_normal(&h, &normal, params)?;
        out = Some((h.clone(), normal));
    }
    out
}

/// Heading (rad) and 3D angle between the camera rotations of two hypotheses,
/// centre distance (m) and relative height difference.
pub fn hypothesis_distance(a: &Hypothesis, b: &Hypothesis) -> (f64, f64, f64) {
    let ra = a.camera_rotation_in_world();
    let rb = b.camera_rotation_in_world();
    let c = ((ra.transpose() * rb).trace() - 1.0) * 0.5;
    let ang = c.clamp(-1.0, 1.0).acos();
    let dist = (a.o - b.o).norm();
    let dh = (a.d - b.d).abs() / a.d.max(b.d).max(1e-9);
    (ang, dist, dh)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::align::motion_cue::transfer_error;
    use nalgebra::{Point2, Rotation3};

    /// Noise-free floor tracks of a grid of pixels whose above-view points
    /// (under `td`) move by `(theta, w)`.
    fn floor_tracks(td: &TopDown, k: &Intrinsics, theta: f64, w: Vector2<f64>) -> Vec<Track> {
        let r = rot2(theta);
        let mut out = Vec::new();
        for i in 0..24 {
            for j in 0..10 {
                let px = Point2::new(60.0 + 75.0 * f64::from(i), 620.0 + 45.0 * f64::from(j));
                let Some(pj) = td.to_q(&px).and_then(|q| td.to_px(&(r * q + w))) else {
                    continue;
                };
                if pj.x >= 0.0
                    && pj.y >= 0.0
                    && pj.x < f64::from(k.width)
                    && pj.y < f64::from(k.height)
                {
                    out.push((px, pj));
                }
            }
        }
        out
    }

    /// A top-down view tilted by 0.3 deg measures the floor's motion a few
    /// percent off; the tilt Jacobian, applied to the tilt back to the true
    /// view, recovers nearly all of it (what `CueHistory` relies on).
    #[test]
    fn the_tilt_jacobian_corrects_a_wrong_vertical() {
        let k = Intrinsics::paper_dataset();
        let tilt = 22f64.to_radians();
        let down = Vector3::new(0.03, tilt.cos(), tilt.sin());
        let r_true = crate::vision::topdown::TopDown::from_vertical(&k, &down)
            .expect("vertical")
            .r_g;
        let (theta, w) = (-12f64.to_radians(), Vector2::new(0.06, -0.05));
        let tracks = floor_tracks(&TopDown::new(&k, &r_true), &k, theta, w);
        assert!(tracks.len() > 100, "{}", tracks.len());
        let params = AlignParams::default();
        for axis in [Vector3::x(), Vector3::y(), Vector3::new(0.6, -0.8, 0.0)] {
            let off = Rotation3::new(axis * 0.3f64.to_radians());
            let h = Hypothesis {
                d: 0.9,
                phi: 0.0,
                o: Vector2::zeros(),
                mirrored: false,
                r_g: off.matrix() * r_true,
            };
            let td = h.topdown(&k);
            let gates = [25.0, 9.0, 3.0];
            let f = fit_floor_motion_adaptive(&td, &tracks, theta, w, &gates).expect("fits");
            let j = floor_tilt_jacobian(&h, &tracks, &f, &k, &params).expect("jacobian");
            let back = Rotation3::from_matrix_unchecked(r_true * h.r_g.transpose()).scaled_axis();
            let corrected = f.w + j * Vector2::new(back.x, back.y);
            let (before, after) = (
                (f.w - w).norm() / w.norm(),
                (corrected - w).norm() / w.norm(),
            );
            println!("axis {axis:?}: relative error {before:.4} -> {after:.6}");
            assert!(before > 0.005, "the tilt must matter: {before}");
            assert!(after < 0.1 * before, "axis {axis:?}: {before} -> {after}");
            // The inliers it used are the floor fit's.
            let r = rot2(f.theta);
            let used = tracks
                .iter()
                .filter(|t| {
                    transfer_error(&td, &r, &f.w, t).is_some_and(|e| e < params.floor_gate_px)
                })
                .count();
            assert!(used >= tracks.len() * 9 / 10, "{used} of {}", tracks.len());
        }
    }
}
