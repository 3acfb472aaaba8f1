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

use std::collections::VecDeque;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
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
    /// Minimum inlier segments for an estimate.
    pub min_inliers: usize,
    /// Minimum inlier segments for an estimate without a prior. The search
    /// then spans `max_tilt_deg` instead of `prior_deg` around an axis,
    /// about (45/5)^2 = 81 times more directions, so chance consensus among
    /// non-vertical segments (floor tile joints seen from above) is that
    /// much likelier and needs more support to be ruled out: on the paper's
    /// non-cluttered scene, frames where the prior search fails otherwise
    /// give directions 25-40 degrees off, each backed by 10-12 segments
    /// (13 already suffices there; 15 leaves a margin while keeping a bump
    /// detectable in scenes with few vertical edges).
    pub min_inliers_without_prior: usize,
    /// Least-squares / re-selection rounds after RANSAC.
    pub refine_rounds: usize,
    /// RANSAC seed (deterministic per call).
    pub seed: u64,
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
    /// Accumulator: this many consecutive gated-out frames that agree with each
    /// other declare a change of the camera mount (a bump).
    pub change_frames: usize,
    /// Accumulator: frames kept in the running estimate.
    pub window: usize,
}

impl Default for VpParams {
    fn default() -> Self {
        Self {
            iterations: 300,
            inlier_deg: 0.5,
            min_inliers: 10,
            min_inliers_without_prior: 15,
            refine_rounds: 3,
            seed: 0x5eed_0001,
            max_tilt_deg: 45.0,
            prior_deg: 5.0,
            gate_deg: 1.0,
            change_frames: 3,
            window: 200,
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
    #[error("no vertical direction is supported by {needed} segments (best {best})")]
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
    let sin_thr = params.inlier_deg.to_radians().sin();
    let score = |v: &Vector3<f64>| -> f64 {
        normals
            .iter()
            .zip(&lens)
            .filter(|(n, _)| n.dot(v).abs() < sin_thr)
            .map(|(_, l)| *l)
            .sum()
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
        if inliers.len() < needed {
            return Err(VpError::NoConsensus {
                best: inliers.len(),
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
    if inliers.len() < needed || !admissible(&v) {
        return Err(VpError::NoConsensus {
            best: inliers.len(),
            needed,
        });
    }
    let support = inliers.iter().map(|&i| lens[i]).sum();
    let rms = (inliers
        .iter()
        .map(|&i| normals[i].dot(&v).asin().powi(2))
        .sum::<f64>()
        / inliers.len() as f64)
        .sqrt()
        .to_degrees();
    let direction = towards_floor(v);
    Ok(VerticalEstimate {
        direction,
        vp: intr.k() * direction,
        inliers,
        support,
        rms_deg: rms,
    })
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
    /// The frame disagreed and is held as a possible change.
    Rejected,
    /// Enough consecutive frames disagreed consistently: the camera moved on
    /// its mount; the estimate restarted from those frames.
    Changed,
}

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
    pub fn push(&mut self, e: &VerticalEstimate) -> VpUpdate {
        let w = e.support.max(1e-9);
        let v = towards_floor(e.direction.normalize());
        let Some(cur) = self.estimate else {
            self.samples.push_back((v, w));
            self.estimate = Some(v);
            return VpUpdate::Accepted;
        };
        if angle_deg(&cur, &v) <= self.params.gate_deg {
            self.pending.clear();
            self.samples.push_back((v, w));
            while self.samples.len() > self.params.window.max(1) {
                self.samples.pop_front();
            }
            self.estimate = Self::mean(self.samples.iter().copied());
            return VpUpdate::Accepted;
        }
        self.pending.push((v, w));
        if self.pending.len() >= self.params.change_frames.max(1) {
            let pm = Self::mean(self.pending.iter().copied()).unwrap_or(v);
            if self
                .pending
                .iter()
                .all(|(p, _)| angle_deg(p, &pm) <= self.params.gate_deg)
            {
                self.samples = self.pending.drain(..).collect();
                self.estimate = Some(pm);
                self.changes += 1;
                return VpUpdate::Changed;
            }
            // Not consistent among themselves: keep only the latest ones.
            let drop = self.pending.len() + 1 - self.params.change_frames.max(1);
            self.pending.drain(..drop);
        }
        VpUpdate::Rejected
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
        for k in 0..10 {
            assert_eq!(
                acc.push(&est(tilt(a, 0.1 * ((k % 3) as f64 - 1.0)))),
                VpUpdate::Accepted
            );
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
