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
use super::similarity::{split_rows, MotionCueNormal};
use nalgebra::{Matrix2, Matrix3, Rotation3, Vector2, Vector3, Vector4};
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

/// Chained pairs needed before their residuals' correlation is used.
pub const MIN_CHAIN_PRODUCTS: usize = 10;
/// The correlation used is the estimate's one-sided upper bound (towards
/// zero) this many standard errors (`1 / sqrt(products)`) above it.
pub const CORRELATION_CONFIDENCE_Z: f64 = 1.645;
/// The strongest correlation used: -0.5 would be consecutive steps of
/// poses whose errors are all independent, where the whitening degenerates.
pub const MAX_NEGATIVE_CORRELATION: f64 = 0.45;

/// One supported pair's motion cue and what it was measured under.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredCue {
    /// The pair's later keyframe counter: a cue whose counter follows the
    /// previous cue's shares its earlier keyframe with that cue's later one
    /// (a chain, see [`CueHistory::normal`]).
    pub index: u64,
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

/// A pair's two standardised equations (row, right-hand side), along and
/// across its translation ([`split_rows`]).
type Rows = [(Vector4<f64>, f64); 2];

/// One pair's equations and its pair counter.
type ChainEq = (u64, Rows);

/// The previous pair's whitened equations in a chain
/// ([`CueHistory::normal`]).
#[derive(Clone, Copy)]
struct Whitened {
    /// Its pair counter.
    index: u64,
    /// Its whitened equations.
    rows: Rows,
    /// Its Cholesky factor's diagonal, per direction.
    factor: [f64; 2],
}

/// The lag-1 sums of the standardised residuals of chained pairs (along
/// and across their translations): what the correlation of consecutive
/// pairs' errors is estimated from ([`CueHistory::normal`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChainSums {
    /// `sum r_i r_{i+1}` over chained pairs, per direction.
    pub s01: [f64; 2],
    /// `sum (r_i^2 + r_{i+1}^2) / 2` over the same, per direction.
    pub s00: [f64; 2],
    /// Chained pairs counted.
    pub count: usize,
}

impl ChainSums {
    /// Adds another's products.
    pub fn merge(&mut self, other: &ChainSums) {
        for k in 0..2 {
            self.s01[k] += other.s01[k];
            self.s00[k] += other.s00[k];
        }
        self.count += other.count;
    }

    /// The correlation to use, per direction: 0 with fewer than
    /// [`MIN_CHAIN_PRODUCTS`] products or a non-negative bound, else the
    /// estimate's upper bound ([`CORRELATION_CONFIDENCE_Z`] standard errors
    /// towards zero) clamped to `-MAX_NEGATIVE_CORRELATION`.
    pub fn correlation(&self) -> [f64; 2] {
        let mut rho = [0.0; 2];
        if self.count < MIN_CHAIN_PRODUCTS {
            return rho;
        }
        for (k, r) in rho.iter_mut().enumerate() {
            if self.s00[k] <= 0.0 || !self.s01[k].is_finite() {
                continue;
            }
            let bound =
                self.s01[k] / self.s00[k] + CORRELATION_CONFIDENCE_Z / (self.count as f64).sqrt();
            if bound < 0.0 {
                *r = bound.max(-MAX_NEGATIVE_CORRELATION);
            }
        }
        rho
    }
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

    /// Its kept pairs' standardised equations under `r_g_now`, in order,
    /// from the `skip`-th.
    fn equations(&self, r_g_now: &Matrix3<f64>, skip: usize) -> Vec<ChainEq> {
        self.cues
            .iter()
            .skip(skip)
            .map(|c| {
                let w = self.corrected(c, r_g_now);
                (c.index, split_rows(c.theta, &c.t, &w, c.weight))
            })
            .collect()
    }

    /// The lag-1 sums of its chained pairs' standardised residuals at `x0`
    /// under `r_g_now` ([`ChainSums`]), of the products whose later pair's
    /// counter is above `after` (what was not counted yet).
    pub fn chain_sums(&self, r_g_now: &Matrix3<f64>, x0: &Vector4<f64>, after: u64) -> ChainSums {
        let mut sums = ChainSums::default();
        // From the newest pair already counted (the first new product's
        // earlier pair; pairs are kept in the order of their counters):
        // only what is new is built.
        let from = self
            .cues
            .iter()
            .rposition(|c| c.index <= after)
            .unwrap_or(0);
        for pair in self.equations(r_g_now, from).windows(2) {
            let (a, b) = (&pair[0], &pair[1]);
            if a.0.checked_add(1) != Some(b.0) || b.0 <= after {
                continue;
            }
            for k in 0..2 {
                let ra = a.1[k].0.dot(x0) - a.1[k].1;
                let rb = b.1[k].0.dot(x0) - b.1[k].1;
                sums.s01[k] += ra * rb;
                sums.s00[k] += 0.5 * (ra * ra + rb * rb);
            }
            sums.count += 1;
        }
        sums
    }

