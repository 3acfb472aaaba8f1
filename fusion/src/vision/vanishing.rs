//! The vertical vanishing point (paper section II-C-1): RANSAC over vertical
//! segments, least-squares refinement over the inliers, and an accumulator
//! across frames, since the camera is rigid on the robot and the vertical
//! direction in the camera frame only changes when the mount is bumped.
//!
//! Segments are lifted to their interpretation planes: a segment with
//! endpoints a, b spans the plane through the camera centre with unit normal
//! `n = (K^-1 a) x (K^-1 b) / |.|`. A vertical 3D line projects to a segment
//! whose plane contains the vertical direction v, so `n . v = 0`; `|n . v|` is
//! the sine of the angle between v and the plane (the angular residual), two
//! segments give the hypothesis `v = n_1 x n_2`, and the least-squares
//! direction over inliers is the smallest eigenvector of `sum w n n^T`.
//! Working with directions rather than image points keeps vanishing points
//! near infinity (a level camera) well conditioned. The vanishing point of
//! the paper is `p_v = K v` (homogeneous), i.e. `n_v = K^-1 p_v / h_v = v`.
//!
//! [`estimate_vertical_joint`] adds the horizontal structure: segments along
//! a horizontal direction h (floor-tile joints, floor-wall boundaries,
//! horizontal wall joints) satisfy `n . h = 0` with `h . v = 0`, so they
//! constrain v as well, which lowers the per-frame spread on the paper's
//! scenes; what remains is mostly shared by the vertical-only and the
//! horizontal-only evidence, i.e. the camera (or the scene's structure)
//! really tilting between frames. It is not the segments' measurement
//! noise either: each estimate's own standard deviation
//! ([`VerticalEstimate::sd_deg`]) is well below the spread between frames,
//! so the frames disagree by something all of a frame's segments share
//! (figures: docs/results.md §4.2; design: docs/design.md §6.1).

use std::collections::VecDeque;

use nalgebra::{Matrix3, Point2, SymmetricEigen, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use super::lines::LineSegment;
use crate::camera::Intrinsics;

/// Vanishing point estimation and accumulation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct VpParams {
    /// RANSAC hypotheses (pairs of segments).
    pub iterations: usize,
    /// Inlier threshold on the angle between v and a segment's plane, degrees.
    pub inlier_deg: f64,
    /// Minimum inliers for an estimate, in distinct image lines
    /// ([`Self::same_line_px`]).
    pub min_inliers: usize,
    /// Minimum inlier lines for an estimate without a prior. The search
    /// then spans `max_tilt_deg` instead of `prior_deg` around an axis,
    /// about (45/5)^2 = 81 times more directions, so chance consensus among
    /// non-vertical segments (floor tile joints seen from above) is that
    /// much likelier. Counted in segments, such frames gave directions
    /// 25-40 degrees off backed by 10-20 segments; counted in lines, by up
    /// to 12 lines on a tiled floor. No count rules that out alone: what
    /// does is that no frame starts the estimate on its own
    /// ([`VpAccumulator::push`]), and a chance direction does not repeat
    /// from frame to frame. This minimum only keeps the accumulator's
    /// held-back frames few.
    pub min_inliers_without_prior: usize,
    /// Least-squares / re-selection rounds after RANSAC.
    pub refine_rounds: usize,
    /// RANSAC seed (deterministic per call).
    pub seed: u64,
    /// Two segments lie on one image line (one interpretation plane, so one
    /// piece of evidence) when each one's endpoints are within this distance
    /// of the other's line, level-0 pixels. Support and the inlier minimums
    /// count lines, not segments: a long edge the detector breaks into
    /// pieces (a tile joint, a skirting board) otherwise backs any point on
    /// it with every piece, and two such edges make a chance consensus at
    /// their crossing that looks like a vanishing point of 15-20 segments.
    pub same_line_px: f32,
    /// Without a prior, hypotheses farther than this from the camera's y axis
    /// are rejected, degrees: a camera on a ground robot is roughly upright,
    /// and this keeps the vanishing point of floor lines (on the horizon,
    /// 90 degrees minus the pitch from the y axis) from winning. Cameras
    /// pitched by more than this need a prior.
    pub max_tilt_deg: f64,
    /// With a prior, hypotheses farther than this from it are rejected, degrees.
    pub prior_deg: f64,
    /// Accumulator: a frame farther than this from the running estimate is
    /// not averaged in, degrees.
    pub gate_deg: f64,
    /// Accumulator: with `Some(k)`, the gate narrows to `k` times the
    /// frames' spread once [`GATE_ADAPT_FRAMES`] are in (never below
    /// `min_gate_deg`, never above `gate_deg`). Frames precise to a tenth
    /// of a degree would average a knock of one or two degrees in, inside a
    /// fixed gate, and a window of hundreds of frames would then hold the
    /// old mount's vertical long after the knock.
    pub gate_sigmas: Option<f64>,
    /// Accumulator: the narrowest adaptive gate, degrees.
    pub min_gate_deg: f64,
    /// Accumulator: this many consecutive gated-out frames that agree with each
    /// other declare a change of the camera mount (a bump).
    pub change_frames: usize,
    /// Accumulator: frames kept in the running estimate.
    pub window: usize,
    /// Joint estimate: minimum length of a non-vertical segment used as
    /// evidence of a horizontal direction, level-0 pixels.
    pub horizontal_min_length: f64,
    /// Joint estimate: inlier threshold on the angle between a horizontal
    /// direction and a segment's plane, degrees.
    pub horizontal_inlier_deg: f64,
    /// Joint estimate: at most this many horizontal directions.
    pub horizontal_families: usize,
    /// Joint estimate: a horizontal direction needs this many segments.
    pub horizontal_min_members: usize,
    /// Joint estimate: segments whose plane is within this angle of the
    /// horizon plane (normal along v) or of a vertical plane (normal
    /// perpendicular to v) say nothing reliable about a horizontal
    /// direction, degrees.
    pub horizon_exclusion_deg: f64,
    /// Joint estimate: weight of the horizontal evidence relative to the
    /// vertical segments (each group is first normalised by its own
    /// residual variance). On the paper's scenes 2 gives per-frame spreads
    /// of 0.333 / 0.346 deg, 1 gives 0.338 / 0.360, 4 gives 0.339 / 0.345
    /// and 10 gives 0.361 / 0.369 (non-cluttered / cluttered).
    pub horizontal_weight: f64,
    /// Joint estimate: Gauss-Newton / re-selection rounds.
    pub joint_rounds: usize,
    /// The front end estimates each frame's vertical jointly with the
    /// horizontal line directions ([`estimate_vertical_vp_joint`]) rather
    /// than from the vertical segments alone ([`estimate_vertical_vp`]).
    pub joint: bool,
}

