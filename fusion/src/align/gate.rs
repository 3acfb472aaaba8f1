//! When a hypothesis may be used: validity from its own evidence, not from
//! winning the recursive RANSAC.
//!
//! A hypothesis is *usable* (state `Tracking`: camera poses, labels,
//! camera-based localisation) only when
//! - its motion-cue fit (the normal equations of eq. 3 rearranged,
//!   [`MotionCueNormal`]) has at least three pairs and, scaled by the fit's
//!   a-posteriori variance factor, puts 3 sigma of the camera's height `d`,
//!   of its horizontal position `o` and of its heading `phi` inside the
//!   configured tolerances (the rotation also carries the uncertainty of the
//!   vertical, from the scatter of the `R_g` measurements averaged into it,
//!   and the height and the position the bias that vertical's error puts
//!   into every pair's floor motion);
//! - the pairs that supported it turned about enough distinct centres of
//!   rotation (`p_d` of eq. 5): pure turns on the spot or one arc leave the
//!   offset and the scale of eq. 2 unseparated, whatever the arithmetic of
//!   a mis-modelled noise says;
//! - with the handedness searched, no live hypothesis of the other
//!   handedness explains the data nearly as well.
//!
//! Until then the state is `Confirming` with the first unmet condition
//! ([`ConfirmReason`]).
//!
//! Propagation: with `x = (a, b, o_x, o_y)`, `s = d R_phi = [[a, -b], [b, a]]`,
//! `d = |(a, b)|`, `phi = atan2(b, a)`: `J_d = (a, b, 0, 0) / d`,
//! `J_phi = (-b, a, 0, 0) / d^2`, and the horizontal position's variance is
//! the trace of the `o` block (the 3-sigma radius of a 2D error, slightly
//! conservative for an isotropic one).

use super::extrinsic::Hypothesis;
use super::params::AlignParams;
use super::similarity::MotionCueNormal;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Why a winning hypothesis is not (yet) usable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ConfirmReason {
    /// Fewer than three pairs in its motion-cue fit (no residual to judge
    /// the noise by), or its information matrix is singular.
    TooFewPairs,
    /// Its supporting pairs turned about too few distinct centres.
    TooFewDistinctTurns,
    /// A hypothesis of the other handedness explains the data nearly as well.
    HandednessUndecided,
    /// 3 sigma of the camera rotation exceeds the tolerance.
    RotationSigma,
    /// 3 sigma of the horizontal camera position exceeds the tolerance.
    PositionSigma,
    /// 3 sigma of the camera height exceeds the tolerance.
    HeightSigma,
    /// It failed a pair, and the pairs since have not yet fitted it as
    /// closely as the pairs before (`rransac::FitRecord`).
    FitChanged,
}

impl ConfirmReason {
    /// A short text for logs and tools.
    pub fn describe(self) -> &'static str {
        match self {
            ConfirmReason::TooFewPairs => "too few pairs in the fit",
            ConfirmReason::TooFewDistinctTurns => "too few distinct turns",
            ConfirmReason::HandednessUndecided => "handedness undecided",
            ConfirmReason::RotationSigma => "rotation sigma above tolerance",
            ConfirmReason::PositionSigma => "position sigma above tolerance",
            ConfirmReason::HeightSigma => "height sigma above tolerance",
            ConfirmReason::FitChanged => "fits less closely since a failed pair",
        }
    }
}

/// 3-sigma uncertainty of a hypothesis' camera pose on the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Uncertainty3 {
    /// Camera rotation (geodesic angle), rad: heading and vertical.
    pub rotation: f64,
    /// Horizontal camera position (radius), m.
    pub position: f64,
    /// Camera height, m.
    pub height: f64,
    /// The heading's share of `rotation`, rad.
    pub heading: f64,
    /// The vertical's share of `rotation`, rad.
    pub vertical: f64,
    /// 3 sigma of the verticals the motion-cue evidence was measured under
    /// (rad): today's vertical's, with the angle between it and their mean.
    /// It drives the height's and the position's vertical coupling.
    #[serde(default)]
    pub evidence_vertical: f64,
    /// A-posteriori variance factor of the motion-cue fit.
    pub variance_factor: f64,
}

/// The gate's verdict on one hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Its 3-sigma uncertainty, when the fit has one.
    pub sigma3: Option<Uncertainty3>,
    /// `None` when usable, else the first unmet condition.
    pub reason: Option<ConfirmReason>,
}

