//! A hypothesis' motion-cue pairs kept with the vertical each was measured
//! under, so that its normal equations follow its vertical.
//!
//! Each pair's floor translation `w` (eq. 3) is measured in the top-down
//! view of the `R_g` the hypothesis had at that keyframe. That `R_g` is a
//! running mean that keeps converging for tens of keyframes (its first
//! measurements can be tenths of a degree off), and a top-down view tilted
//! by `delta` scales `w` and shifts the turn's apparent centre: evidence
//! gathered early biased the height by `2 d delta` and the camera position
//! along its optical axis by about twice that, long after the vertical
//! itself was right (the 100-draw sweep: 2-3 cm of position in draws 24 and
//! 87, outside the reported 3 sigma). So each pair is kept with the
//! derivative of its `w` with the vertical (two tilts of the top-down view,
//! [`super::ransac::floor_tilt_jacobian`]) and the normal equations are
//! rebuilt from the pairs re-expressed, to first order, under the current
//! vertical (docs/design.md §6.8). The oldest pairs beyond [`MAX_CUES`]
//! are folded into a fixed base at their latest correction.

use super::extrinsic::rot2;
use super::similarity::MotionCueNormal;
use nalgebra::{Matrix2, Matrix3, Rotation3, Vector2, Vector3};
use std::collections::VecDeque;

/// Pairs kept individually; older ones are folded into the base (their
/// correction then stops following the vertical).
pub const MAX_CUES: usize = 400;

/// The largest tilt (rad) a pair's first-order correction follows: 0.5 deg.
/// The floor motion is not linear in the tilt far beyond it (0.3 deg leaves
/// 0.01-0.3 % of `w` after the correction, `ransac::tests`; the error grows
/// with the square), and a vertical that moved further than this since a
/// pair was measured (a hypothesis born under a vertical degrees off, after
/// a knock) would be corrected with garbage. The rest of the tilt is left
/// uncorrected and counted in [`CueHistory::uncorrected_offset`].
pub const MAX_LINEAR_TILT: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// One supported pair's motion cue and what it was measured under.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredCue {
    /// The LiDAR's turn in the world frame (rad).
    pub theta: f64,
    /// The LiDAR's translation in the world frame (m).
    pub t: Vector2<f64>,
    /// The floor's above-view translation, in the top-down view of `r_g`.
    pub w: Vector2<f64>,
    /// `dw / d(tilt_x, tilt_y)`: the change of `w` per radian of rotation
    /// of the top-down view about its x and y axes (`R_g' = R(tilt) R_g`).
    pub jacobian: Matrix2<f64>,
    /// The equation's weight (1/m^2).
    pub weight: f64,
    /// The `R_g` it was measured under.
    pub r_g: Matrix3<f64>,
    /// [`CueHistory::heading`] when it was measured.
    pub heading: f64,
}

/// The base (evidence that no longer follows the vertical) and the kept
/// pairs of one hypothesis.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CueHistory {
    base: MotionCueNormal,
    /// Sum of the unit verticals the base's pairs were measured under.
    base_up: Vector3<f64>,
    cues: VecDeque<StoredCue>,
    /// Sum of the heading turns of the above-view axes since the start
    /// ([`MotionCueNormal::rotate_heading`]).
    heading: f64,
}

/// The unit vertical of an `R_g` in the camera frame (its third row).
pub fn vertical_of(r_g: &Matrix3<f64>) -> Vector3<f64> {
    let v = r_g.row(2).transpose();
    v / v.norm().max(1e-12)
}

/// The tilt (rad, about the top-down view's x and y axes) that turns the
/// view of `from` into that of `to` (`to = R(tilt) from`, the rotation about
/// the vertical left out: the heading is followed separately); `None` when
/// one is a rotation and the other a reflection.
fn tilt_between(from: &Matrix3<f64>, to: &Matrix3<f64>) -> Option<Vector2<f64>> {
    if (from.determinant() > 0.0) != (to.determinant() > 0.0) {
        return None;
    }
    let rel = Rotation3::from_matrix_unchecked(to * from.transpose()).scaled_axis();
    Some(Vector2::new(rel.x, rel.y))
}

