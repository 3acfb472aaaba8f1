//! Motion cues of one keyframe pair (eq. 3-6) and the floor's above-view motion.
//!
//! For a floor point seen in keyframes `i` and `j`, eq. 3 in the world frame is
//! `q_j = R q_i + w`, `w = (1/d) R_phi^T (R o + t - o)`: every floor track of
//! the pair shares `w`. With `R != I`, `p_s = (I-R)^-1 (q_j - R q_i)` and
//! `p_d = (I-R)^-1 t` satisfy `p_d = d R_phi p_s + o` (eq. 4-6).

use super::extrinsic::{rot2, unmirror_se2};
use super::topdown::TopDown;
use super::Track;
use crate::geometry::Se2;
use nalgebra::{Matrix2, Point2, Vector2};

/// Why a pair cannot feed the minimal solver.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MotionCueError {
    /// The pair turns too little: `(I - R)` is (nearly) singular.
    #[error("degenerate pair: rotation {rotation:.4} rad below {min:.4} rad")]
    Degenerate {
        /// |theta| of the pair.
        rotation: f64,
        /// The configured minimum.
        min: f64,
    },
}

/// The LiDAR side of a pair's motion cue in the world frame of one handedness.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairCue {
    /// World-frame motion (LiDAR motion un-mirrored when `mirrored`).
    pub motion: Se2,
    /// `(I - R)^-1`.
    pub inv_i_minus_r: Matrix2<f64>,
    /// `p_d = (I - R)^-1 t`: the instantaneous centre of rotation (world).
    pub p_d: Vector2<f64>,
}

impl PairCue {
    /// The cue of a LiDAR motion `x_j = R^l x_i + t^l` for a handedness;
    /// pairs turning less than `min_rotation` are rejected.
    pub fn new(
        lidar_motion: &Se2,
        mirrored: bool,
        min_rotation: f64,
    ) -> Result<Self, MotionCueError> {
        let motion = unmirror_se2(lidar_motion, mirrored);
        let theta = motion.theta;
        if theta.abs() < min_rotation.max(1e-9) {
            return Err(MotionCueError::Degenerate {
                rotation: theta.abs(),
                min: min_rotation,
            });
        }
        let (s, c) = theta.sin_cos();
        let det = 2.0 * (1.0 - c);
        let inv = Matrix2::new(1.0 - c, -s, s, 1.0 - c) / det;
        let p_d = inv * motion.translation();
        Ok(Self {
            motion,
            inv_i_minus_r: inv,
            p_d,
        })
    }

    /// `p_s` of one track (above-view points in `i` and `j`), eq. 6.
    #[inline]
    pub fn p_s(&self, q_i: &Vector2<f64>, q_j: &Vector2<f64>) -> Vector2<f64> {
        self.inv_i_minus_r * (q_j - self.motion.rotation() * q_i)
    }
}

/// The floor's rigid motion in the above view, fitted to floor tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorMotion {
    /// Rotation of the above view between the keyframes (the camera's turn).
    pub theta: f64,
    /// Translation `w` of eq. 3.
    pub w: Vector2<f64>,
    /// Tracks used.
    pub inliers: usize,
    /// Usable tracks (both ends below the horizon).
    pub usable: usize,
    /// RMS of the pixel transfer error over the inliers.
    pub rms_px: f64,
    /// Estimated variance of `w` (per axis, above-view units squared).
    pub w_variance: f64,
}

/// Weight of an above-view point: its noise grows like `(1 + |q|^2)` per
/// pixel of image noise, so far floor points count less.
#[inline]
pub fn q_weight(q: &Vector2<f64>) -> f64 {
    let f = 1.0 + q.norm_squared();
    1.0 / (f * f)
}

