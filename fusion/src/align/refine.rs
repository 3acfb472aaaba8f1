//! Refinement of a hypothesis (docs/design.md §6.6, the paper's "hypothesis
//! optimization"): LiDAR points dropped to the floor (the base of the walls
//! they hit) are projected into the image through the hypothesis and `R_g`
//! (for one or several keyframes: one keyframe often sees a single wall,
//! which leaves the camera free to slide along it),
//! and their point-to-line distance to the detected ground-wall boundary
//! segments is minimised over `(d, phi, o)` and a small tilt of `R_g`,
//! robustly (Levenberg-Marquardt, Huber, nearest-segment association with a
//! gate, re-associated each round).
//!
//! Floor tracks of keyframe pairs can be added as a second residual (their
//! floor-plane transfer error, eq. 3 through the image): with them alone the
//! floor geometry relative to the LiDAR (camera height, the floor normal in the
//! camera, and the similarity) is estimated from what every keyframe has,
//! without boundaries ([`refine_floor_only`]). The LiDAR's own height above the
//! floor is not observable from either (walls are vertical, so a return's floor
//! point is straight below it whatever that height); outputs use the floor as
//! z = 0.
//!
//! A prior (the motion-cue normal equations accumulated by the tracker) keeps
//! the solution consistent with all earlier keyframes.

use super::extrinsic::{unmirror_point, Hypothesis};
use super::motion_cue::{fit_floor_motion, transfer_error};
use super::similarity::MotionCueNormal;
use super::Track;
use crate::camera::Intrinsics;
use crate::geometry::{Se2, Segment2};
use nalgebra::{Matrix3, Matrix6, Point2, Rotation3, SMatrix, Vector2, Vector3, Vector4, Vector6};
use serde::{Deserialize, Serialize};

/// Tuning of the refinement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RefineParams {
    /// The tracker refines over the boundaries of this many recent keyframes.
    pub keyframes: usize,
    /// Association rounds (nearest segment re-found each round).
    pub rounds: usize,
    /// LM iterations per round.
    pub max_iterations: usize,
    /// Association gate of the first round (px); shrinks to `final_gate_px`.
    pub gate_px: f64,
    /// Association gate of the last round (px).
    pub final_gate_px: f64,
    /// A projection may fall this far beyond a segment's ends (px).
    pub segment_margin_px: f64,
    /// Huber threshold (px).
    pub huber_px: f64,
    /// Also estimate the tilt of `R_g` (2 small rotations).
    pub refine_tilt: bool,
    /// Fewer associated LiDAR points than this: the result is not trusted.
    pub min_boundary_inliers: usize,
    /// At most this many floor tracks are used (evenly subsampled).
    pub max_floor_tracks: usize,
    /// Gate on the floor transfer error (px) for floor-track residuals.
    pub floor_gate_px: f64,
    /// Image noise (px) that whitens the pixel residuals against the prior.
    pub pixel_sigma: f64,
    /// LiDAR range noise (m): a near return's floor point moves by several
    /// pixels per centimetre, so each boundary residual is whitened by its own
    /// predicted spread `sqrt(pixel_sigma^2 + (dpx/dr lidar_range_sigma)^2)`.
    pub lidar_range_sigma: f64,
    /// Standard deviation (rad) of the given `R_g`'s tilt (the vertical from
    /// the vanishing point): a prior that keeps single keyframes, which see
    /// one or two walls, from trading tilt against position.
    pub tilt_sigma: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            keyframes: 4,
            rounds: 3,
            max_iterations: 15,
            gate_px: 25.0,
            final_gate_px: 6.0,
            segment_margin_px: 15.0,
            huber_px: 1.5,
            refine_tilt: true,
            min_boundary_inliers: 20,
            max_floor_tracks: 600,
            floor_gate_px: 4.0,
            pixel_sigma: 1.0,
            tilt_sigma: 0.2f64.to_radians(),
            lidar_range_sigma: 0.01,
        }
    }
}

/// LiDAR points and boundary segments of one keyframe.
#[derive(Debug, Clone, Copy)]
pub struct BoundaryObservation<'a> {
    /// LiDAR returns in the keyframe's LiDAR frame (as reported).
    pub lidar_points: &'a [Point2<f64>],
    /// Ground-wall boundary candidates in the keyframe's image (pixels).
    pub segments: &'a [Segment2],
}