impl Default for VpParams {
    fn default() -> Self {
        Self {
            iterations: 300,
            inlier_deg: 0.5,
            min_inliers: 6,
            min_inliers_without_prior: 10,
            refine_rounds: 3,
            seed: 0x5eed_0001,
            same_line_px: 2.0,
            max_tilt_deg: 45.0,
            prior_deg: 5.0,
            gate_deg: 1.0,
            gate_sigmas: None,
            min_gate_deg: 0.5,
            change_frames: 3,
            window: 200,
            horizontal_min_length: 40.0,
            horizontal_inlier_deg: 0.5,
            horizontal_families: 3,
            horizontal_min_members: 8,
            horizon_exclusion_deg: 5.0,
            horizontal_weight: 2.0,
            joint_rounds: 4,
            joint: true,
        }
    }
}

/// Why no vertical direction could be estimated.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum VpError {
    /// Fewer vertical segments than needed.
    #[error("{found} vertical segments, at least {needed} needed")]
    TooFewSegments {
        /// Segments given.
        found: usize,
        /// Segments needed.
        needed: usize,
    },
    /// No hypothesis reached the minimum number of inliers.
    #[error("no vertical direction is supported by {needed} distinct lines (best {best})")]
    NoConsensus {
        /// Best inlier count.
        best: usize,
        /// Inliers needed.
        needed: usize,
    },
}

/// A vertical direction estimated from one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct VerticalEstimate {
    /// Unit vertical direction in the camera frame, oriented towards the
    /// floor (positive y for a camera that is not upside down).
    pub direction: Vector3<f64>,
    /// The vanishing point `K direction`, homogeneous pixels (z may be ~0).
    pub vp: Vector3<f64>,
    /// Indices of the inlier segments.
    pub inliers: Vec<usize>,
    /// Sum of the inliers' lengths, pixels: the estimate's weight.
    pub support: f64,
    /// RMS angular residual of the inliers, degrees.
    pub rms_deg: f64,
    /// The direction's own standard deviation, degrees: the root of the
    /// trace of its 2x2 tangent-plane covariance, the inverse of the
    /// inliers' Gauss-Newton information with each segment's noise taken
    /// from the residuals (`var(r_i) = s / length_i^2`). It grows with
    /// fewer segments and with segments bunched in one part of the image,
    /// which the inlier count alone does not see.
    pub sd_deg: f64,
}

/// Tangent-plane standard deviation (degrees) of a direction `v` fitted to
/// plane normals `n_i` with weights `w_i = length_i^2`: information
/// `sum (w_i / s) J_i J_i^T`, `J_i = ((v x n_i) . e1, (v x n_i) . e2)`,
/// with `s` the weighted residual variance (ML for `var(r_i) = s / w_i`).
fn direction_sd_deg(v: &Vector3<f64>, normals: &[(Vector3<f64>, f64)]) -> f64 {
    let (e1, e2) = tangent_basis(v);
    let n = normals.len() as f64;
    let s = (normals
        .iter()
        .map(|(nv, w)| w * nv.dot(v).powi(2))
        .sum::<f64>()
        / (n - 2.0).max(1.0))
    .max(1e-12);
    let mut info = nalgebra::Matrix2::zeros();
    for (nv, w) in normals {
        let c = v.cross(nv);
        let j = nalgebra::Vector2::new(e1.dot(&c), e2.dot(&c));
        info += j * j.transpose() * (w / s);
    }
    match info.try_inverse() {
        Some(cov) => cov.trace().max(0.0).sqrt().to_degrees(),
        None => f64::INFINITY,
    }
}

/// Orients a vertical direction towards the floor: image y points down in
/// the OpenCV camera frame, so the floor side has positive y.
fn towards_floor(v: Vector3<f64>) -> Vector3<f64> {
    if v.y < 0.0 {
        -v
    } else {
        v
    }
}