/// Weighted least-squares 2D rigid motion `b ~ R a + t` (closed form).
pub fn fit_rigid2(
    a: &[Vector2<f64>],
    b: &[Vector2<f64>],
    w: &[f64],
) -> Option<(f64, Vector2<f64>)> {
    let sw: f64 = w.iter().sum();
    if a.len() < 2 || sw <= 0.0 {
        return None;
    }
    let ca = a
        .iter()
        .zip(w)
        .fold(Vector2::zeros(), |acc, (p, wi)| acc + p * *wi)
        / sw;
    let cb = b
        .iter()
        .zip(w)
        .fold(Vector2::zeros(), |acc, (p, wi)| acc + p * *wi)
        / sw;
    let (mut sxy, mut sdot) = (0.0, 0.0);
    for ((pa, pb), wi) in a.iter().zip(b).zip(w) {
        let (da, db) = (pa - ca, pb - cb);
        sdot += wi * da.dot(&db);
        sxy += wi * (da.x * db.y - da.y * db.x);
    }
    let theta = sxy.atan2(sdot);
    Some((theta, cb - rot2(theta) * ca))
}

/// Pixel transfer of a track's first end through a floor motion `(R, w)`.
#[inline]
pub fn transfer_error(td: &TopDown, r: &Matrix2<f64>, w: &Vector2<f64>, tr: &Track) -> Option<f64> {
    let qi = td.to_q(&tr.0)?;
    let pj = td.to_px(&(r * qi + w))?;
    Some((pj - tr.1).norm())
}

/// Fits the floor's above-view motion of a pair starting from a predicted
/// `(theta, w)`: gate the pixel transfer error, fit, re-gate (`gates` in px,
/// loosest first).
pub fn fit_floor_motion(
    td: &TopDown,
    tracks: &[Track],
    theta0: f64,
    w0: Vector2<f64>,
    gates: &[f64],
) -> Option<FloorMotion> {
    let q: Vec<Option<(Vector2<f64>, Vector2<f64>)>> = tracks
        .iter()
        .map(|t| Some((td.to_q(&t.0)?, td.to_q(&t.1)?)))
        .collect();
    let usable = q.iter().filter(|x| x.is_some()).count();
    let (mut theta, mut w) = (theta0, w0);
    let mut last: Option<FloorMotion> = None;
    let (mut a, mut b, mut wt) = (Vec::new(), Vec::new(), Vec::new());
    for &gate in gates {
        a.clear();
        b.clear();
        wt.clear();
        let r = rot2(theta);
        let mut sq = 0.0;
        for (tr, qq) in tracks.iter().zip(&q) {
            let Some((qi, qj)) = qq else { continue };
            let Some(pj) = td.to_px(&(r * qi + w)) else {
                continue;
            };
            let e2 = (pj - tr.1).norm_squared();
            if e2 < gate * gate {
                a.push(*qi);
                b.push(*qj);
                wt.push(q_weight(qi).min(q_weight(qj)));
                sq += e2;
            }
        }
        if a.len() < 3 {
            return last;
        }
        let (th, ww) = fit_rigid2(&a, &b, &wt)?;
        // Residual spread of the fit in the above view, for w's variance.
        let r2 = rot2(th);
        let sw: f64 = wt.iter().sum();
        let mut res = 0.0;
        for ((pa, pb), wi) in a.iter().zip(&b).zip(&wt) {
            res += wi * (pb - (r2 * pa + ww)).norm_squared();
        }
        let n = a.len() as f64;
        let sigma2 = res / sw.max(1e-300) * n / (n - 3.0).max(1.0) * 0.5;
        theta = th;
        w = ww;
        last = Some(FloorMotion {
            theta,
            w,
            inliers: a.len(),
            usable,
            rms_px: (sq / n).sqrt(),
            w_variance: sigma2 / n,
        });
    }
    last
}

/// Bottom-of-image sampling weight of a pixel (`(v / height)^power`).
#[inline]
pub fn bottom_weight(px: &Point2<f64>, height: f64, power: f64) -> f64 {
    (px.y / height).clamp(0.0, 1.0).powf(power).max(1e-6)
}
