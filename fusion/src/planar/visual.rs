//! Visual planar odometry from floor tracks (docs/design.md §8.1).
//!
//! A KLT track `(p_i, p_j)` of a floor feature gives its above-view points
//! `q_i`, `q_j` ([`crate::align::topdown::TopDown`], `R_g`/`H_g` of eq. 1)
//! and, through the alignment (eq. 2), metric world points `X = d R_phi q + o`
//! in the (un-mirrored) LiDAR frames of both keyframes. A static point obeys
//! `X_j = R X_i + t` (eq. 3 written in the LiDAR frame instead of the above
//! view), so a 2D rigid fit over floor tracks is the LiDAR motion itself, at
//! the metric scale `d`.
//!
//! Each residual `r = X_j - R X_i - t` has the covariance of the image noise
//! carried through the homography: `C = s^2 sigma^2 (J_j J_j^T + R J_i J_i^T
//! R^T)` with `J = d R_phi dq/dp` (far floor points are long ellipses along
//! the line of sight and count little). The fit is a RANSAC over minimal
//! two-track rigid fits (and the ICP prior), then a Huber-weighted
//! Gauss-Newton; the information is `J^T W J / s^2` with the scale `s^2`
//! re-estimated from the residuals, plus the alignment's own uncertainty
//! (height `d`, heading `phi`, centre `o`, the vertical), which the
//! residuals cannot see and which dominates in practice.
//!
//! Features off the floor are rejected three ways: above the horizon, too far
//! or in the top rows (no floor there); inconsistent with the epipolar
//! geometry of the fitted motion (eq. 6-7: mistracks and moving things); and
//! consistent with it but not with the rigid floor motion (static points on
//! walls and furniture: the floor homography does not move them).

use super::MotionEstimate;
use crate::align::extrinsic::{rot2, unmirror_se2};
use crate::align::free_space::RangeProfile;
use crate::align::motion_cue::fit_rigid2;
use crate::align::{Hypothesis, Track};
use crate::camera::Intrinsics;
use crate::geometry::{wrap_angle, Se2};
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Point2, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// Parameters of [`visual_motion`].
#[derive(Debug, Clone, PartialEq)]
pub struct VisualParams {
    /// Nominal KLT noise per track end, pixels (1 sigma).
    pub pixel_sigma: f64,
    /// Floor points farther than this from the camera (m) are not used.
    pub max_floor_distance: f64,
    /// Track ends in the top fraction of the image are not floor.
    pub top_rows_fraction: f64,
    /// RANSAC iterations over two-track minimal fits.
    pub ransac_iterations: usize,
    /// Inlier gate on the normalised squared residual (chi-square, 2 dof).
    pub inlier_chi2: f64,
    /// Huber threshold on the normalised residual (sigmas).
    pub huber_k: f64,
    /// Epipolar gate: Sampson distance in pixels.
    pub epipolar_px: f64,
    /// Fewest floor inliers for an estimate.
    pub min_inliers: usize,
    /// Relative uncertainty of the camera height `d` (1 sigma), added to the
    /// translation's covariance along the motion.
    pub scale_sigma_rel: f64,
    /// Uncertainty of the alignment's heading `phi` (rad, 1 sigma): turns
    /// the translation.
    pub heading_sigma: f64,
    /// Uncertainty of the camera centre `o` (m, 1 sigma): enters the
    /// translation through `(I - R) o`.
    pub offset_sigma: f64,
    /// Relative uncertainty of the rotation (1 sigma) from an error of the
    /// vertical (`R_g`), which distorts the floor seen top-down.
    pub rotation_sigma_rel: f64,
    /// Lower bound of the residual scale factor `s^2` (never more certain
    /// than this fraction of the nominal pixel noise squared).
    pub min_scale2: f64,
    /// Seed of the RANSAC sampler (deterministic).
    pub seed: u64,
}

impl Default for VisualParams {
    fn default() -> Self {
        Self {
            pixel_sigma: 0.7,
            max_floor_distance: 5.0,
            top_rows_fraction: 0.1,
            ransac_iterations: 48,
            inlier_chi2: 9.21,
            huber_k: 1.5,
            epipolar_px: 2.0,
            min_inliers: 15,
            scale_sigma_rel: 0.005,
            heading_sigma: 0.005,
            offset_sigma: 0.03,
            rotation_sigma_rel: 0.03,
            min_scale2: 0.25,
            seed: 0x9c0f,
        }
    }
}