/// Groups segments into image lines: the index of each segment's line and
/// the number of lines. Greedy from the longest segment, which stands for its
/// line; a shorter one joins it when both of its endpoints lie within `tol_px`
/// of that segment's infinite line (see [`VpParams::same_line_px`]).
pub fn line_ids(segs: &[LineSegment], tol_px: f32) -> (Vec<usize>, usize) {
    let mut order: Vec<usize> = (0..segs.len()).collect();
    order.sort_by(|&a, &b| segs[b].length().total_cmp(&segs[a].length()));
    let mut ids = vec![usize::MAX; segs.len()];
    // (unit direction, a point) of each line's longest segment.
    let mut reps: Vec<(Vector2<f32>, Point2<f32>)> = Vec::new();
    for &i in &order {
        let s = &segs[i];
        let on = |(d, p): &(Vector2<f32>, Point2<f32>)| {
            let dist = |q: Point2<f32>| {
                let r = q - p;
                (r.x * d.y - r.y * d.x).abs()
            };
            dist(s.a) <= tol_px && dist(s.b) <= tol_px
        };
        match reps.iter().position(on) {
            Some(k) => ids[i] = k,
            None => {
                let d = s.b - s.a;
                let n = d.norm();
                ids[i] = reps.len();
                reps.push((if n > 0.0 { d / n } else { d }, s.a));
            }
        }
    }
    (ids, reps.len())
}

/// The distinct lines among `inliers` (indices into segments whose line
/// indices are `ids`).
fn distinct_lines(inliers: &[usize], ids: &[usize], seen: &mut [bool]) -> usize {
    seen.iter_mut().for_each(|x| *x = false);
    let mut n = 0;
    for &i in inliers {
        if !std::mem::replace(&mut seen[ids[i]], true) {
            n += 1;
        }
    }
    n
}

