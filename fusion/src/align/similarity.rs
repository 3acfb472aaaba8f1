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
/// Unlike eq. 4-6 it needs no `(I - R)^-1`, so pairs that barely rotate add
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
}

impl Default for MotionCueNormal {
    fn default() -> Self {
        Self {
            n: Matrix4::zeros(),
            b: Vector4::zeros(),
            pairs: 0,
            c: 0.0,
        }
    }
}

impl MotionCueNormal {
    /// Adds one pair: world-frame rotation angle `theta`, translation `t`,
    /// measured above-view floor translation `w`, weight `weight` (1/m^2).
    pub fn add(&mut self, theta: f64, t: &Vector2<f64>, w: &Vector2<f64>, weight: f64) {
        let (s, c) = theta.sin_cos();
        let rows = [
            Vector4::new(w.x, -w.y, -(c - 1.0), s),
            Vector4::new(w.y, w.x, -s, -(c - 1.0)),
        ];
        for (row, ti) in rows.iter().zip([t.x, t.y]) {
            self.n += row * row.transpose() * weight;
            self.b += row * ti * weight;
            self.c += ti * ti * weight;
        }
        self.pairs += 1;
    }

    /// Merges another accumulator (same parametrisation).
    pub fn merge(&mut self, other: &MotionCueNormal) {
        self.n += other.n;
        self.b += other.b;
        self.c += other.c;
        self.pairs += other.pairs;
    }

    /// Scales the accumulated information by `f` (0..1), keeping the
    /// solution: fewer pairs' worth of the same evidence.
    pub fn scale(&mut self, f: f64) {
        self.n *= f;
        self.b *= f;
        self.c *= f;
    }

    /// Weighted residual sum of squares of the solution `x` (>= 0).
    pub fn residual(&self, x: &Vector4<f64>) -> f64 {
        ((x.transpose() * self.n * x)[(0, 0)] - 2.0 * self.b.dot(x) + self.c).max(0.0)
    }

    /// For evidence without `c` (saved before it existed): sets `c` so that
    /// the residual at `x` is what the noise model expects (variance factor
    /// 1 over its `2 pairs - 4` degrees of freedom).
    pub fn assume_unit_variance_factor(&mut self, x: &Vector4<f64>) {
        let dof = (2.0 * self.pairs as f64 - 4.0).max(0.0);
        self.c = 0.0;
        let r0 = (x.transpose() * self.n * x)[(0, 0)] - 2.0 * self.b.dot(x);
        self.c = dof - r0;
    }

    /// Covariance of the solution `x = (a, b, o_x, o_y)`: the inverse
    /// information scaled by the a-posteriori variance factor
    /// `s^2 = (prior_dof + rss) / (prior_dof + 2 pairs - 4)`, so that the
    /// uncertainty follows the residuals when the weights' noise model
    /// (the LiDAR's translation noise, the floor's `w` variance) is off in
    /// either direction; `prior_dof` degrees of freedom at the model's
    /// `s^2 = 1` keep a fit of very few pairs from claiming a tiny residual
    /// by chance. Returns the covariance and `s^2`; `None` with fewer than
    /// three pairs or a singular information matrix.
    pub fn covariance(&self, x: &Vector4<f64>, prior_dof: f64) -> Option<(Matrix4<f64>, f64)> {
        if self.pairs < 3 {
            return None;
        }
        let dof = 2.0 * self.pairs as f64 - 4.0;
        let nu = prior_dof.max(0.0);
        let s2 = (nu + self.residual(x)) / (nu + dof).max(1.0);
        let scale = self.n.amax();
        if !(scale > 0.0) || !s2.is_finite() {
            return None;
        }
        let min_ev = self.n.symmetric_eigenvalues().min();
        if min_ev <= 1e-12 * scale {
            return None;
        }
        let inv = self.n.cholesky()?.inverse();
        Some((inv * s2, s2))
    }

    /// Re-expresses the accumulator after the above-view axes turned so that
    /// `s' = s R_alpha` (see `Hypothesis::with_r_g`).
    pub fn rotate_heading(&mut self, alpha: f64) {
        let r = rot2(alpha);
        let mut t = Matrix4::identity();
        t.fixed_view_mut::<2, 2>(0, 0).copy_from(&r);
        self.n = t * self.n * t.transpose();
        self.b = t * self.b;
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