    /// The normal equations of all its evidence under `r_g_now`, with
    /// consecutive pairs decorrelated by `rho` (along, across their
    /// translations; [`ChainSums::correlation`]): generalised least squares.
    ///
    /// The LiDAR's motion of a pair is the difference of two keyframe
    /// poses, so two consecutive pairs share the error of their common
    /// keyframe and their errors are negatively correlated
    /// (docs/design.md §6.8). Taken as independent, a run of short steps claims the
    /// heading no better than its noisiest step allows, while the steps'
    /// errors cancel in the fit. The camera's error of each pair is its
    /// own, so where it dominates the residuals show no correlation and
    /// `rho` is 0: the equations are then exactly the independent ones.
    /// Each chain (pairs whose counters follow each other) is whitened by
    /// the Cholesky factor of its tridiagonal correlation, one scalar
    /// recursion per direction.
    pub fn normal(&self, r_g_now: &Matrix3<f64>, rho: [f64; 2]) -> MotionCueNormal {
        let mut n = self.base;
        let mut prev: Option<Whitened> = None;
        for (index, rows) in self.equations(r_g_now, 0) {
            let chained = prev.filter(|p| p.index.checked_add(1) == Some(index));
            let mut z = rows;
            let mut l = [1.0; 2];
            if let Some(p) = chained {
                for k in 0..2 {
                    let m = rho[k] / p.factor[k];
                    l[k] = (1.0 - m * m).max(1e-6).sqrt();
                    z[k] = (
                        (rows[k].0 - p.rows[k].0 * m) / l[k],
                        (rows[k].1 - p.rows[k].1 * m) / l[k],
                    );
                }
            }
            n.add_rows(&z[0], &z[1]);
            prev = Some(Whitened {
                index,
                rows: z,
                factor: l,
            });
        }
        n
    }

    /// The counter of its newest kept pair (0 without one).
    pub fn last_index(&self) -> u64 {
        self.cues.back().map_or(0, |c| c.index)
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
            index: 0,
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
        let n = h.normal(&r_g, [0.0; 2]);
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
        assert_eq!(h.normal(&r_g, [0.0; 2]).pairs, MAX_CUES + 3);
        assert_eq!(h.uncorrected_offset(&r_g), 0.0);
        let tilted = *Rotation3::new(Vector3::new(0.005, 0.0, 0.0)).matrix();
        let off = h.uncorrected_offset(&tilted);
        let expect = 0.005 * 3.0 / (MAX_CUES + 3) as f64;
        assert!((off - expect).abs() < 1e-6, "{off}");
    }

    /// A chain of `n` pairs (mostly straight, some turning) whose LiDAR
    /// motions are differences of keyframe poses with independent errors
    /// of `pose_sd` (m), under the similarity `d = 1`, `phi = 0.3` and the
    /// offset `(0.1, -0.2)`; `gap` breaks the chain before that pair.
    fn pose_error_chain(n: usize, pose_sd: f64, seed: u64, gap: Option<usize>) -> CueHistory {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let r_g = Matrix3::identity();
        let s = rot2(0.3);
        let o = Vector2::new(0.1, -0.2);
        let poses: Vec<Vector2<f64>> = (0..=n)
            .map(|_| {
                // Uniform with the given standard deviation.
                let u = |r: &mut rand_chacha::ChaCha8Rng| (r.random::<f64>() - 0.5) * 12f64.sqrt();
                Vector2::new(u(&mut rng), u(&mut rng)) * pose_sd
            })
            .collect();
        let mut h = CueHistory::new(MotionCueNormal::default(), &r_g);
        for k in 0..n {
            let t_true = Vector2::new(0.08, if k % 7 == 3 { 0.05 } else { 0.0 });
            let theta = if k % 5 == 2 { 0.15 } else { 0.0 };
            // Eq. 3: s w = t + (R - I) o.
            let w = s.transpose() * (t_true + (rot2(theta) - Matrix2::identity()) * o);
            let skip = u64::from(gap.is_some_and(|g| k >= g));
            h.push(
                StoredCue {
                    index: k as u64 + 1 + skip,
                    t: t_true + poses[k + 1] - poses[k],
                    theta,
                    weight: 1.0 / 0.005f64.powi(2),
                    ..cue(w, Matrix2::zeros(), r_g, 0.0)
                },
                &r_g,
            );
        }
        h
    }