impl CueHistory {
    /// A history whose base is `base`, measured under `r_g`.
    pub fn new(base: MotionCueNormal, r_g: &Matrix3<f64>) -> Self {
        Self {
            base_up: vertical_of(r_g) * base.pairs as f64,
            base,
            cues: VecDeque::new(),
            heading: 0.0,
        }
    }

    /// The above-view axes turned so that `s' = s R_alpha`.
    pub fn rotate_heading(&mut self, alpha: f64) {
        self.base.rotate_heading(alpha);
        self.heading += alpha;
    }

    /// Adds a pair measured now; folds the oldest beyond [`MAX_CUES`] into
    /// the base at its correction under `r_g_now`.
    pub fn push(&mut self, cue: StoredCue, r_g_now: &Matrix3<f64>) {
        self.cues.push_back(cue);
        while self.cues.len() > MAX_CUES {
            if let Some(old) = self.cues.pop_front() {
                let w = self.corrected(&old, r_g_now);
                self.base.add(old.theta, &old.t, &w, old.weight);
                self.base_up += vertical_of(r_g_now);
            }
        }
    }

    /// `w` of `cue` re-expressed under `r_g_now`: its first-order change
    /// with the tilt between the two top-down views, then turned into the
    /// current above-view axes (`w' = R_-alpha w`, as `s' w' = s w`).
    fn corrected(&self, cue: &StoredCue, r_g_now: &Matrix3<f64>) -> Vector2<f64> {
        let w = match tilt_between(&cue.r_g, r_g_now) {
            Some(tilt) => {
                let n = tilt.norm();
                let followed = if n > MAX_LINEAR_TILT {
                    tilt * (MAX_LINEAR_TILT / n)
                } else {
                    tilt
                };
                cue.w + cue.jacobian * followed
            }
            None => cue.w,
        };
        rot2(-(self.heading - cue.heading)) * w
    }

    /// The normal equations of all its evidence under `r_g_now`.
    pub fn normal(&self, r_g_now: &Matrix3<f64>) -> MotionCueNormal {
        let mut n = self.base;
        for c in &self.cues {
            let w = self.corrected(c, r_g_now);
            n.add(c.theta, &c.t, &w, c.weight);
        }
        n
    }

    /// The heading accumulator a pair measured now is stamped with.
    pub fn heading(&self) -> f64 {
        self.heading
    }

