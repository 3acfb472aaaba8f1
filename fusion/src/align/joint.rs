//! Hypothesis generation from all the pairs since the break at once
//! (docs/design.md §6.3).
//!
//! The minimal generator ([`super::ransac::generate`]) needs two pairs that
//! each turn and whose centres of rotation (`p_d` of eq. 5) lie far apart
//! for their noise. A robot that turns on the spot, or on one arc, or whose
//! turns after a knock are small gives no such two pairs for tens of
//! keyframes, although together its pairs determine the mount: every pair's
//! floor motion is one linear equation of eq. 3 in `(a, b, o)`, straight
//! pairs fix the scale and heading `(a, b)`, turning pairs the offset `o`.
//!
//! What is known without a hypothesis is the vertical (the above view of
//! eq. 1) and each pair's LiDAR turn, which the floor turns by too (up to
//! the handedness). With the turn known, one floor track fixes the floor's
//! translation `w`: a one-point RANSAC over the tracks finds the floor's
//! motion in each pair, the normal equations of all pairs give the
//! hypothesis, and only when their covariance bounds it (the motion so far
//! is informative) is it refitted and judged on every pair. It waits for
//! motion rather than guessing; what it returns is still only a candidate
//! for the recursive RANSAC and its usability gate.

use super::extrinsic::Hypothesis;
use super::gate;
use super::motion_cue::{fit_floor_motion_adaptive, transfer_error, FloorMotion};
use super::params::AlignParams;
use super::ransac::{
    add_to_normal, assess, local_refit, solve_normal, PairObs, MAX_FLOOR_TURN_DIFF,
};
use super::similarity::MotionCueNormal;
use crate::camera::Intrinsics;
use crate::geometry::wrap_angle;
use nalgebra::Matrix3;
use rand::Rng;

/// Candidate translations tried per pair (one track each).
const CANDIDATES: usize = 24;
/// Tracks the candidates are counted on (evenly spaced over the pair's).
const COUNTED: usize = 300;

/// Why no joint hypothesis was formed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum JointError {
    /// Too few pairs with a floor motion, or too few of them turning.
    #[error("joint: {floors} pairs with a floor motion, {turning} turning (3 and 2 needed)")]
    TooFewPairs {
        /// Pairs whose floor motion was found.
        floors: usize,
        /// Of those, pairs that turn at least `min_pair_rotation`.
        turning: usize,
    },
    /// The pairs so far do not bound the mount: its 3-sigma position or
    /// height is above `joint_max_sigma_factor` times the tolerance.
    #[error("joint: the motion so far bounds the mount only to {position:.3} m / {height:.3} m (3 sigma)")]
    Uninformative {
        /// 3-sigma horizontal position (m).
        position: f64,
        /// 3-sigma height (m).
        height: f64,
    },
    /// The refitted hypothesis explains too few of the pairs.
    #[error("joint: the hypothesis explains {supported} of {pairs} pairs")]
    Unsupported {
        /// Pairs supporting it.
        supported: usize,
        /// Pairs tried.
        pairs: usize,
    },
}

/// The floor's motion of one pair in the above view of `r_g`, knowing only
/// that it turns by `theta` (rad, the LiDAR's turn in the world's
/// handedness): the translation of the track the most others agree with,
/// refitted through the floor gates. `None` where no candidate gathers
/// `min_floor_inliers` or the refit turns off `theta`.
pub fn floor_motion_from_turn<R: Rng>(
    pair: &PairObs,
    r_g: &Matrix3<f64>,
    theta: f64,
    k: &Intrinsics,
    params: &AlignParams,
    rng: &mut R,
) -> Option<FloorMotion> {
    let td = super::topdown::TopDown::new(k, r_g);
    let r = super::extrinsic::rot2(theta);
    let q: Vec<(usize, nalgebra::Vector2<f64>, nalgebra::Vector2<f64>)> = pair
        .tracks
        .iter()
        .enumerate()
        .filter_map(|(i, t)| Some((i, td.to_q(&t.0)?, td.to_q(&t.1)?)))
        .collect();
    if q.len() < params.min_floor_inliers {
        return None;
    }
    let step = (q.len() / COUNTED).max(1);
    let counted: Vec<_> = q
        .iter()
        .step_by(step)
        .map(|(i, _, _)| &pair.tracks[*i])
        .collect();
    let g = params.floor_gate_px;
    let gate = 3.0 * g;
    // Candidates drawn by the pair's sampling weights (towards the bottom
    // of the image, where the floor is).
    let total: f64 = q.iter().map(|(i, _, _)| pair.weights[*i]).sum();
    let mut best: Option<(usize, nalgebra::Vector2<f64>)> = None;
    for _ in 0..CANDIDATES {
        let u = rng.random::<f64>() * total;
        let mut acc = 0.0;
        let pick = q
            .iter()
            .find(|(i, _, _)| {
                acc += pair.weights[*i];
                acc >= u
            })
            .unwrap_or(&q[q.len() - 1]);
        let w = pick.2 - r * pick.1;
        let n = counted
            .iter()
            .filter(|t| transfer_error(&td, &r, &w, t).is_some_and(|e| e < gate))
            .count();
        if best.is_none_or(|(b, _)| n > b) {
            best = Some((n, w));
        }
    }
    let (_, w0) = best?;
    let f = fit_floor_motion_adaptive(&td, &pair.tracks, theta, w0, &[gate, g])?;
    let ok = f.inliers >= params.min_floor_inliers
        && f.inliers as f64 >= params.min_floor_ratio * f.usable as f64
        && wrap_angle(f.theta - theta).abs() < MAX_FLOOR_TURN_DIFF;
    ok.then_some(f)
}