/// Estimates the vertical direction from (mostly) vertical segments.
/// `prior` (e.g. the accumulated direction) restricts the hypotheses to
/// `params.prior_deg` around it; without one they must lie within
/// `params.max_tilt_deg` of the camera's y axis.
pub fn estimate_vertical_vp(
    segs: &[LineSegment],
    intr: &Intrinsics,
    prior: Option<&Vector3<f64>>,
    params: &VpParams,
) -> Result<VerticalEstimate, VpError> {
    let (axis, cos_gate) = match prior.and_then(|p| p.try_normalize(1e-12)) {
        Some(p) => (p, params.prior_deg.to_radians().cos()),
        None => (Vector3::y(), params.max_tilt_deg.to_radians().cos()),
    };
    let admissible = |v: &Vector3<f64>| v.dot(&axis).abs() >= cos_gate;
    let needed = if prior.is_some() {
        params.min_inliers
    } else {
        params.min_inliers.max(params.min_inliers_without_prior)
    }
    .max(2);
    if segs.len() < needed {
        return Err(VpError::TooFewSegments {
            found: segs.len(),
            needed,
        });
    }
    let kinv = intr.k_inv();
    let normals: Vec<Vector3<f64>> = segs
        .iter()
        .map(|s| {
            let a = kinv * Vector3::new(s.a.x as f64, s.a.y as f64, 1.0);
            let b = kinv * Vector3::new(s.b.x as f64, s.b.y as f64, 1.0);
            a.cross(&b).normalize()
        })
        .collect();
    let lens: Vec<f64> = segs.iter().map(|s| s.length() as f64).collect();
    let (ids, lines) = line_ids(segs, params.same_line_px);
    let mut seen = vec![false; lines];
    let sin_thr = params.inlier_deg.to_radians().sin();
    // Each line counts once, with its longest inlier piece.
    let mut per_line = vec![0.0f64; lines];
    let mut score = |v: &Vector3<f64>| -> f64 {
        per_line.iter_mut().for_each(|x| *x = 0.0);
        for ((n, l), &id) in normals.iter().zip(&lens).zip(&ids) {
            if n.dot(v).abs() < sin_thr && *l > per_line[id] {
                per_line[id] = *l;
            }
        }
        per_line.iter().sum()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let n = segs.len();
    for _ in 0..params.iterations {
        let i = rng.random_range(0..n);
        let j = rng.random_range(0..n);
        if i == j {
            continue;
        }
        let v = normals[i].cross(&normals[j]);
        // Nearly identical planes (collinear segments) say nothing.
        if v.norm() < 1e-2 {
            continue;
        }
        let v = v.normalize();
        if !admissible(&v) {
            continue;
        }
        let s = score(&v);
        if best.as_ref().is_none_or(|(bs, _)| s > *bs) {
            best = Some((s, v));
        }
    }
    let Some((_, mut v)) = best else {
        return Err(VpError::NoConsensus { best: 0, needed });
    };
    for _ in 0..params.refine_rounds.max(1) {
        let inliers: Vec<usize> = (0..n)
            .filter(|&i| normals[i].dot(&v).abs() < sin_thr)
            .collect();
        let distinct = distinct_lines(&inliers, &ids, &mut seen);
        if distinct < needed {
            return Err(VpError::NoConsensus {
                best: distinct,
                needed,
            });
        }
        // Angular noise of a segment scales as 1/length: weight by length^2.
        let mut m = Matrix3::zeros();
        for &i in &inliers {
            m += normals[i] * normals[i].transpose() * (lens[i] * lens[i]);
        }
        let eig = SymmetricEigen::new(m);
        let k = eig.eigenvalues.imin();
        let nv = eig.eigenvectors.column(k).into_owned().normalize();
        v = if nv.dot(&v) < 0.0 { -nv } else { nv };
    }
    let inliers: Vec<usize> = (0..n)
        .filter(|&i| normals[i].dot(&v).abs() < sin_thr)
        .collect();
    let distinct = distinct_lines(&inliers, &ids, &mut seen);
    if distinct < needed || !admissible(&v) {
        return Err(VpError::NoConsensus {
            best: distinct,
            needed,
        });
    }
    let support = score(&v);
    let rms = (inliers
        .iter()
        .map(|&i| normals[i].dot(&v).asin().powi(2))
        .sum::<f64>()
        / inliers.len() as f64)
        .sqrt()
        .to_degrees();
    let sd_deg = direction_sd_deg(
        &v,
        &inliers
            .iter()
            .map(|&i| (normals[i], lens[i] * lens[i]))
            .collect::<Vec<_>>(),
    );
    let direction = towards_floor(v);
    Ok(VerticalEstimate {
        direction,
        vp: intr.k() * direction,
        inliers,
        support,
        rms_deg: rms,
        sd_deg,
    })
}

/// A horizontal direction found by [`estimate_vertical_joint`].
#[derive(Debug, Clone, PartialEq)]
pub struct HorizontalFamily {
    /// Unit direction in the camera frame, perpendicular to the vertical.
    pub direction: Vector3<f64>,
    /// Indices (into the non-vertical segments) of its segments.
    pub members: Vec<usize>,
    /// Sum of the members' lengths, pixels.
    pub support: f64,
}

/// The vertical direction estimated jointly with the scene's dominant
/// horizontal directions.
#[derive(Debug, Clone, PartialEq)]
pub struct JointEstimate {
    /// The vertical estimate (inliers index the vertical segments).
    pub vertical: VerticalEstimate,
    /// The horizontal directions that constrained it (may be empty).
    pub horizontals: Vec<HorizontalFamily>,
    /// The vertical-only estimate it started from.
    pub vertical_only: VerticalEstimate,
}

fn plane_normal(kinv: &Matrix3<f64>, s: &LineSegment) -> Vector3<f64> {
    let a = kinv * Vector3::new(s.a.x as f64, s.a.y as f64, 1.0);
    let b = kinv * Vector3::new(s.b.x as f64, s.b.y as f64, 1.0);
    a.cross(&b).normalize()
}

/// Two unit vectors completing `v` to an orthonormal frame.
pub fn tangent_basis(v: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if v.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (a - v * v.dot(&a)).normalize();
    (e1, v.cross(&e1))
}

/// Estimates the vertical direction jointly with the dominant horizontal
/// directions of the scene ("Atlanta world": any number of horizontal
/// directions, each perpendicular to the vertical, not necessarily to each
/// other). The vertical segments give `n_i . v = 0`; a segment along a
/// horizontal direction h_k gives `n_j . h_k = 0` with `h_k . v = 0`, so
/// floor-tile joints, floor-wall boundaries and horizontal wall joints
/// constrain the vertical too. Starts from [`estimate_vertical_vp`],
/// finds up to `horizontal_families` horizontal directions by a vote over
/// the one horizontal direction each segment's plane contains, then
/// refines v and all h_k together by Gauss-Newton on the rotation group
/// (orthogonality exact), each group weighted by its own residual variance
/// and each residual Huber-weighted. Falls back to the vertical-only
/// estimate when no horizontal direction has `horizontal_min_members`
/// segments, or when the joint direction leaves the search cone or loses
/// the vertical inliers.
///
/// The horizontal directions are not forced to be perpendicular to each
/// other: coupling near-perpendicular pairs (a Manhattan frame) was
/// measured worse on the paper's scenes. The joint estimate is only as good
/// as the calibration, because an error in K breaks the perpendicularity
/// of the vertical and the horizontal directions, while the vertical-only
/// estimate hardly depends on it (figures: docs/results.md §4.2).
pub fn estimate_vertical_joint(
    vertical: &[LineSegment],
    other: &[LineSegment],
    intr: &Intrinsics,
    prior: Option<&Vector3<f64>>,
    params: &VpParams,
) -> Result<JointEstimate, VpError> {
    let base = estimate_vertical_vp(vertical, intr, prior, params)?;
    let kinv = intr.k_inv();
    let vn: Vec<Vector3<f64>> = vertical.iter().map(|s| plane_normal(&kinv, s)).collect();
    let vw: Vec<f64> = vertical
        .iter()
        .map(|s| (s.length() as f64).powi(2))
        .collect();
    let sin_v = params.inlier_deg.to_radians().sin();
    let sin_h = params.horizontal_inlier_deg.to_radians().sin();
    let sin_x = params.horizon_exclusion_deg.to_radians().sin();
    let mut v = base.direction;
    // Usable horizontal evidence: long enough, not (nearly) vertical, not
    // on the horizon.
    let hs: Vec<(usize, Vector3<f64>, f64)> = other
        .iter()
        .enumerate()
        .filter(|(_, s)| s.length() as f64 >= params.horizontal_min_length)
        .map(|(i, s)| (i, plane_normal(&kinv, s), (s.length() as f64).powi(2)))
        .filter(|(_, n, _)| n.dot(&v).abs() >= sin_x && n.cross(&v).norm() >= sin_x)
        .collect();
    let (e1, e2) = tangent_basis(&v);
    // Each plane contains exactly one direction perpendicular to v: n x v.
    const BINS: usize = 360;
    let bin_w = std::f64::consts::PI / BINS as f64;
    let phis: Vec<f64> = hs
        .iter()
        .map(|(_, n, _)| {
            let h = n.cross(&v);
            h.dot(&e2)
                .atan2(h.dot(&e1))
                .rem_euclid(std::f64::consts::PI)
        })
        .collect();
    let mut free = vec![true; hs.len()];
    let mut fams: Vec<Vector3<f64>> = Vec::new();
    for _ in 0..params.horizontal_families {
        let mut hist = [0.0f64; BINS];
        for (k, phi) in phis.iter().enumerate() {
            if free[k] {
                hist[((phi / bin_w) as usize).min(BINS - 1)] += hs[k].2.sqrt();
            }
        }
        let (best, _) = (0..BINS)
            .map(|b| {
                let s = hist[(b + BINS - 1) % BINS] + hist[b] + hist[(b + 1) % BINS];
                (b, s)
            })
            .fold((0, 0.0), |acc, x| if x.1 > acc.1 { x } else { acc });
        let phi = (best as f64 + 0.5) * bin_w;
        let mut h = e1 * phi.cos() + e2 * phi.sin();
        let mut members = Vec::new();
        for _ in 0..3 {
            members = (0..hs.len())
                .filter(|&k| free[k] && hs[k].1.dot(&h).abs() < sin_h)
                .collect();
            if members.len() < 2 {
                break;
            }
            // In-plane refit: h = a e1 + b e2 minimising sum w (n . h)^2.
            let mut m = nalgebra::Matrix2::zeros();
            for &k in &members {
                let (n, w) = (&hs[k].1, hs[k].2);
                let q = nalgebra::Vector2::new(n.dot(&e1), n.dot(&e2));
                m += q * q.transpose() * w;
            }
            let eig = nalgebra::SymmetricEigen::new(m);
            let q = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
            h = (e1 * q.x + e2 * q.y).normalize();
        }
        if members.len() < params.horizontal_min_members.max(2) {
            break;
        }
        for &k in &members {
            free[k] = false;
        }
        fams.push(h);
    }
    let needed = needed_inliers(params, prior);
    let mut members: Vec<Vec<usize>> = Vec::new();
    // The tangent-plane covariance of v from the last Gauss-Newton step's
    // information (each group normalised by its own residual variance, the
    // horizontals at `horizontal_weight`).
    let mut joint_cov: Option<nalgebra::Matrix2<f64>> = None;
    for _ in 0..params.joint_rounds {
        let (e1, e2) = tangent_basis(&v);
        let vin: Vec<usize> = (0..vn.len())
            .filter(|&i| vn[i].dot(&v).abs() < sin_v)
            .collect();
        members = vec![Vec::new(); fams.len()];
        for (k, (_, n, _)) in hs.iter().enumerate() {
            if n.dot(&v).abs() < sin_x {
                continue;
            }
            let best = fams
                .iter()
                .enumerate()
                .map(|(f, h)| (f, n.dot(h).abs()))
                .fold((usize::MAX, sin_h), |a, x| if x.1 < a.1 { x } else { a });
            if best.0 != usize::MAX {
                members[best.0].push(k);
            }
        }
        // A direction that lost its support says nothing any more.
        let keep: Vec<bool> = members
            .iter()
            .map(|m| m.len() >= params.horizontal_min_members.max(2))
            .collect();
        let mut it = keep.iter();
        fams.retain(|_| *it.next().unwrap_or(&false));
        members.retain(|m| m.len() >= params.horizontal_min_members.max(2));
        if fams.is_empty() {
            break;
        }
        let dim = 2 + fams.len();
        // Group variances of the length-scaled residuals (ML for
        // var(r) = s_g / length^2).
        let scale = |it: &mut dyn Iterator<Item = (f64, f64)>| -> f64 {
            let (mut s, mut c) = (0.0, 0.0);
            for (r, w) in it {
                s += w * r * r;
                c += 1.0;
            }
            if c > 0.0 {
                (s / c).max(1e-12)
            } else {
                1.0
            }
        };
        let s_v = scale(&mut vin.iter().map(|&i| (vn[i].dot(&v), vw[i])));
        let mut hmat = nalgebra::DMatrix::<f64>::zeros(dim, dim);
        let mut g = nalgebra::DVector::<f64>::zeros(dim);
        let huber = |z: f64| if z.abs() <= 1.5 { 1.0 } else { 1.5 / z.abs() };
        let mut add = |j: &[(usize, f64)], r: f64, w: f64| {
            for &(a, ja) in j {
                g[a] += w * ja * r;
                for &(b, jb) in j {
                    hmat[(a, b)] += w * ja * jb;
                }
            }
        };
        for &i in &vin {
            let (n, wl) = (&vn[i], vw[i]);
            let r = n.dot(&v);
            let c = v.cross(n);
            let w = wl / s_v * huber(r * wl.sqrt() / s_v.sqrt());
            add(&[(0, e1.dot(&c)), (1, e2.dot(&c))], r, w);
        }
        for (f, h) in fams.iter().enumerate() {
            let s_h = scale(&mut members[f].iter().map(|&k| (hs[k].1.dot(h), hs[k].2)));
            for &k in &members[f] {
                let (n, wl) = (&hs[k].1, hs[k].2);
                let r = n.dot(h);
                let c = h.cross(n);
                let w = params.horizontal_weight * wl / s_h * huber(r * wl.sqrt() / s_h.sqrt());
                add(
                    &[(0, e1.dot(&c)), (1, e2.dot(&c)), (2 + f, v.dot(&c))],
                    r,
                    w,
                );
            }
        }
        for d in 0..dim {
            hmat[(d, d)] += 1e-9;
        }
        let Some(ch) = hmat.cholesky() else {
            break;
        };
        joint_cov = Some(ch.inverse().fixed_view::<2, 2>(0, 0).into_owned());
        let delta = ch.solve(&(-g));
        let omega = e1 * delta[0] + e2 * delta[1];
        let rot = nalgebra::Rotation3::new(omega);
        v = (rot * v).normalize();
        let axis = nalgebra::Unit::new_normalize(v);
        for (f, h) in fams.iter_mut().enumerate() {
            let hr = nalgebra::Rotation3::from_axis_angle(&axis, delta[2 + f]) * (rot * *h);
            *h = (hr - v * v.dot(&hr)).normalize();
        }
    }
    let (axis, cos_gate) = match prior.and_then(|p| p.try_normalize(1e-12)) {
        Some(p) => (p, params.prior_deg.to_radians().cos()),
        None => (Vector3::y(), params.max_tilt_deg.to_radians().cos()),
    };
    let inliers: Vec<usize> = (0..vn.len())
        .filter(|&i| vn[i].dot(&v).abs() < sin_v)
        .collect();
    let admissible = v.dot(&axis).abs() >= cos_gate;
    if fams.is_empty() || inliers.len() < needed || !admissible {
        return Ok(JointEstimate {
            vertical: base.clone(),
            horizontals: Vec::new(),
            vertical_only: base,
        });
    }
    let support = inliers.iter().map(|&i| vw[i].sqrt()).sum();
    let rms = (inliers
        .iter()
        .map(|&i| vn[i].dot(&v).asin().powi(2))
        .sum::<f64>()
        / inliers.len() as f64)
        .sqrt()
        .to_degrees();
    let direction = towards_floor(v);
    let horizontals = fams
        .iter()
        .zip(&members)
        .map(|(h, m)| HorizontalFamily {
            direction: *h,
            members: m.iter().map(|&k| hs[k].0).collect(),
            support: m.iter().map(|&k| hs[k].2.sqrt()).sum(),
        })
        .collect();
    let sd_deg = joint_cov
        .map(|c| c.trace().max(0.0).sqrt().to_degrees())
        .unwrap_or(base.sd_deg);
    Ok(JointEstimate {
        vertical: VerticalEstimate {
            direction,
            vp: intr.k() * direction,
            inliers,
            support,
            rms_deg: rms,
            sd_deg,
        },
        horizontals,
        vertical_only: base,
    })
}

/// [`estimate_vertical_joint`]'s vertical estimate alone, a drop-in for
/// [`estimate_vertical_vp`] that also takes the non-vertical segments.
pub fn estimate_vertical_vp_joint(
    vertical: &[LineSegment],
    other: &[LineSegment],
    intr: &Intrinsics,
    prior: Option<&Vector3<f64>>,
    params: &VpParams,
) -> Result<VerticalEstimate, VpError> {
    estimate_vertical_joint(vertical, other, intr, prior, params).map(|j| j.vertical)
}

fn needed_inliers(params: &VpParams, prior: Option<&Vector3<f64>>) -> usize {
    if prior.is_some() {
        params.min_inliers
    } else {
        params.min_inliers.max(params.min_inliers_without_prior)
    }
    .max(2)
}

/// Splits segments for a search without a prior: vertical candidates are
/// the segments (at least `min_vertical_length` long) whose interpretation
/// plane contains some direction within `max_tilt_deg` of the camera's y
/// axis (`|n . e_y| <= sin(max_tilt_deg)`), i.e. the images of every
/// vertical line a camera tilted or rolled by up to that much can see,
/// wherever they are in the image. (Selecting by the segment's image angle
/// instead misses the verticals near the image's sides of a steeply tilted
/// camera, which converge on a vanishing point below the image: at 30
/// degrees of tilt one 900 px off the centre of a 1064 px lens leans by 26
/// degrees.) Returns (candidates, the rest).
pub fn split_vertical_global(
    segs: &[LineSegment],
    intr: &Intrinsics,
    max_tilt_deg: f64,
    min_vertical_length: f32,
) -> (Vec<LineSegment>, Vec<LineSegment>) {
    let kinv = intr.k_inv();
    let sin_tilt = max_tilt_deg.to_radians().sin();
    let (mut vert, mut other) = (Vec::new(), Vec::new());
    for s in segs {
        let n = plane_normal(&kinv, s);
        if n.y.abs() <= sin_tilt {
            if s.length() >= min_vertical_length {
                vert.push(*s);
            }
        } else {
            other.push(*s);
        }
    }
    (vert, other)
}

/// Angle between two directions (sign-insensitive), degrees.
pub fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let c = a.dot(b).abs() / (a.norm() * b.norm());
    let s = a.cross(b).norm() / (a.norm() * b.norm());
    s.atan2(c).to_degrees()
}

