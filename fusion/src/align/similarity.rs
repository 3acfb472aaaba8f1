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
}

impl Default for MotionCueNormal {
    fn default() -> Self {
        Self {
            n: Matrix4::zeros(),
            b: Vector4::zeros(),
            pairs: 0,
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
        }
        self.pairs += 1;
    }

    /// Merges another accumulator (same parametrisation).
    pub fn merge(&mut self, other: &MotionCueNormal) {
        self.n += other.n;
        self.b += other.b;
        self.pairs += other.pairs;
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