/// Why no visual motion came out of a pair.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum VisualError {
    /// Too few tracks land on the floor in front of the camera.
    #[error("{found} floor tracks, {required} required")]
    TooFewFloorTracks {
        /// Usable floor tracks.
        found: usize,
        /// The minimum.
        required: usize,
    },
    /// The robust fit kept too few inliers.
    #[error("{found} floor inliers, {required} required")]
    TooFewInliers {
        /// Inliers.
        found: usize,
        /// The minimum.
        required: usize,
    },
    /// The normal equations are singular (tracks on a line or one point).
    #[error("floor tracks do not constrain the motion")]
    Singular,
}

/// A visual planar motion and its bookkeeping.
#[derive(Debug, Clone, PartialEq)]
pub struct VisualMotion {
    /// The LiDAR motion `x_j = R x_i + t` (LiDAR frame as reported) and its
    /// information on `(t_x, t_y, theta)`.
    pub estimate: MotionEstimate,
    /// Tracks given.
    pub tracks: usize,
    /// Tracks whose both ends are on the usable floor.
    pub floor_candidates: usize,
    /// Floor candidates inconsistent with the epipolar geometry.
    pub epipolar_rejected: usize,
    /// Epipolar-consistent candidates off the rigid floor motion.
    pub floor_rejected: usize,
    /// Tracks in the final fit.
    pub inliers: usize,
    /// Residual scale factor `s` (1 = the nominal pixel noise).
    pub scale: f64,
    /// RMS metric residual of the inliers (m).
    pub rms_m: f64,
}

/// One floor track in metric world coordinates.
struct Cand {
    idx: usize,
    xi: Vector2<f64>,
    xj: Vector2<f64>,
    /// Covariance of `X_i` per unit pixel variance.
    ci: Matrix2<f64>,
    /// Covariance of `X_j` per unit pixel variance.
    cj: Matrix2<f64>,
}

impl Cand {
    /// Residual and its weight matrix (information per unit `s^2 sigma^2`).
    #[inline]
    fn residual(
        &self,
        r: &Matrix2<f64>,
        t: &Vector2<f64>,
        var: f64,
    ) -> (Vector2<f64>, Matrix2<f64>) {
        let res = self.xj - r * self.xi - t;
        let c = (self.cj + r * self.ci * r.transpose()) * var;
        let w = c.try_inverse().unwrap_or_else(Matrix2::zeros);
        (res, w)
    }
}

/// Metric world point of a pixel and its covariance per unit pixel variance.
fn floor_point(
    td: &crate::align::topdown::TopDown,
    h: &Hypothesis,
    px: &Point2<f64>,
) -> Option<(Vector2<f64>, Matrix2<f64>)> {
    let q = td.to_q(px)?;
    let e = 0.5;
    let dq = |dx: f64, dy: f64| -> Option<Vector2<f64>> {
        let a = td.to_q(&Point2::new(px.x + dx, px.y + dy))?;
        let b = td.to_q(&Point2::new(px.x - dx, px.y - dy))?;
        Some((a - b) / (2.0 * e))
    };
    let ju = dq(e, 0.0)?;
    let jv = dq(0.0, e)?;
    let jq = Matrix2::from_columns(&[ju, jv]);
    let jx = rot2(h.phi) * jq * h.d;
    Some((h.floor_to_world(&q), jx * jx.transpose()))
}

/// Squared Sampson distance (normalised image units) of a correspondence.
fn sampson2(e: &Matrix3<f64>, xi: &Vector3<f64>, xj: &Vector3<f64>) -> f64 {
    let exi = e * xi;
    let etxj = e.transpose() * xj;
    let num = xj.dot(&exi);
    let den = exi.x * exi.x + exi.y * exi.y + etxj.x * etxj.x + etxj.y * etxj.y;
    if den <= 1e-300 {
        return f64::INFINITY;
    }
    num * num / den
}

/// Cost of a motion over the candidates (MSAC: truncated normalised squares).
fn msac(cands: &[Cand], r: &Matrix2<f64>, t: &Vector2<f64>, var: f64, gate: f64) -> (f64, usize) {
    let mut cost = 0.0;
    let mut n = 0;
    for c in cands {
        let (res, w) = c.residual(r, t, var);
        let m2 = (res.transpose() * w * res)[(0, 0)];
        if m2 < gate {
            n += 1;
            cost += m2;
        } else {
            cost += gate;
        }
    }
    (cost, n)
}