/// What one frame did to the accumulated estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VpUpdate {
    /// The frame agreed and was averaged in (or started the estimate).
    Accepted,
    /// The frame disagreed (or no estimate exists yet) and is held as a
    /// possible start or change.
    Rejected,
    /// Enough consecutive frames disagreed consistently: the camera moved on
    /// its mount; the estimate restarted from those frames.
    Changed,
}

/// Frames in an accumulator before an adaptive gate narrows
/// ([`VpParams::gate_sigmas`]): enough for the spread to mean something.
pub const GATE_ADAPT_FRAMES: usize = 10;

/// Running robust estimate of the vertical direction across frames.
///
/// Frames within `gate_deg` of the estimate are averaged in (weighted by
/// support, over a window); frames outside are held back. `change_frames`
/// consecutive held-back frames that agree with each other within the gate
/// mean the camera was bumped: the estimate restarts from them. Isolated
/// outliers (a frame dominated by a slanted object) are simply ignored.
#[derive(Debug, Clone)]
pub struct VpAccumulator {
    params: VpParams,
    samples: VecDeque<(Vector3<f64>, f64)>,
    pending: Vec<(Vector3<f64>, f64)>,
    estimate: Option<Vector3<f64>>,
    changes: usize,
}

impl VpAccumulator {
    /// An empty accumulator.
    pub fn new(params: VpParams) -> Self {
        Self {
            params,
            samples: VecDeque::new(),
            pending: Vec::new(),
            estimate: None,
            changes: 0,
        }
    }

