//! The 2D similarity `p^d = delta R_phi p^s + t`: the paper's two-point solver
//! (eq. 2) and a linear least-squares form over many keyframe pairs.

use super::extrinsic::rot2;
use nalgebra::{Matrix4, Vector2, Vector4};
use serde::{Deserialize, Serialize};

/// A 2D similarity `p^d = scale R(angle) p^s + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Similarity2 {
    /// Scale `delta` (> 0).
    pub scale: f64,
    /// Rotation angle `phi` (rad).
    pub angle: f64,
    /// Translation.
    pub t: Vector2<f64>,
}

/// Why a minimal similarity could not be formed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SimilarityError {
    /// The two source points (or destination points) coincide.
    #[error("degenerate point pair: source separation {source_sep:.3e}, destination separation {dest_sep:.3e}")]
    Degenerate {
        /// |p^s_1 - p^s_2|.
        source_sep: f64,
        /// |p^d_1 - p^d_2|.
        dest_sep: f64,
    },
    /// The normal equations are singular (no pair with rotation, or all equal).
    #[error("singular least-squares similarity (smallest eigenvalue {0:.3e})")]
    Singular(f64),
}

impl Similarity2 {
    /// Applies the similarity.
    pub fn apply(&self, p: &Vector2<f64>) -> Vector2<f64> {
        rot2(self.angle) * p * self.scale + self.t
    }

    /// Eq. 2: the similarity from two correspondences `(p^s_k, p^d_k)`.
    pub fn from_two_points(
        s1: &Vector2<f64>,
        s2: &Vector2<f64>,
        d1: &Vector2<f64>,
        d2: &Vector2<f64>,
        min_sep: f64,
    ) -> Result<Self, SimilarityError> {
        let ds = s1 - s2;
        let dd = d1 - d2;
        let (ns, nd) = (ds.norm(), dd.norm());
        if ns < 1e-12 || nd < min_sep.max(1e-12) {
            return Err(SimilarityError::Degenerate {
                source_sep: ns,
                dest_sep: nd,
            });
        }
        let scale = nd / ns;
        let angle = crate::geometry::wrap_angle(dd.y.atan2(dd.x) - ds.y.atan2(ds.x));
        let mean_s = (s1 + s2) * 0.5;
        let mean_d = (d1 + d2) * 0.5;
        let t = mean_d - rot2(angle) * mean_s * scale;
        Ok(Self { scale, angle, t })
    }
}

/// Accumulated normal equations of the motion-cue constraint of a keyframe
/// pair, linear in `x = (a, b, o_x, o_y)` with `s = d R_phi = [[a,-b],[b,a]]`:
/// `s w - (R - I) o = t` (eq. 3 rearranged: the floor's above-view translation
/// `w = q_j - R q_i` scaled into the world equals the camera's displacement).
/// Unlike eq. 4-5 it needs no `(I - R)^-1`, so pairs that barely rotate add
/// their (scale and heading) information without blowing up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionCueNormal {
    /// `sum A^T W A`.
    pub n: Matrix4<f64>,
    /// `sum A^T W t`.
    pub b: Vector4<f64>,
    /// Number of pairs accumulated.
    pub pairs: usize,
    /// `sum t^T W t`: with `n` and `b` it gives the weighted residual sum of
    /// squares of any solution (`x^T n x - 2 b^T x + c`), hence the
    /// a-posteriori variance factor of the fit ([`Self::covariance`]).
    /// Evidence saved before it existed has none: see
    /// [`Self::assume_unit_variance_factor`].
    #[serde(default)]
    pub c: f64,
    /// The share of `n` from each pair's equation along its translation
    /// (the pair's two rows turned into the directions along and across
    /// `t`; the across share is `n - n_along`): the two kinds of residual
    /// get their own variance factor ([`Self::covariance`]). Evidence saved
    /// before it existed has zeros: one factor for all.
    #[serde(default = "Matrix4::zeros")]
    pub n_along: Matrix4<f64>,
    /// The along share of `b`.
    #[serde(default = "Vector4::zeros")]
    pub b_along: Vector4<f64>,
    /// The along share of `c`.
    #[serde(default)]
    pub c_along: f64,
}