/// The LiDAR motion between two keyframes from KLT tracks `p_i -> p_j`
/// (pixels) under an alignment hypothesis. `prior` is a LiDAR-frame guess
/// (the ICP motion) tried alongside the RANSAC samples.
pub fn visual_motion(
    tracks: &[Track],
    h: &Hypothesis,
    k: &Intrinsics,
    prior: Option<&Se2>,
    params: &VisualParams,
) -> Result<VisualMotion, VisualError> {
    visual_motion_in(tracks, h, k, prior, params, None)
}

/// [`visual_motion`] from the tracks whose floor point in the earlier
/// keyframe lies inside the free space its LiDAR saw (`free_space`, of
/// that keyframe's scan; `crate::align::free_space`): a wall read as floor
/// lies beyond the wall, and in a corridor the walls fill the view.
pub fn visual_motion_in(
    tracks: &[Track],
    h: &Hypothesis,
    k: &Intrinsics,
    prior: Option<&Se2>,
    params: &VisualParams,
    free_space: Option<&RangeProfile>,
) -> Result<VisualMotion, VisualError> {
    let td = h.topdown(k);
    let min_row = params.top_rows_fraction * f64::from(k.height);
    let max_q = params.max_floor_distance / h.d.max(1e-6);
    let usable_end = |p: &Point2<f64>| {
        p.y >= min_row
            && td
                .to_q(p)
                .is_some_and(|q| q.norm() <= max_q && q.iter().all(|v| v.is_finite()))
    };
    let cands: Vec<Cand> = tracks
        .iter()
        .enumerate()
        .filter(|(_, t)| usable_end(&t.0) && usable_end(&t.1))
        .filter_map(|(idx, t)| {
            let (xi, ci) = floor_point(&td, h, &t.0)?;
            if let Some(fs) = free_space {
                if !fs.admits(&h.lidar_to_world(Point2::new(xi.x, xi.y))) {
                    return None;
                }
            }
            let (xj, cj) = floor_point(&td, h, &t.1)?;
            Some(Cand {
                idx,
                xi,
                xj,
                ci,
                cj,
            })
        })
        .collect();
    let required = params.min_inliers.max(3);
    if cands.len() < required {
        return Err(VisualError::TooFewFloorTracks {
            found: cands.len(),
            required,
        });
    }
    let var0 = params.pixel_sigma * params.pixel_sigma;
    let gate = params.inlier_chi2;

    // RANSAC (MSAC) over two-track rigid fits, plus the prior.
    let mut best: Option<(f64, f64, Vector2<f64>)> = None;
    let mut consider = |theta: f64, t: Vector2<f64>| {
        let r = rot2(theta);
        let (cost, _) = msac(&cands, &r, &t, var0, gate);
        if best.as_ref().is_none_or(|b| cost < b.0) {
            best = Some((cost, theta, t));
        }
    };
    if let Some(p) = prior {
        let w = unmirror_se2(p, h.mirrored);
        consider(w.theta, w.translation());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed ^ (cands.len() as u64));
    let n = cands.len();
    for _ in 0..params.ransac_iterations {
        let a = rng.random_range(0..n);
        let b = rng.random_range(0..n);
        if a == b || (cands[a].xi - cands[b].xi).norm() < 0.1 {
            continue;
        }
        let src = [cands[a].xi, cands[b].xi];
        let dst = [cands[a].xj, cands[b].xj];
        if let Some((theta, t)) = fit_rigid2(&src, &dst, &[1.0, 1.0]) {
            consider(theta, t);
        }
    }
    let (_, theta0, t0) = best.ok_or(VisualError::Singular)?;

    // Epipolar consistency with the RANSAC motion (eq. 6-7): a mistrack
    // moves off its epipolar line whatever its depth.
    let world0 = Se2::new(t0.x, t0.y, theta0);
    let (r_c, t_c) = h.relative_camera_motion(&unmirror_se2(&world0, h.mirrored));
    let k_inv = k.k_inv();
    let f = 0.5 * (k.fx + k.fy);
    let epi_ok: Vec<bool> = if t_c.norm() > 1e-3 {
        let tn = t_c.normalize();
        let e = tn.cross_matrix() * r_c;
        let g2 = (params.epipolar_px / f).powi(2);
        cands
            .iter()
            .map(|c| {
                let (pi, pj) = (&tracks[c.idx].0, &tracks[c.idx].1);
                let xi = k_inv * Vector3::new(pi.x, pi.y, 1.0);
                let xj = k_inv * Vector3::new(pj.x, pj.y, 1.0);
                sampson2(&e, &(xi / xi.z), &(xj / xj.z)) <= g2
            })
            .collect()
    } else {
        // Pure rotation: no epipolar geometry to test against.
        vec![true; cands.len()]
    };
    let kept: Vec<&Cand> = cands
        .iter()
        .zip(&epi_ok)
        .filter_map(|(c, ok)| ok.then_some(c))
        .collect();
    let epipolar_rejected = cands.len() - kept.len();

    // Scale of the residuals from the RANSAC inliers (median of a chi-square
    // with 2 dof is 1.386), bounded below.
    let scale2_of = |r: &Matrix2<f64>, t: &Vector2<f64>| -> f64 {
        let mut m2: Vec<f64> = kept
            .iter()
            .map(|c| {
                let (res, w) = c.residual(r, t, var0);
                (res.transpose() * w * res)[(0, 0)]
            })
            .filter(|m| *m < gate * 4.0)
            .collect();
        if m2.is_empty() {
            return 1.0;
        }
        let mid = m2.len() / 2;
        m2.select_nth_unstable_by(mid, f64::total_cmp);
        (m2[mid] / 1.386).max(params.min_scale2)
    };

    // Huber-weighted Gauss-Newton on (t_x, t_y, theta), hard gate at the
    // inlier chi-square (a redescending cut: off-floor points get no weight).
    let (mut theta, mut t) = (theta0, t0);
    let mut s2 = scale2_of(&rot2(theta), &t);
    let mut hess = Matrix3::zeros();
    let mut inliers = 0;
    let mut sq = 0.0;
    for it in 0..20 {
        let r = rot2(theta);
        let dr = r * Matrix2::new(0.0, -1.0, 1.0, 0.0);
        let var = var0 * s2;
        hess = Matrix3::zeros();
        let mut g = Vector3::zeros();
        inliers = 0;
        sq = 0.0;
        for c in &kept {
            let (res, w) = c.residual(&r, &t, var);
            let m2 = (res.transpose() * w * res)[(0, 0)];
            if m2 >= gate {
                continue;
            }
            let m = m2.sqrt();
            let hw = if m <= params.huber_k {
                1.0
            } else {
                params.huber_k / m
            };
            let dxi = dr * c.xi;
            #[rustfmt::skip]
            let j = Matrix2x3::new(
                -1.0, 0.0, -dxi.x,
                0.0, -1.0, -dxi.y,
            );
            hess += j.transpose() * w * j * hw;
            g += j.transpose() * w * res * hw;
            inliers += 1;
            sq += res.norm_squared();
        }
        if inliers < required {
            return Err(VisualError::TooFewInliers {
                found: inliers,
                required,
            });
        }
        let Some(step) = hess.try_inverse().map(|hi| -(hi * g)) else {
            return Err(VisualError::Singular);
        };

        t += Vector2::new(step.x, step.y);
        theta = wrap_angle(theta + step.z);
        if it == 2 {
            s2 = scale2_of(&rot2(theta), &t);
        }
        if step.norm() < 1e-10 {
            break;
        }
    }
    let floor_rejected = kept.len() - inliers;

    // Covariance: the fit's, plus what the residuals cannot see, the error
    // of the alignment itself (eq. 2-3, t = d R_phi w - R o + o): the
    // height d scales the translation, phi turns it, o enters through
    // (I - R) o, and an error of R_g (the vertical) distorts the floor and
    // biases the rotation in proportion to it.
    let cov_fit = hess.try_inverse().ok_or(VisualError::Singular)?;
    let mut cov = cov_fit;
    let rot = rot2(theta);
    let i_r = Matrix2::identity() - rot;
    let jt = Vector2::new(-t.y, t.x);
    let sys: Matrix2<f64> = t * t.transpose() * params.scale_sigma_rel.powi(2)
        + jt * jt.transpose() * params.heading_sigma.powi(2)
        + i_r * i_r.transpose() * params.offset_sigma.powi(2);
    for r in 0..2 {
        for c in 0..2 {
            cov[(r, c)] += sys[(r, c)];
        }
    }
    cov[(2, 2)] += (params.rotation_sigma_rel * theta).powi(2);
    let information = cov.try_inverse().ok_or(VisualError::Singular)?;
    let world = MotionEstimate {
        motion: Se2::new(t.x, t.y, theta),
        information: (information + information.transpose()) * 0.5,
    };
    Ok(VisualMotion {
        estimate: world.mirrored(h.mirrored),
        tracks: tracks.len(),
        floor_candidates: cands.len(),
        epipolar_rejected,
        floor_rejected,
        inliers,
        scale: s2.sqrt(),
        rms_m: (sq / inliers.max(1) as f64).sqrt(),
    })
}