    fn mean(samples: impl Iterator<Item = (Vector3<f64>, f64)>) -> Option<Vector3<f64>> {
        let mut acc = Vector3::zeros();
        let mut first: Option<Vector3<f64>> = None;
        for (v, w) in samples {
            let r = *first.get_or_insert(v);
            acc += if v.dot(&r) < 0.0 { -v * w } else { v * w };
        }
        (acc.norm() > 0.0).then(|| towards_floor(acc.normalize()))
    }

    /// Adds one frame's estimate.
    ///
    /// No single frame is trusted: the estimate starts (and, after a knock,
    /// restarts) only once `change_frames` of the last `2 change_frames`
    /// held-back frames agree within `gate_deg`. A chance consensus in one
    /// frame (a slanted object, crossing floor joints) points somewhere
    /// else in the next, whereas the mount's vertical is the same in every
    /// frame; so a wrong first frame can no longer hold the estimate (and
    /// the prior window of every later frame) for the rest of the run.
    pub fn push(&mut self, e: &VerticalEstimate) -> VpUpdate {
        let w = e.support.max(1e-9);
        let v = towards_floor(e.direction.normalize());
        let k = self.params.change_frames.max(1);
        if let Some(cur) = self.estimate {
            if angle_deg(&cur, &v) <= self.gate_deg() {
                self.pending.clear();
                self.samples.push_back((v, w));
                while self.samples.len() > self.params.window.max(1) {
                    self.samples.pop_front();
                }
                self.estimate = Self::mean(self.samples.iter().copied());
                return VpUpdate::Accepted;
            }
        }
        self.pending.push((v, w));
        if self.pending.len() > 2 * k {
            self.pending.remove(0);
        }
        let Some(members) = self.consensus(k) else {
            return VpUpdate::Rejected;
        };
        let agreed: VecDeque<_> = members.iter().map(|&i| self.pending[i]).collect();
        let started = self.estimate.is_none();
        self.estimate = Self::mean(agreed.iter().copied());
        self.samples = agreed;
        self.pending.clear();
        if started {
            VpUpdate::Accepted
        } else {
            self.changes += 1;
            VpUpdate::Changed
        }
    }

