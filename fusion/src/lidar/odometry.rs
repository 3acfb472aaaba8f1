//! LiDAR odometry: every scan is matched by point-to-line ICP against a local
//! map (the last few keyframes merged in the map frame), which drifts less
//! than chaining scan-to-scan matches; scans that moved far enough from the
//! last keyframe become keyframes (docs/design.md §5.1: every 10-20 cm of travel).
//!
//! Each update reports the scan's pose in the map and the LiDAR motion
//! `(R^l, t^l) = pose_j^-1 * pose_i` from the last keyframe `i` to this scan
//! `j` (`x_j = R^l x_i + t^l`, docs/design.md §4.5, eq. 3), both with information
//! matrices, and the unconstrained direction when the scene is degenerate.
//!
//! The initial guess is the caller's motion prior (wheel odometry, the aligned
//! camera of docs/design.md §8) or else constant velocity. When ICP from it fails
//! or fits poorly, a correlative search over a wide window re-seeds ICP.

use super::filter::voxel_downsample;
use super::icp::{align_to, IcpError, IcpParams, IcpResult, IcpTarget};
use super::motion_between;
use super::search::{search, MatchRaster, SearchWindow};
use crate::geometry::Se2;
use nalgebra::{Matrix3, Point2, Vector2};
use std::collections::VecDeque;
use thiserror::Error;

/// Parameters of [`LidarOdometry`].
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryParams {
    /// Scan matching.
    pub icp: IcpParams,
    /// Travel from the last keyframe (m) that makes a scan a keyframe.
    pub keyframe_distance: f64,
    /// Rotation from the last keyframe (rad) that makes a scan a keyframe.
    pub keyframe_angle: f64,
    /// Keyframes merged into the local map.
    pub local_map_keyframes: usize,
    /// Voxel size (m) of the merged local map.
    pub map_voxel: f64,
    /// A match with a lower inlier fraction triggers the wide search.
    pub min_inlier_fraction: f64,
    /// A match with a larger point-to-line RMSE (m) triggers the wide search.
    pub max_rmse: f64,
    /// The wide search window around the initial guess.
    pub search: SearchWindow,
    /// The wide search's result replaces the first match only when its
    /// inlier fraction is higher by this much.
    pub search_gain: f64,
}

impl Default for OdometryParams {
    fn default() -> Self {
        Self {
            icp: IcpParams::default(),
            keyframe_distance: 0.1,
            keyframe_angle: 0.1,
            local_map_keyframes: 6,
            map_voxel: 0.02,
            min_inlier_fraction: 0.3,
            max_rmse: 0.05,
            search: SearchWindow::default(),
            search_gain: 0.1,
        }
    }
}

/// Why a scan could not be registered (the odometry state is unchanged).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum OdometryError {
    /// ICP failed from the initial guess and from the wide search.
    #[error("scan {scan}: registration failed: {source}")]
    Registration {
        /// Sequence number of the scan.
        scan: usize,
        /// The last ICP failure.
        source: IcpError,
    },
    /// The first scan cannot seed a map.
    #[error("scan {scan}: cannot start a map: {source}")]
    Map {
        /// Sequence number of the scan.
        scan: usize,
        /// Why the target could not be built.
        source: IcpError,
    },
}

/// A keyframe: its pose in the map and its filtered points (LiDAR frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Keyframe {
    /// Keyframe number, from 0.
    pub index: usize,
    /// Sequence number of the scan it was made from.
    pub scan: usize,
    /// Pose in the map: `x_map = pose.apply(x_lidar)`.
    pub pose: Se2,
    /// Points in the LiDAR frame, in angular order.
    pub points: Vec<Point2<f64>>,
}