/// One pair's two equations (eq. 3 rearranged, `row . x = rhs`), along
/// and across its translation `t` (the directions `u = t / |t|` and its
/// perpendicular), each multiplied by `sqrt(weight)`: standardised, so
/// that with a right noise model each has unit variance.
pub fn split_rows(
    theta: f64,
    t: &Vector2<f64>,
    w: &Vector2<f64>,
    weight: f64,
) -> [(Vector4<f64>, f64); 2] {
    let (s, c) = theta.sin_cos();
    let rows = [
        Vector4::new(w.x, -w.y, -(c - 1.0), s),
        Vector4::new(w.y, w.x, -s, -(c - 1.0)),
    ];
    let u = t.try_normalize(1e-9).unwrap_or_else(Vector2::x);
    let sw = weight.max(0.0).sqrt();
    let along = (rows[0] * u.x + rows[1] * u.y) * sw;
    let across = (rows[1] * u.x - rows[0] * u.y) * sw;
    [(along, t.norm() * sw), (across, 0.0)]
}

/// The chi-square distribution's quantile `z` standard deviations below
/// its mean for `dof` degrees of freedom (Wilson-Hilferty: `dof (1 - 2/(9
/// dof) - z sqrt(2/(9 dof)))^3`), bounded below by `1e-3` so that a factor
/// divided by it stays finite. For `z = 1.645` it is the 5 % quantile
/// (within 2 % from 10 degrees of freedom; below the exact quantile, hence
/// more cautious, for fewer).
pub fn chi2_lower_quantile(dof: f64, z: f64) -> f64 {
    let k = dof.max(0.5);
    let c = 2.0 / (9.0 * k);
    let q = 1.0 - c - z * c.sqrt();
    (k * q.max(0.0).powi(3)).max(1e-3)
}

impl Default for MotionCueNormal {
    fn default() -> Self {
        Self {
            n: Matrix4::zeros(),
            b: Vector4::zeros(),
            pairs: 0,
            c: 0.0,
            n_along: Matrix4::zeros(),
            b_along: Vector4::zeros(),
            c_along: 0.0,
        }
    }
}

impl MotionCueNormal {
    /// Adds one pair: world-frame rotation angle `theta`, translation `t`,
    /// measured above-view floor translation `w`, weight `weight` (1/m^2).
    pub fn add(&mut self, theta: f64, t: &Vector2<f64>, w: &Vector2<f64>, weight: f64) {
        let [along, across] = split_rows(theta, t, w, weight);
        self.add_rows(&along, &across);
    }

    /// Adds one pair's two standardised equations ([`split_rows`], or
    /// their decorrelated combination with the previous pair's, see
    /// `cue_history`): along and across its translation.
    pub fn add_rows(&mut self, along: &(Vector4<f64>, f64), across: &(Vector4<f64>, f64)) {
        for (row, rhs) in [along, across] {
            self.n += row * row.transpose();
            self.b += row * *rhs;
            self.c += rhs * rhs;
        }
        // The equation along the translation: the LiDAR's error along its
        // motion (scale, the odometry's along-track slip) differs from its
        // error across it, and only the latter moves the heading.
        let (row, rhs) = along;
        self.n_along += row * row.transpose();
        self.b_along += row * *rhs;
        self.c_along += rhs * rhs;
        self.pairs += 1;
    }

    /// Merges another accumulator (same parametrisation).
    pub fn merge(&mut self, other: &MotionCueNormal) {
        self.n += other.n;
        self.b += other.b;
        self.c += other.c;
        self.n_along += other.n_along;
        self.b_along += other.b_along;
        self.c_along += other.c_along;
        self.pairs += other.pairs;
    }

    /// Scales the accumulated information by `f` (0..1), keeping the
    /// solution: fewer pairs' worth of the same evidence.
    pub fn scale(&mut self, f: f64) {
        self.n *= f;
        self.b *= f;
        self.c *= f;
        self.n_along *= f;
        self.b_along *= f;
        self.c_along *= f;
    }

    /// Weighted residual sum of squares of the solution `x` (>= 0).
    pub fn residual(&self, x: &Vector4<f64>) -> f64 {
        ((x.transpose() * self.n * x)[(0, 0)] - 2.0 * self.b.dot(x) + self.c).max(0.0)
    }

    /// The along-translation share of [`Self::residual`] (>= 0).
    fn residual_along(&self, x: &Vector4<f64>) -> f64 {
        ((x.transpose() * self.n_along * x)[(0, 0)] - 2.0 * self.b_along.dot(x) + self.c_along)
            .max(0.0)
    }

    /// For evidence without `c` (saved before it existed): sets `c` so that
    /// the residual at `x` is what the noise model expects (variance factor
    /// 1 over its `2 pairs - 4` degrees of freedom).
    pub fn assume_unit_variance_factor(&mut self, x: &Vector4<f64>) {
        let dof = (2.0 * self.pairs as f64 - 4.0).max(0.0);
        let r0 = (x.transpose() * self.n * x)[(0, 0)] - 2.0 * self.b.dot(x);
        self.c = dof - r0;
        // No split either: one factor.
        self.n_along = Matrix4::zeros();
        self.b_along = Vector4::zeros();
        self.c_along = 0.0;
    }