/// Floor tracks of one keyframe pair.
#[derive(Debug, Clone, Copy)]
pub struct FloorPairObservation<'a> {
    /// LiDAR motion `x_j = R^l x_i + t^l` (as reported).
    pub lidar_motion: Se2,
    /// KLT tracks (pixels).
    pub tracks: &'a [Track],
}

/// The refined hypothesis and how it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    /// The refined hypothesis.
    pub hypothesis: Hypothesis,
    /// LiDAR points associated with a segment in the last round.
    pub boundary_inliers: usize,
    /// Floor tracks used in the last round.
    pub floor_inliers: usize,
    /// RMS point-to-line distance of the associated points (px).
    pub boundary_rms_px: f64,
    /// Robust cost before and after.
    pub cost: (f64, f64),
}

/// Why the refinement did not run.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RefineError {
    /// Nothing associated: no boundary point near a segment and no floor track.
    #[error("no residuals: {boundary} boundary associations, {floor} floor tracks")]
    NoData {
        /// Associated LiDAR points.
        boundary: usize,
        /// Floor tracks.
        floor: usize,
    },
}

/// Parameter vector: `(a, b, o_x, o_y, w_x, w_y)`, `d R_phi = [[a,-b],[b,a]]`,
/// `R_g = Exp([w_x, w_y, 0]) R_g0` (a tilt of the top-down frame).
fn to_hypothesis(x: &Vector6<f64>, base: &Hypothesis) -> Hypothesis {
    let tilt = Rotation3::new(Vector3::new(x[4], x[5], 0.0));
    Hypothesis {
        d: x[0].hypot(x[1]),
        phi: x[1].atan2(x[0]),
        o: Vector2::new(x[2], x[3]),
        mirrored: base.mirrored,
        r_g: tilt.matrix() * base.r_g,
    }
}

struct Problem<'a> {
    k: &'a Intrinsics,
    base: Hypothesis,
    /// World floor points, their associated segment's (unit normal, offset)
    /// and the residual's standard deviation (px).
    boundary: Vec<(Vector2<f64>, Vector2<f64>, f64, f64)>,
    /// Floor tracks with the pair's world motion.
    floor: Vec<(Se2, Track)>,
    prior: Option<(nalgebra::Matrix4<f64>, Vector4<f64>)>,
    huber: f64,
    sigma: f64,
    /// 1 / tilt_sigma^2.
    tilt_info: f64,
}