/// The vertical's standard deviation (rad) from the scatter of the `R_g`
/// measurements averaged into a hypothesis: `sum_sq` is the sum of the
/// squared angles between each measurement's vertical and the running mean
/// before it (`count` measurements). The running mean is a moving average
/// over about `window` measurements, whose variance is about `1/(2 window
/// + 1)` of a measurement's; `None` before three measurements.
pub fn vertical_sigma(sum_sq: f64, count: u32, window: usize) -> Option<f64> {
    if count < 3 {
        return None;
    }
    let var = sum_sq / f64::from(count - 1);
    let n_eff = f64::from(count).min(2.0 * window.max(1) as f64 + 1.0);
    Some((var / n_eff).sqrt())
}

/// The 3-sigma uncertainty of `h` from its motion-cue evidence, the
/// vertical's standard deviation (rad) and that of the verticals its
/// evidence was measured under (`evidence_vertical_sd`, rad: at least
/// `vertical_sd`; see [`Uncertainty3::evidence_vertical`]).
pub fn uncertainty(
    h: &Hypothesis,
    normal: &MotionCueNormal,
    vertical_sd: f64,
    evidence_vertical_sd: f64,
    params: &AlignParams,
) -> Option<Uncertainty3> {
    let ab = h.similarity_ab();
    let x = h.normal_x();
    let (c, s2) = normal.covariance(
        &x,
        params.variance_confidence_z,
        params.variance_factor_floor,
    )?;
    let d2 = ab.norm_squared().max(1e-12);
    let d = d2.sqrt();
    let jd = Vector2::new(ab.x / d, ab.y / d);
    let jp = Vector2::new(-ab.y / d2, ab.x / d2);
    let cab = c.fixed_view::<2, 2>(0, 0).into_owned();
    // The top-down view's scale follows the vertical: an error `delta` of
    // it scales the floor motion `w` (hence `d`) by about `delta` times the
    // cotangent of the floor tracks' depression, a bias that every pair
    // shares and no residual shows; it shifts the camera's position along
    // its optical axis with it (docs/design.md §6.8). The pairs' floor
    // motions were measured under the verticals the hypothesis had then, so
    // the bias is that of those verticals, not only of today's.
    let ev_sd = evidence_vertical_sd.max(vertical_sd);
    let coupled = params.height_vertical_coupling * d * ev_sd;
    let coupled_o = params.position_vertical_coupling * d * ev_sd;
    let var_d = (jd.transpose() * cab * jd)[(0, 0)].max(0.0) + coupled * coupled;
    let var_phi = (jp.transpose() * cab * jp)[(0, 0)].max(0.0);
    let var_o = (c[(2, 2)] + c[(3, 3)]).max(0.0) + coupled_o * coupled_o;
    let heading = 3.0 * var_phi.sqrt();
    let vertical = 3.0 * vertical_sd;
    Some(Uncertainty3 {
        rotation: heading.hypot(vertical),
        position: 3.0 * var_o.sqrt(),
        height: 3.0 * var_d.sqrt(),
        heading,
        vertical,
        evidence_vertical: 3.0 * ev_sd,
        variance_factor: s2,
    })
}

/// Inputs of [`judge`] beyond the uncertainty.
#[derive(Debug, Clone, Copy)]
pub struct Evidence {
    /// Distinct centres of rotation among the supporting pairs.
    pub distinct_turns: usize,
    /// Another-handedness hypothesis explains the data nearly as well.
    pub handedness_undecided: bool,
}

/// `value <= tol`, false for NaN (an unknown uncertainty is not within).
fn within(value: f64, tol: f64) -> bool {
    matches!(
        value.partial_cmp(&tol),
        Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
    )
}