    /// The largest set of at least `k` held-back frames that agree within
    /// the gate with their own mean (indices into `pending`), the newest
    /// frame among them.
    fn consensus(&self, k: usize) -> Option<Vec<usize>> {
        let gate = self.gate_deg();
        let newest = self.pending.len().checked_sub(1)?;
        let mut best: Option<Vec<usize>> = None;
        for (c, _) in self.pending.iter() {
            let near: Vec<usize> = (0..self.pending.len())
                .filter(|&j| angle_deg(&self.pending[j].0, c) <= gate)
                .collect();
            if near.len() < k || !near.contains(&newest) {
                continue;
            }
            let m = Self::mean(near.iter().map(|&j| self.pending[j]))?;
            let members: Vec<usize> = near
                .into_iter()
                .filter(|&j| angle_deg(&self.pending[j].0, &m) <= gate)
                .collect();
            if members.len() >= k && best.as_ref().is_none_or(|b| members.len() > b.len()) {
                best = Some(members);
            }
        }
        best
    }

    /// The gate in force, degrees (see [`VpParams::gate_sigmas`]).
    pub fn gate_deg(&self) -> f64 {
        match self.params.gate_sigmas {
            Some(k) if self.samples.len() >= GATE_ADAPT_FRAMES => {
                let spread = self.spread_deg().unwrap_or(self.params.gate_deg);
                (k * spread).clamp(
                    self.params.min_gate_deg.min(self.params.gate_deg),
                    self.params.gate_deg,
                )
            }
            _ => self.params.gate_deg,
        }
    }