impl Problem<'_> {
    fn residuals(&self, x: &Vector6<f64>, out: &mut Vec<f64>) {
        out.clear();
        let h = to_hypothesis(x, &self.base);
        let r_cw: Matrix3<f64> = h.camera_rotation_in_world().transpose();
        for (p, n, c, sig) in &self.boundary {
            let v = r_cw * Vector3::new(p.x - h.o.x, p.y - h.o.y, -h.d);
            let r = match self.k.project(&v) {
                Some(px) => (n.dot(&px.coords) - c) / sig,
                None => 1e3,
            };
            out.push(r);
        }
        if !self.floor.is_empty() {
            let td = h.topdown(self.k);
            for (m, tr) in &self.floor {
                let w = h.predicted_w(m);
                let r2 = m.rotation();
                let pred = td.to_q(&tr.0).and_then(|q| td.to_px(&(r2 * q + w)));
                match pred {
                    Some(p) => {
                        out.push((p.x - tr.1.x) / self.sigma);
                        out.push((p.y - tr.1.y) / self.sigma);
                    }
                    None => {
                        out.push(1e3);
                        out.push(1e3);
                    }
                }
            }
        }
    }

    fn huber_w(&self, r: f64) -> f64 {
        let a = r.abs();
        if a <= self.huber {
            1.0
        } else {
            self.huber / a
        }
    }

    fn cost(&self, x: &Vector6<f64>, r: &[f64]) -> f64 {
        let mut c = 0.0;
        for &ri in r {
            let a = ri.abs();
            c += if a <= self.huber {
                0.5 * a * a
            } else {
                self.huber * (a - 0.5 * self.huber)
            };
        }
        if let Some((n, x0)) = &self.prior {
            let dx = Vector4::new(x[0], x[1], x[2], x[3]) - x0;
            c += 0.5 * dx.dot(&(n * dx));
        }
        c += 0.5 * self.tilt_info * (x[4] * x[4] + x[5] * x[5]);
        c
    }

    /// Levenberg-Marquardt with IRLS Huber weights and forward differences.
    fn solve(
        &self,
        mut x: Vector6<f64>,
        iterations: usize,
        tilt: bool,
    ) -> (Vector6<f64>, f64, f64) {
        let mut r = Vec::new();
        let mut r2 = Vec::new();
        self.residuals(&x, &mut r);
        let c0 = self.cost(&x, &r);
        let mut cost = c0;
        let mut lambda = 1e-3;
        let steps = [1e-6, 1e-6, 1e-6, 1e-6, 1e-7, 1e-7];
        let n_par = if tilt { 6 } else { 4 };
        let mut jac: Vec<SMatrix<f64, 1, 6>> = Vec::new();
        for _ in 0..iterations {
            jac.clear();
            jac.resize(r.len(), SMatrix::zeros());
            for p in 0..n_par {
                let mut xp = x;
                xp[p] += steps[p];
                self.residuals(&xp, &mut r2);
                for (i, (a, b)) in r2.iter().zip(&r).enumerate() {
                    jac[i][p] = (a - b) / steps[p];
                }
            }
            let mut jtj = Matrix6::zeros();
            let mut jtr = Vector6::zeros();
            for (ji, ri) in jac.iter().zip(&r) {
                let w = self.huber_w(*ri);
                jtj += ji.transpose() * ji * w;
                jtr += ji.transpose() * (*ri * w);
            }
            if let Some((n, x0)) = &self.prior {
                let dx = Vector4::new(x[0], x[1], x[2], x[3]) - x0;
                let mut blk = jtj.fixed_view_mut::<4, 4>(0, 0);
                blk += n;
                let g = n * dx;
                for i in 0..4 {
                    jtr[i] += g[i];
                }
            }
            for i in 4..6 {
                jtj[(i, i)] += self.tilt_info;
                jtr[i] += self.tilt_info * x[i];
            }
            if !tilt {
                for i in 4..6 {
                    jtj[(i, i)] = 1.0;
                    jtr[i] = 0.0;
                }
            }
            let mut improved = false;
            for _ in 0..6 {
                let mut a = jtj;
                for i in 0..6 {
                    a[(i, i)] += lambda * jtj[(i, i)].max(1e-9);
                }
                let Some(ch) = a.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let dx = ch.solve(&(-jtr));
                let xn = x + dx;
                self.residuals(&xn, &mut r2);
                let cn = self.cost(&xn, &r2);
                if cn < cost {
                    x = xn;
                    std::mem::swap(&mut r, &mut r2);
                    let rel = (cost - cn) / cost.max(1e-300);
                    cost = cn;
                    lambda = (lambda * 0.3).max(1e-9);
                    improved = rel > 1e-9;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        (x, c0, cost)
    }
}

/// Nearest segment to a pixel within `gate` (distance to the segment, ends
/// extended by `margin`): returns the line's unit normal and offset.
fn associate(
    px: &Point2<f64>,
    segs: &[Segment2],
    gate: f64,
    margin: f64,
) -> Option<(Vector2<f64>, f64)> {
    let mut best: Option<(f64, Vector2<f64>, f64)> = None;
    for s in segs {
        let d = s.b - s.a;
        let l = d.norm();
        if l < 1e-9 {
            continue;
        }
        let u = d / l;
        let along = (px - s.a).dot(&u);
        if along < -margin || along > l + margin {
            continue;
        }
        let n = Vector2::new(-u.y, u.x);
        let dist = (px - s.a).dot(&n);
        if dist.abs() < gate && best.is_none_or(|b| dist.abs() < b.0) {
            best = Some((dist.abs(), n, n.dot(&s.a.coords)));
        }
    }
    best.map(|(_, n, c)| (n, c))
}

/// Refines a hypothesis against boundaries and/or floor tracks.
pub fn refine(
    h: &Hypothesis,
    k: &Intrinsics,
    boundary: &[BoundaryObservation<'_>],
    floor_pairs: &[FloorPairObservation<'_>],
    prior: Option<&MotionCueNormal>,
    params: &RefineParams,
) -> Result<Refined, RefineError> {
    let ab = h.similarity_ab();
    let mut x = Vector6::new(ab.x, ab.y, h.o.x, h.o.y, 0.0, 0.0);
    let prior = prior.and_then(|n| {
        // The accumulated solution is the prior mean.
        let (d, phi, o) = n.solve(&h.normal_x(), 1.0).ok()?;
        Some((n.n, Vector4::new(d * phi.cos(), d * phi.sin(), o.x, o.y)))
    });
    let mut prob = Problem {
        k,
        base: h.clone(),
        boundary: Vec::new(),
        floor: Vec::new(),
        prior,
        huber: params.huber_px / params.pixel_sigma,
        sigma: params.pixel_sigma,
        tilt_info: 1.0 / params.tilt_sigma.max(1e-9).powi(2),
    };
    let rounds = params.rounds.max(1);
    let mut cost = (f64::NAN, f64::NAN);
    let world_pts: Vec<Vec<Vector2<f64>>> = boundary
        .iter()
        .map(|b| {
            b.lidar_points
                .iter()
                .map(|p| unmirror_point(*p, h.mirrored).coords)
                .collect()
        })
        .collect();
    let n_tracks: usize = floor_pairs.iter().map(|p| p.tracks.len()).sum();
    let stride = n_tracks.div_ceil(params.max_floor_tracks.max(1)).max(1);
    for round in 0..rounds {
        let t = if rounds == 1 {
            1.0
        } else {
            round as f64 / (rounds - 1) as f64
        };
        let gate = params.gate_px * (params.final_gate_px / params.gate_px).powf(t);
        let cur = to_hypothesis(&x, &prob.base);
        prob.boundary.clear();
        for (b, pts) in boundary.iter().zip(&world_pts) {
            for p in pts {
                let Some(px) = cur.project_floor_point(k, p) else {
                    continue;
                };
                if !(0.0..k.width as f64).contains(&px.x) || !(0.0..k.height as f64).contains(&px.y)
                {
                    continue;
                }
                if let Some((n, c)) = associate(&px, b.segments, gate, params.segment_margin_px) {
                    let u = p.try_normalize(1e-9).unwrap_or_else(Vector2::zeros);
                    let shifted = p + u * params.lidar_range_sigma;
                    let dr = cur
                        .project_floor_point(k, &shifted)
                        .map_or(0.0, |q| n.dot(&(q - px)));
                    let sig = (params.pixel_sigma * params.pixel_sigma + dr * dr).sqrt();
                    prob.boundary.push((*p, n, c, sig));
                }
            }
        }
        prob.floor.clear();
        let td = cur.topdown(k);
        let mut count = 0usize;
        for fp in floor_pairs {
            let m0 = cur.motion_to_world(&fp.lidar_motion);
            // The pair's turn as the floor sees it (ICP's heading noise would
            // otherwise bias the tilt and the height).
            let theta = fit_floor_motion(&td, fp.tracks, m0.theta, cur.predicted_w(&m0), &[gate])
                .filter(|f| (f.theta - m0.theta).abs() < 0.035)
                .map_or(m0.theta, |f| f.theta);
            let m = Se2::new(m0.x, m0.y, theta);
            let w = cur.predicted_w(&m);
            let r2 = m.rotation();
            for tr in fp.tracks {
                count += 1;
                if !count.is_multiple_of(stride) {
                    continue;
                }
                if transfer_error(&td, &r2, &w, tr)
                    .is_some_and(|e| e < params.floor_gate_px.max(gate))
                {
                    prob.floor.push((m, *tr));
                }
            }
        }
        if prob.boundary.is_empty() && prob.floor.is_empty() {
            return Err(RefineError::NoData {
                boundary: 0,
                floor: 0,
            });
        }
        let (xn, c0, c1) = prob.solve(x, params.max_iterations, params.refine_tilt);
        if round == 0 {
            cost.0 = c0;
        }
        cost.1 = c1;
        x = xn;
    }
    let hyp = to_hypothesis(&x, &prob.base);
    let mut r = Vec::new();
    prob.residuals(&x, &mut r);
    let nb = prob.boundary.len();
    let rms = if nb > 0 {
        (r[..nb]
            .iter()
            .zip(&prob.boundary)
            .map(|(v, b)| (v * b.3).powi(2))
            .sum::<f64>()
            / nb as f64)
            .sqrt()
    } else {
        0.0
    };
    Ok(Refined {
        hypothesis: hyp,
        boundary_inliers: nb,
        floor_inliers: prob.floor.len(),
        boundary_rms_px: rms,
        cost,
    })
}

/// The floor geometry (camera height, floor normal via the tilt of `R_g`,
/// and the similarity) from floor tracks and LiDAR motion alone.
pub fn refine_floor_only(
    h: &Hypothesis,
    k: &Intrinsics,
    floor_pairs: &[FloorPairObservation<'_>],
    prior: Option<&MotionCueNormal>,
    params: &RefineParams,
) -> Result<Refined, RefineError> {
    refine(h, k, &[], floor_pairs, prior, params)
}