/// The result of one scan.
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryUpdate {
    /// Sequence number of the scan (0-based, counts every call).
    pub scan: usize,
    /// Keyframe number when this scan became a keyframe.
    pub keyframe: Option<usize>,
    /// Index of the keyframe `i` the motion is relative to.
    pub reference_keyframe: usize,
    /// Pose of the scan in the map.
    pub pose: Se2,
    /// Information of `pose` (x, y, theta; translation in the map frame).
    pub pose_information: Matrix3<f64>,
    /// `(R^l, t^l)` from the reference keyframe `i` to this scan `j`:
    /// `x_j = R^l x_i + t^l`, i.e. `pose_j^-1 * pose_i`.
    pub motion: Se2,
    /// Information of `motion` (x, y, theta; translation in this scan's
    /// frame), taking the reference keyframe's pose as exact.
    pub motion_information: Matrix3<f64>,
    /// Unconstrained translation direction in this scan's frame, if any.
    pub degenerate: Option<Vector2<f64>>,
    /// ICP constraint of the weakest translation direction (see
    /// [`crate::lidar::icp::IcpResult::constraint`]).
    pub constraint: f64,
    /// ICP point-to-line RMSE (m).
    pub rmse: f64,
    /// ICP inlier fraction.
    pub inlier_fraction: f64,
    /// Whether the wide search was needed.
    pub searched: bool,
}

/// Scan-to-local-map LiDAR odometry.
#[derive(Debug)]
pub struct LidarOdometry {
    params: OdometryParams,
    /// The last `local_map_keyframes` keyframes only: a daemon runs for
    /// hours, and older keyframes are never matched again.
    keyframes: VecDeque<Keyframe>,
    /// Keyframes so far (the next keyframe's index).
    keyframe_count: usize,
    target: Option<IcpTarget>,
    map_points: Vec<Point2<f64>>,
    scans: usize,
    last_pose: Se2,
    /// Motion of the last scan relative to the one before, in the body frame
    /// (`pose_prev^-1 * pose_last`), for constant-velocity prediction.
    velocity: Se2,
}