/// A hypothesis from all `pool` pairs, whose floor motions under the
/// vertical `r_g` for handedness `mirrored` are `floors` (one per pool
/// pair, `None` where none was found). Returns the hypothesis, its
/// normal equations over the pairs that support it, and their indices.
pub fn generate_joint(
    pool: &[&PairObs],
    floors: &[Option<FloorMotion>],
    r_g: &Matrix3<f64>,
    mirrored: bool,
    k: &Intrinsics,
    params: &AlignParams,
) -> Result<(Hypothesis, MotionCueNormal, Vec<usize>), JointError> {
    let with_floor: Vec<usize> = (0..pool.len()).filter(|&i| floors[i].is_some()).collect();
    let turning = with_floor
        .iter()
        .filter(|&&i| pool[i].rotation() >= params.min_pair_rotation)
        .count();
    if with_floor.len() < 3 || turning < 2 {
        return Err(JointError::TooFewPairs {
            floors: with_floor.len(),
            turning,
        });
    }
    // Eq. 3 over every pair, solved twice: the cue weights depend on the
    // height, which the first solve (from a height halfway in the plausible
    // range) brings close.
    let mut h = Hypothesis {
        d: 0.5 * (params.min_height + params.max_height),
        phi: 0.0,
        o: nalgebra::Vector2::zeros(),
        mirrored,
        r_g: *r_g,
    };
    let normal_under = |h: &Hypothesis| {
        let mut n = MotionCueNormal::default();
        for &i in &with_floor {
            if let Some(f) = &floors[i] {
                add_to_normal(&mut n, h, pool[i], f, params);
            }
        }
        n
    };
    let too_few = JointError::Unsupported {
        supported: 0,
        pairs: pool.len(),
    };
    for _ in 0..2 {
        h = solve_normal(&h, &normal_under(&h), params).ok_or(too_few)?;
    }
    let u = gate::uncertainty(&h, &normal_under(&h), 0.0, 0.0, params).ok_or(too_few)?;
    let f = params.joint_max_sigma_factor;
    if !(u.position <= f * params.usable_position_3sigma
        && u.height <= f * params.usable_height_3sigma)
    {
        return Err(JointError::Uninformative {
            position: u.position,
            height: u.height,
        });
    }
    // Refitted on the pairs it explains (twice: the first refit may gain or
    // lose a pair).
    let mut fit_on: Vec<usize> = with_floor;
    let mut out = None;
    for _ in 0..2 {
        let pairs: Vec<&PairObs> = fit_on.iter().map(|&i| pool[i]).collect();
        let Some((h2, _)) = local_refit(&h, &pairs, k, params) else {
            break;
        };
        let supported: Vec<usize> = (0..pool.len())
            .filter(|&i| assess(&h2, pool[i], k, params).supported)
            .collect();
        h = h2;
        let stable = supported == fit_on;
        fit_on = supported;
        out = Some(h.clone());
        if stable || fit_on.len() < 3 {
            break;
        }
    }
    let turning = fit_on
        .iter()
        .filter(|&&i| pool[i].rotation() >= params.min_pair_rotation)
        .count();
    match out {
        Some(h) if fit_on.len() >= 3 && turning >= 2 => {
            // Its evidence: the floor motions the supporting pairs show
            // under it.
            let mut normal = MotionCueNormal::default();
            for &i in &fit_on {
                if let Some(f) = assess(&h, pool[i], k, params).floor {
                    add_to_normal(&mut normal, &h, pool[i], &f, params);
                }
            }
            Ok((h, normal, fit_on))
        }
        _ => Err(JointError::Unsupported {
            supported: fit_on.len(),
            pairs: pool.len(),
        }),
    }
}
