//! Hypothesis evaluation by the epipolar constraint (eq. 6-7).
//!
//! The hypothesis gives the relative camera motion of a keyframe pair
//! ([`Hypothesis::relative_camera_motion`], eq. 7): `X_cj = R^c X_ci + t^c`, the
//! "prime" camera being the later keyframe `j`. Then `F = K^-T [t^c]x R^c K^-1`
//! (eq. 6) and a static point's pixels satisfy `p_j^T F p_i = 0`. The camera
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

/// The fundamental matrix of eq. 6 for a hypothesis and a LiDAR motion.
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
    mask: Option<&mut Vec<bool>>,
) -> EpipolarResult {
    let (r_c, t_c) = h.relative_camera_motion(lidar_motion);
    evaluate_motion(&r_c, &t_c, k, tracks, test, mask)
}

/// [`evaluate`] with the later camera allowed a small tilt (a rotation
/// about an axis perpendicular to the vertical, at most `max_tilt` rad)
/// that the planar motion does not model.
///
/// A ground robot rocks on its wheels and casters: on the paper's long
/// corridor the vertical vanishing point moves by 0.58 deg rms between
/// consecutive keyframes. The mount stays rigid, but the camera's attitude
/// relative to the floor changes, and a 0.5 deg tilt moves the image by
/// about 9 px at f = 1065 px, far past a 1.5 px Sampson gate: a correct
/// hypothesis then loses a pair for the rocking, not for being wrong. The
/// tilt is estimated per pair from the tracks themselves (Gauss-Newton on
/// their Sampson distances, Cauchy-weighted at the gate) and bounded well
/// below what a knocked mount produces, so it cannot rescue a stale
/// alignment after a bump. The yaw is left to the floor and the LiDAR.
pub fn evaluate_with_tilt(
    h: &Hypothesis,
    k: &Intrinsics,
    lidar_motion: &Se2,
    tracks: &NormalisedTracks,
    test: &EpipolarTest,
    max_tilt: f64,
) -> (EpipolarResult, Vector3<f64>) {
    let (r_c, t_c) = h.relative_camera_motion(lidar_motion);
    let plain = evaluate_motion(&r_c, &t_c, k, tracks, test, None);
    if max_tilt <= 0.0 || t_c.norm() < MIN_BASELINE || tracks.len() < 8 {
        return (plain, Vector3::zeros());
    }
    let EpipolarTest::Sampson { max_px } = *test else {
        return (plain, Vector3::zeros());
    };
    let f_px = 0.5 * (k.fx + k.fy);
    // The vertical in the later camera's frame and the two tilt axes.
    let up = h.camera_rotation_in_world().transpose() * Vector3::z();
    let (a1, a2) = crate::vision::vanishing::tangent_basis(&up);
    let e = skew(&t_c) * r_c;
    // Signed Sampson distance (px) of every track with the later camera
    // turned by `w`: E' = Exp(w) E, i.e. x_j turned back by Exp(-w).
    let residuals = |w: &Vector3<f64>, out: &mut Vec<f64>| {
        let back = nalgebra::Rotation3::new(-w);
        out.clear();
        for (xi, xj) in tracks.xi.iter().zip(&tracks.xj) {
            let xj = back * xj;
            let l = e * xi;
            let lt = e.transpose() * xj;
            let den = (l.x * l.x + l.y * l.y + lt.x * lt.x + lt.y * lt.y).max(1e-18);
            out.push(xj.dot(&l) / den.sqrt() * f_px);
        }
    };
    let (mut w, mut r0, mut r1, mut r2) = (Vector3::zeros(), Vec::new(), Vec::new(), Vec::new());
    const STEP: f64 = 1e-5;
    // Cauchy weights, wide at first (a tilt of a degree leaves residuals of
    // tens of pixels, which a gate-sized scale would all but ignore), then
    // at the gate.
    for scale in [10.0 * max_px, 3.0 * max_px, max_px, max_px, max_px, max_px] {
        residuals(&w, &mut r0);
        residuals(&(w + a1 * STEP), &mut r1);
        residuals(&(w + a2 * STEP), &mut r2);
        let (mut hm, mut g) = (nalgebra::Matrix2::zeros(), nalgebra::Vector2::zeros());
        for i in 0..r0.len() {
            let j = nalgebra::Vector2::new((r1[i] - r0[i]) / STEP, (r2[i] - r0[i]) / STEP);
            let c = r0[i] / scale;
            let wt = 1.0 / (1.0 + c * c);
            hm += j * j.transpose() * wt;
            g += j * (wt * r0[i]);
        }
        let Some(d) = hm.try_inverse().map(|m| -(m * g)) else {
            break;
        };
        w += a1 * d.x + a2 * d.y;
        if w.norm() > max_tilt {
            w *= max_tilt / w.norm();
        }
        if d.norm() < 1e-7 {
            break;
        }
    }
    let r_t = *nalgebra::Rotation3::new(w).matrix();
    let tilted = evaluate_motion(&(r_t * r_c), &(r_t * t_c), k, tracks, test, None);
    if tilted.inliers > plain.inliers {
        (tilted, w)
    } else {
        (plain, Vector3::zeros())
    }
}

/// The epipolar test for a given relative camera motion
/// `X_cj = r_c X_ci + t_c`.
pub fn evaluate_motion(
    r_c: &Matrix3<f64>,
    t_c: &Vector3<f64>,
    k: &Intrinsics,
    tracks: &NormalisedTracks,
    test: &EpipolarTest,
    mut mask: Option<&mut Vec<bool>>,
) -> EpipolarResult {
    let (r_c, t_c) = (*r_c, *t_c);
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