    /// The angle (rad) between `r_g_now`'s vertical and the mean vertical
    /// of the base's pairs, times the base's share of all pairs: the
    /// uncorrected part of the evidence's vertical error (0 without a base).
    pub fn uncorrected_offset(&self, r_g_now: &Matrix3<f64>) -> f64 {
        let total = self.base.pairs + self.cues.len();
        if total == 0 {
            return 0.0;
        }
        let norm = self.base_up.norm();
        let base = if norm < 1e-9 {
            0.0
        } else {
            let up = vertical_of(r_g_now);
            (self.base_up.dot(&up) / norm).clamp(-1.0, 1.0).acos() * self.base.pairs as f64
        };
        // A kept pair whose vertical moved beyond the linear range, or whose
        // `R_g` has the other sign (never corrected), leaves the rest.
        let kept: f64 = self
            .cues
            .iter()
            .map(|c| match tilt_between(&c.r_g, r_g_now) {
                Some(t) => (t.norm() - MAX_LINEAR_TILT).max(0.0),
                None => vertical_of(&c.r_g)
                    .dot(&vertical_of(r_g_now))
                    .clamp(-1.0, 1.0)
                    .acos(),
            })
            .sum();
        (base + kept) / total as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cue(w: Vector2<f64>, j: Matrix2<f64>, r_g: Matrix3<f64>, heading: f64) -> StoredCue {
        StoredCue {
            theta: 0.3,
            t: Vector2::new(0.1, 0.05),
            w,
            jacobian: j,
            weight: 1.0,
            r_g,
            heading,
        }
    }

    #[test]
    fn unchanged_vertical_rebuilds_the_same_normal() {
        let r_g = Matrix3::identity();
        let mut h = CueHistory::new(MotionCueNormal::default(), &r_g);
        let mut direct = MotionCueNormal::default();
        for k in 0..5 {
            let w = Vector2::new(0.1 * k as f64, -0.02);
            h.push(cue(w, Matrix2::new(1.0, 2.0, 3.0, 4.0), r_g, 0.0), &r_g);
            direct.add(0.3, &Vector2::new(0.1, 0.05), &w, 1.0);
        }
        let n = h.normal(&r_g);
        assert!((n.n - direct.n).norm() < 1e-12);
        assert!((n.b - direct.b).norm() < 1e-12);
        assert_eq!(n.pairs, 5);
    }

    #[test]
    fn a_tilt_moves_w_by_its_jacobian() {
        let r_g = Matrix3::identity();
        let mut h = CueHistory::new(MotionCueNormal::default(), &r_g);
        let j = Matrix2::new(0.5, 0.0, 0.0, -0.25);
        h.push(cue(Vector2::new(0.2, 0.1), j, r_g, 0.0), &r_g);
        let now = *Rotation3::new(Vector3::new(0.002, -0.004, 0.0)).matrix();
        let w = h.corrected(&h.cues[0], &now);
        assert!(
            (w - Vector2::new(0.2 + 0.001, 0.1 + 0.001)).norm() < 1e-6,
            "{w}"
        );
        // A heading turn of the axes turns w back by it.
        h.rotate_heading(0.1);
        let w = h.corrected(&h.cues[0], &r_g);
        assert!((w - rot2(-0.1) * Vector2::new(0.2, 0.1)).norm() < 1e-12);
    }

    #[test]
    fn a_tilt_beyond_the_linear_range_is_followed_only_up_to_it() {
        let r_g = Matrix3::identity();
        let mut h = CueHistory::new(MotionCueNormal::default(), &r_g);
        let j = Matrix2::new(1.0, 0.0, 0.0, 1.0);
        h.push(cue(Vector2::new(0.2, 0.1), j, r_g, 0.0), &r_g);
        let far = 3.0 * MAX_LINEAR_TILT;
        let now = *Rotation3::new(Vector3::new(far, 0.0, 0.0)).matrix();
        let w = h.corrected(&h.cues[0], &now);
        assert!((w.x - (0.2 + MAX_LINEAR_TILT)).abs() < 1e-9, "{w}");
        let off = h.uncorrected_offset(&now);
        assert!((off - 2.0 * MAX_LINEAR_TILT).abs() < 1e-9, "{off}");
    }

    #[test]
    fn old_pairs_fold_into_the_base() {
        let r_g = Matrix3::identity();
        let mut h = CueHistory::new(MotionCueNormal::default(), &r_g);
        for _ in 0..MAX_CUES + 3 {
            h.push(
                cue(Vector2::new(0.1, 0.0), Matrix2::zeros(), r_g, 0.0),
                &r_g,
            );
        }
        assert_eq!(h.cues.len(), MAX_CUES);
        assert_eq!(h.normal(&r_g).pairs, MAX_CUES + 3);
        assert_eq!(h.uncorrected_offset(&r_g), 0.0);
        let tilted = *Rotation3::new(Vector3::new(0.005, 0.0, 0.0)).matrix();
        let off = h.uncorrected_offset(&tilted);
        let expect = 0.005 * 3.0 / (MAX_CUES + 3) as f64;
        assert!((off - expect).abs() < 1e-6, "{off}");
    }
}