    /// The heading's standard deviation (rad) and error of the solved
    /// normal equations.
    fn heading_sd_and_error(n: &MotionCueNormal) -> (f64, f64) {
        let x0 = Vector4::new(0.3f64.cos(), 0.3f64.sin(), 0.1, -0.2);
        let (d, phi, o) = n.solve(&x0, 1.0).expect("solves");
        let x = Vector4::new(d * phi.cos(), d * phi.sin(), o.x, o.y);
        let (c, _) = n.covariance(&x, 2.326, 0.01).expect("covariance");
        let jp = Vector2::new(-x.y / (d * d), x.x / (d * d));
        let cab = c.fixed_view::<2, 2>(0, 0).into_owned();
        ((jp.transpose() * cab * jp)[(0, 0)].sqrt(), phi - 0.3)
    }

    #[test]
    fn pose_errors_shared_by_consecutive_pairs_are_decorrelated() {
        let r_g = Matrix3::identity();
        let (mut sd0, mut sd1, mut err0, mut err1) = (0.0, 0.0, 0.0, 0.0);
        let mut corr = [0.0; 2];
        for seed in 0..20 {
            let h = pose_error_chain(30, 0.0006, seed, None);
            let x0 = Vector4::new(0.3f64.cos(), 0.3f64.sin(), 0.1, -0.2);
            let sums = h.chain_sums(&r_g, &x0, 0);
            assert_eq!(sums.count, 29);
            for (c, (s01, s00)) in corr.iter_mut().zip(sums.s01.iter().zip(&sums.s00)) {
                *c += s01 / s00 / 20.0;
            }
            let (s0, e0) = heading_sd_and_error(&h.normal(&r_g, [0.0; 2]));
            let (s1, e1) = heading_sd_and_error(&h.normal(&r_g, [-0.45; 2]));
            sd0 += s0;
            sd1 += s1;
            err0 += e0 * e0;
            err1 += e1 * e1;
        }
        // The residuals are the poses' differences: lag-1 correlation
        // about -0.5 along and across the track.
        assert!(corr.iter().all(|c| *c < -0.35 && *c > -0.6), "{corr:?}");
        // Decorrelated, the claimed heading uncertainty shrinks, and the
        // heading's true error with it, by more.
        assert!(sd1 < 0.75 * sd0, "{sd1} vs {sd0}");
        assert!(err1 < err0, "{err1} vs {err0}");
        // And it stays honest: the rms error within the mean claimed sd.
        assert!((err1 / 20.0).sqrt() < sd1 / 20.0, "{err1} {sd1}");
    }

    #[test]
    fn a_gap_breaks_the_chain_and_no_correlation_leaves_the_independent_fit() {
        let r_g = Matrix3::identity();
        let x0 = Vector4::new(0.3f64.cos(), 0.3f64.sin(), 0.1, -0.2);
        let h = pose_error_chain(12, 0.0006, 1, Some(6));
        assert_eq!(h.chain_sums(&r_g, &x0, 0).count, 10);
        assert_eq!(h.chain_sums(&r_g, &x0, 9).count, 4);
        let mut direct = MotionCueNormal::default();
        for c in &h.cues {
            direct.add(c.theta, &c.t, &c.w, c.weight);
        }
        let n = h.normal(&r_g, [0.0; 2]);
        assert!((n.n - direct.n).norm() <= 1e-9 * direct.n.norm());
        assert!((n.b - direct.b).norm() <= 1e-9 * direct.b.norm());
    }

    #[test]
    fn the_correlation_is_used_only_when_the_data_bound_it_below_zero() {
        let sums = |s01: f64, count: usize| ChainSums {
            s01: [s01 * count as f64; 2],
            s00: [count as f64; 2],
            count,
        };
        // Too few products, or a bound above zero: none.
        assert_eq!(sums(-0.5, MIN_CHAIN_PRODUCTS - 1).correlation(), [0.0; 2]);
        assert_eq!(sums(-0.3, 16).correlation(), [0.0; 2]);
        assert_eq!(sums(0.2, 400).correlation(), [0.0; 2]);
        // Many products: the bound, never beyond the clamp.
        let r = sums(-0.4, 400).correlation();
        assert!((r[0] - (-0.4 + CORRELATION_CONFIDENCE_Z / 20.0)).abs() < 1e-12);
        assert_eq!(
            sums(-0.9, 10_000).correlation(),
            [-MAX_NEGATIVE_CORRELATION; 2]
        );
    }
}