/// The gate: usable, or the first unmet condition.
pub fn judge(sigma3: Option<Uncertainty3>, e: Evidence, params: &AlignParams) -> Verdict {
    let reason = match sigma3 {
        None => Some(ConfirmReason::TooFewPairs),
        Some(_) if e.distinct_turns < params.min_distinct_turns => {
            Some(ConfirmReason::TooFewDistinctTurns)
        }
        Some(_) if e.handedness_undecided => Some(ConfirmReason::HandednessUndecided),
        Some(u) if !within(u.rotation, params.usable_rotation_3sigma) => {
            Some(ConfirmReason::RotationSigma)
        }
        Some(u) if !within(u.position, params.usable_position_3sigma) => {
            Some(ConfirmReason::PositionSigma)
        }
        Some(u) if !within(u.height, params.usable_height_3sigma) => {
            Some(ConfirmReason::HeightSigma)
        }
        Some(_) => None,
    };
    Verdict { sigma3, reason }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::align::extrinsic::rot2;
    use nalgebra::Matrix3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn hyp() -> Hypothesis {
        Hypothesis {
            d: 0.9,
            phi: 0.3,
            o: Vector2::new(0.2, -0.1),
            mirrored: false,
            r_g: Matrix3::identity(),
        }
    }

    /// Pairs of a robot driving arcs of varied curvature: `w` from the
    /// true mounting plus noise of `sigma` (m, in the world).
    fn normal_of(
        h: &Hypothesis,
        n: usize,
        sigma: f64,
        weight_sigma: f64,
        seed: u64,
    ) -> MotionCueNormal {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut normal = MotionCueNormal::default();
        for i in 0..n {
            let theta = 0.05 + 0.3 * ((i % 5) as f64 / 4.0) * if i % 2 == 0 { 1.0 } else { -1.0 };
            let t = Vector2::new(0.15 + 0.05 * (i % 3) as f64, 0.02 * (i % 4) as f64 - 0.03);
            let r = rot2(theta);
            // s w = (R - I) o + t  (eq. 3 rearranged)
            let disp = (r - nalgebra::Matrix2::identity()) * h.o + t;
            let noise = Vector2::new(
                rng.random_range(-1.0..1.0) * sigma * 3f64.sqrt(),
                rng.random_range(-1.0..1.0) * sigma * 3f64.sqrt(),
            );
            let w = rot2(h.phi).transpose() * (disp + noise) / h.d;
            normal.add(theta, &t, &w, 1.0 / (weight_sigma * weight_sigma));
        }
        normal
    }

    /// The variance factor follows the residuals: a noise model four times
    /// too optimistic gives a factor near 16 and the same sigma as the
    /// right model.
    #[test]
    fn sigma_follows_the_residuals() {
        let h = hyp();
        let p = AlignParams {
            variance_confidence_z: 0.0,
            variance_factor_floor: 0.0,
            ..AlignParams::default()
        };
        let right = normal_of(&h, 200, 0.004, 0.004, 3);
        let optimistic = normal_of(&h, 200, 0.004, 0.001, 3);
        let ur = uncertainty(&h, &right, 0.0, 0.0, &p).expect("sigma");
        let uo = uncertainty(&h, &optimistic, 0.0, 0.0, &p).expect("sigma");
        assert!((ur.variance_factor - 1.0).abs() < 0.3, "{ur:?}");
        assert!((uo.variance_factor / 16.0 - 1.0).abs() < 0.3, "{uo:?}");
        assert!((uo.height / ur.height - 1.0).abs() < 0.01);
        assert!((uo.position / ur.position - 1.0).abs() < 0.01);
        assert!(uncertainty(&h, &normal_of(&h, 2, 0.004, 0.004, 3), 0.0, 0.0, &p).is_none());
    }

    #[test]
    fn the_gate_names_the_first_unmet_condition() {
        let p = AlignParams::default();
        let u = Uncertainty3 {
            rotation: 0.001,
            position: 0.01,
            height: 0.005,
            heading: 0.001,
            vertical: 0.0,
            evidence_vertical: 0.0,
            variance_factor: 1.0,
        };
        let ok = Evidence {
            distinct_turns: 3,
            handedness_undecided: false,
        };
        assert_eq!(judge(Some(u), ok, &p).reason, None);
        assert_eq!(judge(None, ok, &p).reason, Some(ConfirmReason::TooFewPairs));
        let one_arc = Evidence {
            distinct_turns: 1,
            ..ok
        };
        assert_eq!(
            judge(Some(u), one_arc, &p).reason,
            Some(ConfirmReason::TooFewDistinctTurns)
        );
        let tall = Uncertainty3 { height: 0.04, ..u };
        assert_eq!(
            judge(Some(tall), ok, &p).reason,
            Some(ConfirmReason::HeightSigma)
        );
        let nan = Uncertainty3 {
            rotation: f64::NAN,
            ..u
        };
        assert_eq!(
            judge(Some(nan), ok, &p).reason,
            Some(ConfirmReason::RotationSigma)
        );
    }

    #[test]
    fn vertical_sigma_needs_measurements() {
        assert!(vertical_sigma(0.0, 2, 10).is_none());
        let s = vertical_sigma(1e-4 * 99.0, 100, 10).expect("sigma");
        assert!((s - (1e-4f64 / 21.0).sqrt()).abs() < 1e-9);
    }
}