    /// The current vertical direction (camera frame, towards the floor).
    pub fn direction(&self) -> Option<Vector3<f64>> {
        self.estimate
    }

    /// Frames in the current estimate.
    pub fn frames(&self) -> usize {
        self.samples.len()
    }

    /// How many mount changes were detected.
    pub fn changes(&self) -> usize {
        self.changes
    }

    /// Standard error of the estimate, degrees: the frames' weighted spread
    /// over the root of their effective number (`(sum w)^2 / sum w^2`).
    /// `None` before three frames. The frames' disagreement is mostly the
    /// camera really tilting (see the module doc), which averages out over
    /// frames; the segments' own noise is far below it.
    pub fn standard_error_deg(&self) -> Option<f64> {
        if self.samples.len() < 3 {
            return None;
        }
        let (sw, sw2) = self
            .samples
            .iter()
            .fold((0.0, 0.0), |(a, b), (_, w)| (a + w, b + w * w));
        let n_eff = if sw2 > 0.0 { sw * sw / sw2 } else { 0.0 };
        (n_eff > 0.0).then(|| self.spread_deg().unwrap_or(0.0) / n_eff.sqrt())
    }

    /// Weighted RMS angle of the frames in the window to the estimate, degrees.
    pub fn spread_deg(&self) -> Option<f64> {
        let cur = self.estimate?;
        let (mut s, mut sw) = (0.0, 0.0);
        for (v, w) in &self.samples {
            s += w * angle_deg(v, &cur).powi(2);
            sw += w;
        }
        (sw > 0.0).then(|| (s / sw).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;

    fn est(v: Vector3<f64>) -> VerticalEstimate {
        VerticalEstimate {
            direction: v.normalize(),
            vp: v,
            inliers: vec![],
            support: 100.0,
            rms_deg: 0.0,
            sd_deg: 0.1,
        }
    }

    #[test]
    fn accumulator_ignores_outliers_and_detects_a_bump() {
        let mut acc = VpAccumulator::new(VpParams::default());
        let a = Vector3::new(0.0, 0.9, 0.3).normalize();
        let tilt = |v: Vector3<f64>, deg: f64| {
            let r = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), deg.to_radians());
            r * v
        };
        // No frame alone starts the estimate: the third agreeing one does.
        for k in 0..10 {
            let want = if k < 2 {
                VpUpdate::Rejected
            } else {
                VpUpdate::Accepted
            };
            assert_eq!(acc.push(&est(tilt(a, 0.1 * ((k % 3) as f64 - 1.0)))), want);
            assert_eq!(acc.direction().is_some(), k >= 2);
        }
        assert!(angle_deg(&acc.direction().expect("set"), &a) < 0.05);
        // One wild frame: ignored.
        assert_eq!(acc.push(&est(tilt(a, 8.0))), VpUpdate::Rejected);
        assert_eq!(acc.push(&est(a)), VpUpdate::Accepted);
        // A bump of 4 degrees: three frames, then a change.
        let b = tilt(a, 4.0);
        assert_eq!(acc.push(&est(b)), VpUpdate::Rejected);
        assert_eq!(acc.push(&est(b)), VpUpdate::Rejected);
        assert_eq!(acc.push(&est(b)), VpUpdate::Changed);
        assert!(angle_deg(&acc.direction().expect("set"), &b) < 1e-9);
        assert_eq!(acc.changes(), 1);
    }

    #[test]
    fn an_adaptive_gate_declares_a_knock_below_the_fixed_gate() {
        let params = VpParams {
            gate_deg: 2.0,
            gate_sigmas: Some(4.0),
            ..VpParams::default()
        };
        let mut acc = VpAccumulator::new(params);
        let a = Vector3::new(0.0, 0.9, 0.3).normalize();
        let tilt = |v: Vector3<f64>, deg: f64| {
            nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), deg.to_radians()) * v
        };
        for k in 0..40 {
            acc.push(&est(tilt(a, 0.1 * ((k % 3) as f64 - 1.0))));
        }
        // Frames 0.1 deg apart: the gate is at its floor.
        assert!((acc.gate_deg() - 0.5).abs() < 1e-9, "{}", acc.gate_deg());
        // A pair 0.4 deg off is still averaged in.
        assert_eq!(acc.push(&est(tilt(a, 0.4))), VpUpdate::Accepted);
        // Knocked by 1.5 deg, inside the fixed gate: a change after three
        // frames, not an average of the two mounts.
        let b = tilt(a, 1.5);
        assert_eq!(acc.push(&est(b)), VpUpdate::Rejected);
        assert_eq!(acc.push(&est(b)), VpUpdate::Rejected);
        assert_eq!(acc.push(&est(b)), VpUpdate::Changed);
        assert!(angle_deg(&acc.direction().expect("set"), &b) < 1e-9);
        // A fresh estimate has the fixed gate until its spread is known.
        assert_eq!(acc.gate_deg(), 2.0);
    }

    #[test]
    fn two_segments_are_not_enough() {
        let s = LineSegment {
            a: Point2::new(0.0, 0.0),
            b: Point2::new(0.0, 100.0),
            width: 1.0,
            significance: 10.0,
        };
        let r = estimate_vertical_vp(
            &[s, s],
            &Intrinsics::paper_dataset(),
            None,
            &VpParams::default(),
        );
        assert!(matches!(r, Err(VpError::TooFewSegments { .. })));
    }
}