impl LidarOdometry {
    /// An odometry with no scans yet.
    pub fn new(params: OdometryParams) -> Self {
        Self {
            params,
            keyframes: VecDeque::new(),
            keyframe_count: 0,
            target: None,
            map_points: Vec::new(),
            scans: 0,
            last_pose: Se2::identity(),
            velocity: Se2::identity(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &OdometryParams {
        &self.params
    }

    /// Keyframes so far.
    pub fn keyframe_count(&self) -> usize {
        self.keyframe_count
    }

    /// The keyframes the local map is built from (the most recent ones).
    pub fn recent_keyframes(&self) -> impl Iterator<Item = &Keyframe> {
        self.keyframes.iter()
    }

    /// The merged local map (map frame) scans are matched against.
    pub fn local_map(&self) -> &[Point2<f64>] {
        &self.map_points
    }

    /// Pose of the last registered scan.
    pub fn pose(&self) -> Se2 {
        self.last_pose
    }

    /// Changes the keyframe thresholds (a live config reload); the next scan
    /// is judged against the last keyframe with the new values.
    pub fn set_keyframe_thresholds(&mut self, distance: f64, angle: f64) {
        self.params.keyframe_distance = distance;
        self.params.keyframe_angle = angle;
    }

    /// Registers one filtered scan (LiDAR frame; see
    /// [`crate::lidar::filter::filter_scan`]). `prior` is an optional
    /// predicted `(R^l, t^l)` from the last keyframe to this scan (same
    /// convention as [`OdometryUpdate::motion`]); without it the odometry
    /// predicts by constant velocity.
    pub fn process(
        &mut self,
        points: &[Point2<f64>],
        prior: Option<Se2>,
    ) -> Result<OdometryUpdate, OdometryError> {
        let scan = self.scans;
        let Some(last_kf) = self.keyframes.back() else {
            return self.start(scan, points);
        };
        let kf_pose = last_kf.pose;
        let reference = last_kf.index;
        // Initial guesses: the caller's prior, else constant velocity and
        // standing still (a stop-and-go robot that wiggles breaks constant
        // velocity); the better fit wins.
        let guesses: Vec<Se2> = match prior {
            // pose_j = pose_i * (R^l, t^l)^-1
            Some(m) => vec![kf_pose.compose(&m.inverse())],
            None => vec![self.last_pose.compose(&self.velocity), self.last_pose],
        };
        let target = self
            .target
            .as_ref()
            .expect("a keyframe exists, so the local map was built");
        let (result, searched) = self
            .register(points, target, &guesses)
            .map_err(|source| OdometryError::Registration { scan, source })?;
        let pose = result.motion;
        let motion = motion_between(&kf_pose, &pose);
        let motion_information = motion_information(&kf_pose, &pose, &result.information);
        let (s, c) = pose.theta.sin_cos();
        let degenerate = result
            .degenerate
            .map(|d| Vector2::new(c * d.x + s * d.y, -s * d.x + c * d.y));
        self.velocity = self.last_pose.inverse().compose(&pose);
        self.last_pose = pose;
        self.scans += 1;
        let moved = (motion.x * motion.x + motion.y * motion.y).sqrt();
        let keyframe = if moved >= self.params.keyframe_distance
            || motion.theta.abs() >= self.params.keyframe_angle
        {
            Some(self.add_keyframe(scan, pose, points))
        } else {
            None
        };
        Ok(OdometryUpdate {
            scan,
            keyframe,
            reference_keyframe: reference,
            pose,
            pose_information: result.information,
            motion,
            motion_information,
            degenerate,
            constraint: result.constraint,
            rmse: result.rmse,
            inlier_fraction: result.inlier_fraction,
            searched,
        })
    }

    fn start(
        &mut self,
        scan: usize,
        points: &[Point2<f64>],
    ) -> Result<OdometryUpdate, OdometryError> {
        let target = IcpTarget::new(points, &self.params.icp)
            .map_err(|source| OdometryError::Map { scan, source })?;
        self.target = Some(target);
        self.scans += 1;
        let kf = self.add_keyframe(scan, Se2::identity(), points);
        Ok(OdometryUpdate {
            scan,
            keyframe: Some(kf),
            reference_keyframe: kf,
            pose: Se2::identity(),
            pose_information: Matrix3::zeros(),
            motion: Se2::identity(),
            motion_information: Matrix3::zeros(),
            degenerate: None,
            constraint: 0.0,
            rmse: 0.0,
            inlier_fraction: 1.0,
            searched: false,
        })
    }

    fn acceptable(&self, r: &IcpResult) -> bool {
        r.inlier_fraction >= self.params.min_inlier_fraction && r.rmse <= self.params.max_rmse
    }

    fn register(
        &self,
        points: &[Point2<f64>],
        target: &IcpTarget,
        guesses: &[Se2],
    ) -> Result<(IcpResult, bool), IcpError> {
        // An estimate that ran out of iterations is still usable when it fits.
        let usable = |r: Result<IcpResult, IcpError>| match r {
            Err(IcpError::NotConverged { result }) => Ok(*result),
            other => other,
        };
        // Later guesses must win clearly: near-ties are the same basin.
        let better = |a: &IcpResult, b: &IcpResult| b.inlier_fraction > a.inlier_fraction + 0.02;
        let mut first: Result<IcpResult, IcpError> = Err(IcpError::TooFewSourcePoints {
            found: points.len(),
            required: self.params.icp.min_points,
        });
        for g in guesses {
            let r = usable(align_to(points, target, g, &self.params.icp));
            first = match (first, r) {
                (Ok(a), Ok(b)) => Ok(if better(&a, &b) { b } else { a }),
                (Ok(a), Err(_)) => Ok(a),
                (Err(_), r) => r,
            };
        }
        if let Ok(r) = &first {
            if self.acceptable(r) {
                return Ok((r.clone(), false));
            }
        }
        if let Err(e @ IcpError::TooFewSourcePoints { .. }) = &first {
            return Err(e.clone());
        }
        let centre = match &first {
            Ok(r) => r.motion,
            Err(_) => guesses[0],
        };
        tracing::debug!(
            ?centre,
            "ICP from the initial guesses failed or fits poorly; searching wide"
        );
        let searched = MatchRaster::new(target.points(), &self.params.search)
            .and_then(|raster| search(points, &raster, &centre, &self.params.search))
            .map(|s| usable(align_to(points, target, &s.pose, &self.params.icp)));
        match (first, searched) {
            // The search wins only by a clear margin: in a weakly constrained
            // scene (a corridor) it finds equally good fits far along the
            // axis, and the prior is the better guess there.
            (Ok(a), Some(Ok(b))) => Ok(
                if b.inlier_fraction > a.inlier_fraction + self.params.search_gain {
                    (b, true)
                } else {
                    (a, false)
                },
            ),
            (Err(_), Some(Ok(b))) => Ok((b, true)),
            (Ok(a), _) => Ok((a, false)),
            (Err(e), _) => Err(e),
        }
    }

    fn add_keyframe(&mut self, scan: usize, pose: Se2, points: &[Point2<f64>]) -> usize {
        let index = self.keyframe_count;
        self.keyframe_count += 1;
        self.keyframes.push_back(Keyframe {
            index,
            scan,
            pose,
            points: points.to_vec(),
        });
        while self.keyframes.len() > self.params.local_map_keyframes.max(1) {
            self.keyframes.pop_front();
        }
        let merged: Vec<Point2<f64>> = self
            .keyframes
            .iter()
            .rev()
            .flat_map(|k| k.points.iter().map(move |p| k.pose.apply(*p)))
            .collect();
        self.map_points = voxel_downsample(&merged, self.params.map_voxel);
        match IcpTarget::new(&self.map_points, &self.params.icp) {
            Ok(t) => self.target = Some(t),
            Err(e) => tracing::warn!(%e, "local map unusable; keeping the previous one"),
        }
        index
    }
}

/// Information of `M = pose_j^-1 * pose_i` from the information of `pose_j`
/// (with `pose_i` exact): `I_M = J^-T I_j J^-1`, `J = dM / dpose_j`.
fn motion_information(pose_i: &Se2, pose_j: &Se2, info_j: &Matrix3<f64>) -> Matrix3<f64> {
    let (s, c) = pose_j.theta.sin_cos();
    let dx = pose_i.x - pose_j.x;
    let dy = pose_i.y - pose_j.y;
    // t_M = R_j^T (t_i - t_j), theta_M = theta_i - theta_j.
    let j = Matrix3::new(
        -c,
        -s,
        -s * dx + c * dy, //
        s,
        -c,
        -c * dx - s * dy, //
        0.0,
        0.0,
        -1.0,
    );
    match j.try_inverse() {
        Some(ji) => ji.transpose() * info_j * ji,
        None => Matrix3::zeros(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motion_information_matches_numeric_jacobian() {
        let pi = Se2::new(0.4, -0.2, 0.3);
        let pj = Se2::new(1.0, 0.5, 0.8);
        // Covariance of pose_j: identity; propagate numerically.
        let f = |p: &Se2| {
            let m = motion_between(&pi, p);
            nalgebra::Vector3::new(m.x, m.y, m.theta)
        };
        let h = 1e-6;
        let mut jn = Matrix3::zeros();
        for k in 0..3 {
            let mut d = [pj.x, pj.y, pj.theta];
            d[k] += h;
            let plus = f(&Se2::new(d[0], d[1], d[2]));
            d[k] -= 2.0 * h;
            let minus = f(&Se2::new(d[0], d[1], d[2]));
            jn.set_column(k, &((plus - minus) / (2.0 * h)));
        }
        let expected = (jn * jn.transpose()).try_inverse().expect("invertible");
        let got = motion_information(&pi, &pj, &Matrix3::identity());
        assert!((got - expected).norm() < 1e-6, "{got} vs {expected}");
    }
}