    /// Covariance of the solution `x = (a, b, o_x, o_y)`: the information
    /// of the equations along the pairs' translations and of those across
    /// them, each scaled by its own a-posteriori variance factor
    /// (variance components: the LiDAR's along-track error is not its
    /// cross-track error, and only the latter moves the heading), inverted.
    /// So the uncertainty follows the residuals when the weights' noise
    /// model (the LiDAR's translation noise, the floor's `w` variance) is
    /// off in either direction.
    ///
    /// Each factor is the one-sided upper confidence bound of the residual
    /// variance, `s_g^2 = rss_g / chi2_lower(dof_g)` with `dof_g = pairs -
    /// 2` (`2 pairs - 4` without the split), the chi-square quantile at
    /// `z` standard deviations below its mean ([`chi2_lower_quantile`]):
    /// a fit of few pairs cannot claim a small residual by chance, and a fit
    /// of many converges to `rss / dof` whatever the noise model said (a
    /// prior at the model's `s^2 = 1` kept the gate about 2x too cautious
    /// where the model is pessimistic). `floor` bounds each factor below
    /// (exact synthetic data). Evidence without the split gets one factor.
    /// Returns the covariance and the larger factor; `None` with fewer than
    /// three pairs or a singular information matrix.
    pub fn covariance(&self, x: &Vector4<f64>, z: f64, floor: f64) -> Option<(Matrix4<f64>, f64)> {
        if self.pairs < 3 {
            return None;
        }
        let scale = self.n.amax();
        if scale.is_nan() || scale <= 0.0 {
            return None;
        }
        let floor = floor.max(0.0);
        let factor = |rss: f64, dof: f64| (rss / chi2_lower_quantile(dof, z)).max(floor);
        let split = self.n_along.amax() > 0.0;
        let (info, s2max) = if split {
            let dof = self.pairs as f64 - 2.0;
            let ra = self.residual_along(x);
            let rc = (self.residual(x) - ra).max(0.0);
            let sa = factor(ra, dof);
            let sc = factor(rc, dof);
            let n_across = self.n - self.n_along;
            (self.n_along / sa + n_across / sc, sa.max(sc))
        } else {
            let dof = 2.0 * self.pairs as f64 - 4.0;
            let s2 = factor(self.residual(x), dof);
            (self.n / s2, s2)
        };
        if !s2max.is_finite() || s2max <= 0.0 {
            return None;
        }
        let info = (info + info.transpose()) * 0.5;
        let iscale = info.amax();
        let min_ev = info.symmetric_eigenvalues().min();
        if iscale.is_nan() || iscale <= 0.0 || min_ev <= 1e-12 * iscale {
            return None;
        }
        let inv = info.cholesky()?.inverse();
        Some((inv, s2max))
    }

    /// Re-expresses the accumulator after the above-view axes turned so that
    /// `s' = s R_alpha` (see `Hypothesis::with_r_g`).
    pub fn rotate_heading(&mut self, alpha: f64) {
        let r = rot2(alpha);
        let mut t = Matrix4::identity();
        t.fixed_view_mut::<2, 2>(0, 0).copy_from(&r);
        self.n = t * self.n * t.transpose();
        self.b = t * self.b;
        self.n_along = t * self.n_along * t.transpose();
        self.b_along = t * self.b_along;
    }

    /// Smallest eigenvalue of the normal matrix (conditioning).
    pub fn min_eigenvalue(&self) -> f64 {
        self.n.symmetric_eigenvalues().min()
    }

    /// Solves with a Tikhonov prior `prior_weight |x - x0|^2`: returns
    /// `(d, phi, o)`.
    pub fn solve(
        &self,
        x0: &Vector4<f64>,
        prior_weight: f64,
    ) -> Result<(f64, f64, Vector2<f64>), SimilarityError> {
        let n = self.n + Matrix4::identity() * prior_weight;
        let b = self.b + x0 * prior_weight;
        let min_ev = n.symmetric_eigenvalues().min();
        if min_ev <= 1e-12 * n.norm().max(1.0) {
            return Err(SimilarityError::Singular(min_ev));
        }
        let x = n
            .cholesky()
            .ok_or(SimilarityError::Singular(min_ev))?
            .solve(&b);
        let d = x.x.hypot(x.y);
        Ok((d, x.y.atan2(x.x), Vector2::new(x.z, x.w)))
    }
}
