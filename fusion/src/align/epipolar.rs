//! Hypothesis evaluation by the epipolar constraint (eq. 7-8).
//!
//! The hypothesis gives the relative camera motion of a keyframe pair
//! ([`Hypothesis::relative_camera_motion`], eq. 8): `X_cj = R^c X_ci + t^c`, the
//! "prime" camera being the later keyframe `j`. Then `F = K^-T [t^c]x R^c K^-1`
//! (eq. 7) and a static point's pixels satisfy `p_j^T F p_i = 0`. The camera
//! translation is metric here, so the paper's `d^2 (p'^T F p)^2` with `F` built
//! from `t^c / d` equals the algebraic residual squared computed below.

use super::extrinsic::Hypothesis;
use super::params::EpipolarTest;
use crate::camera::Intrinsics;
use crate::geometry::Se2;
use nalgebra::{Matrix3, Vector3};

/// Below this camera translation (m) the pair is treated as a pure rotation.
const MIN_BASELINE: f64 = 1e-3;

/// `[v]x`, the cross-product matrix.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The fundamental matrix of eq. 7 for a hypothesis and a LiDAR motion.
pub fn fundamental(h: &Hypothesis, k: &Intrinsics, lidar_motion: &Se2) -> Matrix3<f64> {
    let (r_c, t_c) = h.relative_camera_motion(lidar_motion);
    let k_inv = k.k_inv();
    k_inv.transpose() * skew(&t_c) * r_c * k_inv
}

/// A keyframe pair's tracks in normalised camera coordinates (`K^-1 p~`),
/// computed once and evaluated against many hypotheses.
#[derive(Debug, Clone, Default)]
pub struct NormalisedTracks {
    /// Earlier keyframe.
    pub xi: Vec<Vector3<f64>>,
    /// Later keyframe.
    pub xj: Vec<Vector3<f64>>,
}

impl NormalisedTracks {
    /// Normalises pixel tracks.
    pub fn new(k: &Intrinsics, tracks: &[super::Track]) -> Self {
        let k_inv = k.k_inv();
        let (xi, xj) = tracks
            .iter()
            .map(|(a, b)| {
                (
                    k_inv * Vector3::new(a.x, a.y, 1.0),
                    k_inv * Vector3::new(b.x, b.y, 1.0),
                )
            })
            .unzip();
        Self { xi, xj }
    }

    /// Number of tracks.
    pub fn len(&self) -> usize {
        self.xi.len()
    }

    /// No tracks.
    pub fn is_empty(&self) -> bool {
        self.xi.is_empty()
    }
}

/// Per-track inlier flags and their count under a hypothesis.
#[derive(Debug, Clone, Default)]
pub struct EpipolarResult {
    /// Number of inliers.
    pub inliers: usize,
    /// Number of tracks evaluated.
    pub total: usize,
}

impl EpipolarResult {
    /// Inlier ratio (0 when empty).
    pub fn ratio(&self) -> f64 {
        if self.total == 0 {
            0.0
        } else {
            self.inliers as f64 / self.total as f64
        }
    }
}

/// Counts the tracks that satisfy the epipolar test under a hypothesis
/// (optionally writing the flags into `mask`).
pub fn evaluate(
    h: &Hypothesis,
    k: &Intrinsics,
    lidar_motion: &Se2,
    tracks: &NormalisedTracks,
    test: &EpipolarTest,
    mut mask: Option<&mut Vec<bool>>,
) -> EpipolarResult {
    let (r_c, t_c) = h.relative_camera_motion(lidar_motion);
    let f_px = 0.5 * (k.fx + k.fy);
    if let Some(m) = mask.as_deref_mut() {
        m.clear();
    }
    let mut inliers = 0;
    if t_c.norm() < MIN_BASELINE {
        // No baseline: the pixels are related by the infinite homography R^c.
        let max_px = match test {
            EpipolarTest::Sampson { max_px } => *max_px,
            EpipolarTest::Algebraic { .. } => 2.0,
        };
        for (xi, xj) in tracks.xi.iter().zip(&tracks.xj) {
            let p = r_c * xi;
            let ok = p.z > 1e-9 && {
                let e = (p.xy() / p.z - xj.xy() / xj.z).norm() * f_px;
                e < max_px
            };
            inliers += ok as usize;
            if let Some(m) = mask.as_deref_mut() {
                m.push(ok);
            }
        }
    } else {
        let e = skew(&t_c) * r_c;
        for (xi, xj) in tracks.xi.iter().zip(&tracks.xj) {
            let l = e * xi;
            let r = xj.dot(&l);
            let ok = match test {
                EpipolarTest::Algebraic { tau } => r * r < *tau,
                EpipolarTest::Sampson { max_px } => {
                    let lt = e.transpose() * xj;
                    let den = l.x * l.x + l.y * l.y + lt.x * lt.x + lt.y * lt.y;
                    let lim = max_px / f_px;
                    r * r < lim * lim * den
                }
            };
            inliers += ok as usize;
            if let Some(m) = mask.as_deref_mut() {
                m.push(ok);
            }
        }
    }
    EpipolarResult {
        inliers,
        total: tracks.len(),
    }
}
