//! The vertical from the axis of a turn (docs/design.md §6.1): a ground
//! robot turns about the floor's normal, so the camera's rotation between
//! two keyframes of a turn is a rotation about the vertical, whatever the
//! scene shows. A nearly level camera before concrete or brick walls has
//! neither vertical edges enough for a vanishing point nor a floor near
//! enough for the floor's homography, but its tracks (on walls, floor and
//! clutter alike) still give the rotation between the frames.
//!
//! The LiDAR measures the turn's angle, not its sense in the camera (that
//! is the handedness), so the model is the planar motion of a known angle:
//! the rotation `R = rot(v, s theta)` with `s = +-1`, and a translation
//! `t` perpendicular to `v` (the robot moves on the floor). Each track's
//! unit rays satisfy the epipolar constraint `t . (R m_i x m_j) = 0`
//! (eq. 6 with `E = [t]x R`), an angle in radians. Unknown are the vertical
//! (2 degrees of freedom), the sense, the translation's direction in the
//! floor (1) and, to absorb the LiDAR's error, the angle itself: a coarse
//! search over every vertical within `max_tilt_deg` of the camera's y axis
//! (both senses, the translation solved in closed form), then Gauss-Newton
//! on the robust residuals. The axis is observable in proportion to the
//! angle: a turn of 10 deg with tracks precise to 0.3 px gives it to a few
//! hundredths of a degree.

use nalgebra::{Matrix2, Matrix4, Point2, Rotation3, SymmetricEigen, Unit, Vector3, Vector4};
use thiserror::Error;

use super::vanishing::VerticalEstimate;
use crate::camera::Intrinsics;

/// Settings of the turn-axis vertical.
#[derive(Debug, Clone, PartialEq)]
pub struct TurnAxisParams {
    /// Pairs that turn less than this (by the LiDAR) are not used, degrees:
    /// the axis's error grows as the inverse of the angle.
    pub min_turn_deg: f64,
    /// Verticals farther than this from the camera's y axis are not
    /// searched, degrees (the vanishing point's `max_tilt_deg`).
    pub max_tilt_deg: f64,
    /// Spacing of the coarse search's verticals, degrees.
    pub grid_deg: f64,
    /// Tracks the coarse search evaluates (evenly taken from all).
    pub coarse_tracks: usize,
    /// Scale of the coarse search's Cauchy cost, level-0 pixels: wide
    /// enough that a vertical half a grid step off still has a slope.
    pub coarse_px: f64,
    /// Inlier threshold on the epipolar angle, level-0 pixels.
    pub inlier_px: f64,
    /// Fewest inlier tracks.
    pub min_inliers: usize,
    /// Fewest inliers as a share of the tracks: the rigid motion must be
    /// the tracks' motion, not that of a few of them.
    pub min_inlier_share: f64,
    /// The turn the images give may differ from the LiDAR's by at most
    /// this, degrees (otherwise the fit is of something else).
    pub max_turn_mismatch_deg: f64,
}

impl Default for TurnAxisParams {
    fn default() -> Self {
        Self {
            min_turn_deg: 2.0,
            max_tilt_deg: 45.0,
            grid_deg: 3.0,
            coarse_tracks: 150,
            coarse_px: 6.0,
            inlier_px: 1.5,
            min_inliers: 40,
            min_inlier_share: 0.5,
            max_turn_mismatch_deg: 1.5,
        }
    }
}

/// Why a pair gives no turn axis.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TurnAxisError {
    /// The pair turned too little for the axis to be observable.
    #[error("the pair turned {deg:.1} deg, at least {min:.1} needed")]
    SmallTurn {
        /// The LiDAR's turn, degrees.
        deg: f64,
        /// The minimum.
        min: f64,
    },
    /// Too few tracks.
    #[error("{found} tracks, at least {needed} needed")]
    TooFewTracks {
        /// Tracks given.
        found: usize,
        /// Tracks needed.
        needed: usize,
    },
    /// No planar motion of the LiDAR's angle fits enough of the tracks.
    #[error("no turn fits {needed} tracks (best {best})")]
    NoConsensus {
        /// Best inlier count.
        best: usize,
        /// Inliers needed.
        needed: usize,
    },
    /// The images turned by another angle than the LiDAR.
    #[error("the images turn {image_deg:.2} deg, the LiDAR {lidar_deg:.2} deg")]
    TurnMismatch {
        /// The fitted angle, degrees.
        image_deg: f64,
        /// The LiDAR's, degrees.
        lidar_deg: f64,
    },
    /// The fit's axis left the searched cone or its covariance is singular.
    #[error("the turn's axis is not determined")]
    Unobservable,
}

/// One pair's turn axis.
#[derive(Debug, Clone)]
pub struct TurnAxis {
    /// The axis as a vertical (towards the floor); its support is the
    /// inlier count, its `sd_deg` the standard error from the fit.
    pub vertical: VerticalEstimate,
    /// The fitted angle, radians, positive: the magnitude the LiDAR's is
    /// checked against.
    pub angle_rad: f64,
    /// Whether the camera turned the same way as the LiDAR about the
    /// vertical (towards the floor) as the rotation `R` of the tracks'
    /// model takes it: a handedness cue, for diagnosis.
    pub positive: bool,
}

/// Unit rays of the tracks, `K^-1 p` normalised.
fn rays(
    tracks: &[(Point2<f64>, Point2<f64>)],
    intr: &Intrinsics,
) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let kinv = intr.k_inv();
    tracks
        .iter()
        .map(|(a, b)| {
            (
                (kinv * Vector3::new(a.x, a.y, 1.0)).normalize(),
                (kinv * Vector3::new(b.x, b.y, 1.0)).normalize(),
            )
        })
        .collect()
}

/// An orthonormal pair spanning the plane perpendicular to `v`.
fn plane_basis(v: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let seed = if v.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::z()
    };
    let f1 = (seed - v * seed.dot(v)).normalize();
    (f1, v.cross(&f1))
}

/// The translation direction (perpendicular to `v`) that best satisfies
/// the epipolar constraints whose normals `R m_i x m_j` are `normals`, in
/// closed form: the smallest eigenvector of their 2x2 scatter in the plane.
fn best_translation(normals: &[Vector3<f64>], v: &Vector3<f64>) -> Vector3<f64> {
    let (f1, f2) = plane_basis(v);
    let mut m = Matrix2::zeros();
    for a in normals {
        let b = nalgebra::Vector2::new(a.dot(&f1), a.dot(&f2));
        m += b * b.transpose();
    }
    let eig = SymmetricEigen::new(m);
    let k = eig.eigenvalues.imin();
    let c = eig.eigenvectors.column(k);
    (f1 * c[0] + f2 * c[1]).normalize()
}

/// The residuals `t . (R m_i x m_j)` of a motion.
fn residuals(
    rays: &[(Vector3<f64>, Vector3<f64>)],
    r: Rotation3<f64>,
    t: Vector3<f64>,
) -> impl Iterator<Item = f64> + '_ {
    rays.iter().map(move |(mi, mj)| t.dot(&(r * mi).cross(mj)))
}

/// The motion of the fit's parameters `(alpha, gamma, dtheta, phi)` about
/// a base: the vertical tilted by `alpha, gamma` along its tangent basis,
/// the signed angle `theta + dtheta`, the translation turned by `phi` about
/// the vertical and made perpendicular to the new one.
#[derive(Debug, Clone, Copy)]
struct Base {
    v: Vector3<f64>,
    theta: f64,
    t: Vector3<f64>,
}

impl Base {
    fn motion(&self, p: &Vector4<f64>) -> (Vector3<f64>, Rotation3<f64>, Vector3<f64>) {
        let (e1, e2) = plane_basis(&self.v);
        let v = (self.v + e1 * p[0] + e2 * p[1]).normalize();
        let r = Rotation3::from_axis_angle(&Unit::new_unchecked(v), self.theta + p[2]);
        let t0 = self.t * p[3].cos() + self.v.cross(&self.t) * p[3].sin();
        let t = (t0 - v * t0.dot(&v))
            .try_normalize(1e-12)
            .unwrap_or(plane_basis(&v).0);
        (v, r, t)
    }
}

/// The vertical from the camera's rotation over one keyframe pair.
///
/// `tracks` are pixel pairs (previous keyframe, this one); `lidar_turn_rad`
/// is the LiDAR's heading change over the same pair (its sign is not used).
pub fn turn_axis(
    tracks: &[(Point2<f64>, Point2<f64>)],
    intr: &Intrinsics,
    lidar_turn_rad: f64,
    params: &TurnAxisParams,
) -> Result<TurnAxis, TurnAxisError> {
    let theta = lidar_turn_rad.abs();
    if !theta.is_finite() {
        return Err(TurnAxisError::Unobservable);
    }
    if theta.to_degrees() < params.min_turn_deg {
        return Err(TurnAxisError::SmallTurn {
            deg: theta.to_degrees(),
            min: params.min_turn_deg,
        });
    }
    let needed = params.min_inliers.max(8);
    if tracks.len() < needed {
        return Err(TurnAxisError::TooFewTracks {
            found: tracks.len(),
            needed,
        });
    }
    // Only finite tracks (a non-finite one would poison the eigen solves).
    let all: Vec<_> = rays(tracks, intr)
        .into_iter()
        .filter(|(a, b)| a.iter().chain(b.iter()).all(|x| x.is_finite()))
        .collect();
    if all.len() < needed {
        return Err(TurnAxisError::TooFewTracks {
            found: all.len(),
            needed,
        });
    }
    let f = intr.fx.max(1.0);

    // Coarse: every vertical of the cone on a grid, both senses, with the
    // translation in closed form and a Cauchy cost on a subset of tracks.
    let stride = all.len().div_ceil(params.coarse_tracks.max(1)).max(1);
    let subset: Vec<_> = all.iter().step_by(stride).copied().collect();
    let c2 = (params.coarse_px / f).powi(2);
    let span = params.max_tilt_deg.to_radians().tan();
    let step = params.grid_deg.to_radians().tan().max(1e-3);
    let n = (span / step).ceil() as i64;
    let cos_max = params.max_tilt_deg.to_radians().cos();
    let mut best: Option<(f64, Base)> = None;
    let mut normals = Vec::with_capacity(subset.len());
    for ia in -n..=n {
        for ic in -n..=n {
            let v = Vector3::new(ia as f64 * step, 1.0, ic as f64 * step).normalize();
            if v.y < cos_max {
                continue;
            }
            for s in [1.0, -1.0] {
                let r = Rotation3::from_axis_angle(&Unit::new_unchecked(v), s * theta);
                // The constraints' normals once, for the translation and
                // the cost alike.
                normals.clear();
                normals.extend(subset.iter().map(|(mi, mj)| (r * mi).cross(mj)));
                let t = best_translation(&normals, &v);
                let cost: f64 = normals
                    .iter()
                    .map(|a| {
                        let e = t.dot(a);
                        (1.0 + e * e / c2).ln()
                    })
                    .sum();
                if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                    best = Some((
                        cost,
                        Base {
                            v,
                            theta: s * theta,
                            t,
                        },
                    ));
                }
            }
        }
    }
    let Some((_, mut base)) = best else {
        return Err(TurnAxisError::Unobservable);
    };

    // Fine: Gauss-Newton on every track, its weights from a Cauchy cost
    // whose scale narrows to the inlier threshold, then truncated there.
    let thr = params.inlier_px / f;
    let scales = [
        params.coarse_px,
        3.0,
        params.inlier_px,
        params.inlier_px,
        params.inlier_px,
    ];
    let mut jtj = Matrix4::zeros();
    let mut sigma2 = 0.0;
    let mut inliers = 0usize;
    for (round, px) in scales
        .iter()
        .chain(std::iter::repeat_n(&params.inlier_px, 3))
        .enumerate()
    {
        let c2 = (px / f).powi(2);
        let truncated = round >= 3;
        let zero = Vector4::zeros();
        let (_, r0, t0) = base.motion(&zero);
        let r_now: Vec<f64> = residuals(&all, r0, t0).collect();
        let w: Vec<f64> = r_now
            .iter()
            .map(|e| {
                if truncated {
                    if e.abs() < thr {
                        1.0
                    } else {
                        0.0
                    }
                } else {
                    1.0 / (1.0 + e * e / c2)
                }
            })
            .collect();
        // The Jacobian by central differences (the parameters are angles
        // of a few degrees at most).
        const H: f64 = 1e-6;
        let mut cols: [Vec<f64>; 4] = Default::default();
        for (k, col) in cols.iter_mut().enumerate() {
            let mut dp = Vector4::zeros();
            dp[k] = H;
            let (_, rp, tp) = base.motion(&dp);
            let (_, rm, tm) = base.motion(&(-dp));
            *col = residuals(&all, rp, tp)
                .zip(residuals(&all, rm, tm))
                .map(|(a, b)| (a - b) / (2.0 * H))
                .collect();
        }
        let mut a = Matrix4::zeros();
        let mut g = Vector4::zeros();
        let (mut ss, mut sw) = (0.0, 0.0);
        for i in 0..all.len() {
            if w[i] == 0.0 {
                continue;
            }
            let j = Vector4::new(cols[0][i], cols[1][i], cols[2][i], cols[3][i]);
            a += j * j.transpose() * w[i];
            g += j * (w[i] * r_now[i]);
            ss += w[i] * r_now[i] * r_now[i];
            sw += w[i];
        }
        inliers = r_now.iter().filter(|e| e.abs() < thr).count();
        jtj = a;
        sigma2 = if sw > 4.0 {
            ss / (sw - 4.0)
        } else {
            f64::INFINITY
        };
        // Damped: the translation's direction is unobservable on a turn in
        // place (all residuals vanish with the rotation right).
        let damp = a.trace() * 1e-9 + 1e-18;
        let Some(dp) = (a + Matrix4::identity() * damp)
            .try_inverse()
            .map(|inv| -(inv * g))
        else {
            return Err(TurnAxisError::Unobservable);
        };
        if !dp.iter().all(|x| x.is_finite()) {
            return Err(TurnAxisError::Unobservable);
        }
        // A step of more than a few degrees is not a refinement.
        let dp = if dp.norm() > 0.1 {
            dp * (0.1 / dp.norm())
        } else {
            dp
        };
        let (v, _, t) = base.motion(&dp);
        base = Base {
            v,
            theta: base.theta + dp[2],
            t,
        };
    }
    let share_needed = ((params.min_inlier_share * all.len() as f64).ceil() as usize).max(needed);
    if inliers < share_needed {
        return Err(TurnAxisError::NoConsensus {
            best: inliers,
            needed: share_needed,
        });
    }
    let angle = base.theta.abs();
    if (angle - theta).abs().to_degrees() > params.max_turn_mismatch_deg {
        return Err(TurnAxisError::TurnMismatch {
            image_deg: angle.to_degrees(),
            lidar_deg: theta.to_degrees(),
        });
    }
    // Towards the floor; the sense flips with the axis.
    let (v, positive) = if base.v.y < 0.0 {
        (-base.v, base.theta < 0.0)
    } else {
        (base.v, base.theta > 0.0)
    };
    if v.y < cos_max {
        return Err(TurnAxisError::Unobservable);
    }
    // The vertical's standard error: the tangent block of the inverse
    // information (the other two parameters marginalised).
    let cov = jtj
        .try_inverse()
        .filter(|c| c.iter().all(|x| x.is_finite()))
        .map(|c| c * sigma2);
    let sd = match cov {
        Some(c) if c[(0, 0)] >= 0.0 && c[(1, 1)] >= 0.0 && sigma2.is_finite() => {
            (c[(0, 0)] + c[(1, 1)]).sqrt()
        }
        _ => return Err(TurnAxisError::Unobservable),
    };
    Ok(TurnAxis {
        vertical: VerticalEstimate {
            direction: v,
            vp: intr.k() * v,
            inliers: Vec::new(),
            support: inliers as f64,
            rms_deg: sigma2.sqrt().to_degrees(),
            sd_deg: sd.to_degrees(),
        },
        angle_rad: angle,
        positive,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::vanishing::angle_deg;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn intr() -> Intrinsics {
        Intrinsics::paper_dataset()
    }

    /// Tracks of random points 1-6 m in front of a camera that turns by
    /// `theta` about `v` and moves by `t`, with pixel noise.
    fn scene(
        v: Vector3<f64>,
        theta: f64,
        t: Vector3<f64>,
        n: usize,
        noise_px: f64,
        outliers: usize,
        seed: u64,
    ) -> Vec<(Point2<f64>, Point2<f64>)> {
        let k = intr();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(v), theta);
        let mut out = Vec::new();
        while out.len() < n {
            let px = Point2::new(rng.random_range(0.0..1920.0), rng.random_range(0.0..1080.0));
            let depth = rng.random_range(1.0..6.0);
            let x_i = k.k_inv() * Vector3::new(px.x, px.y, 1.0) * depth;
            let x_j = r * x_i + t;
            if x_j.z < 0.2 {
                continue;
            }
            let q = k.k() * x_j;
            let pj = Point2::new(q.x / q.z, q.y / q.z);
            if !(0.0..1920.0).contains(&pj.x) || !(0.0..1080.0).contains(&pj.y) {
                continue;
            }
            let nz = |rng: &mut ChaCha8Rng| rng.random_range(-noise_px..noise_px);
            out.push((px, Point2::new(pj.x + nz(&mut rng), pj.y + nz(&mut rng))));
        }
        for _ in 0..outliers {
            let a = Point2::new(rng.random_range(0.0..1920.0), rng.random_range(0.0..1080.0));
            let b = Point2::new(
                a.x + rng.random_range(-80.0..80.0),
                a.y + rng.random_range(-30.0..30.0),
            );
            out.push((a, b));
        }
        out
    }

    fn tilted(tilt_deg: f64, roll_deg: f64) -> Vector3<f64> {
        let r = Rotation3::from_euler_angles(tilt_deg.to_radians(), 0.0, roll_deg.to_radians());
        r * Vector3::y()
    }

    #[test]
    fn the_axis_of_a_turn_is_the_vertical() {
        for (tilt, roll, theta_deg, seed) in [
            (0.0, 0.0, 10.0, 1),
            (3.0, -2.0, 6.0, 2),
            (25.0, 4.0, -11.0, 3),
            (-8.0, 1.0, 8.0, 4),
            (40.0, -5.0, 5.0, 5),
        ] {
            let v = tilted(tilt, roll);
            let theta = f64::to_radians(theta_deg);
            // The translation lies in the floor: perpendicular to v.
            let (f1, f2) = plane_basis(&v);
            let t = f1 * 0.04 + f2 * 0.12;
            let tracks = scene(v, theta, t, 300, 0.4, 40, seed);
            let lidar = (theta + 0.3f64.to_radians()).abs();
            let got = turn_axis(&tracks, &intr(), lidar, &TurnAxisParams::default())
                .unwrap_or_else(|e| panic!("tilt {tilt}: {e}"));
            let err = angle_deg(&got.vertical.direction, &v);
            assert!(
                err < 0.1,
                "tilt {tilt} roll {roll} turn {theta_deg}: {err:.3} deg off"
            );
            assert!(got.vertical.direction.y > 0.0);
            assert!(
                err < 4.0 * got.vertical.sd_deg.max(0.005),
                "tilt {tilt}: {err:.3} deg off with sd {:.4}",
                got.vertical.sd_deg
            );
            assert!((got.angle_rad - theta.abs()).abs().to_degrees() < 0.2);
            assert!(got.vertical.support >= 280.0, "{}", got.vertical.support);
        }
    }

    #[test]
    fn a_turn_in_place_without_translation_gives_the_axis() {
        let v = tilted(5.0, 1.0);
        let tracks = scene(v, 0.15, Vector3::zeros(), 200, 0.3, 0, 7);
        let got = turn_axis(&tracks, &intr(), 0.15, &TurnAxisParams::default()).expect("axis");
        assert!(angle_deg(&got.vertical.direction, &v) < 0.1);
    }

    #[test]
    fn a_straight_pair_or_a_wrong_angle_gives_none() {
        let v = tilted(5.0, 0.0);
        let tracks = scene(v, 0.01, Vector3::new(0.0, 0.0, 0.15), 200, 0.3, 0, 8);
        assert!(matches!(
            turn_axis(&tracks, &intr(), 0.01, &TurnAxisParams::default()),
            Err(TurnAxisError::SmallTurn { .. })
        ));
        // Tracks that are not numbers are errors, not a panic.
        let bad = vec![(Point2::new(f64::NAN, 1.0), Point2::new(2.0, 3.0)); 100];
        assert!(matches!(
            turn_axis(&bad, &intr(), 0.1, &TurnAxisParams::default()),
            Err(TurnAxisError::TooFewTracks { found: 0, .. })
        ));
        assert!(turn_axis(&bad, &intr(), f64::NAN, &TurnAxisParams::default()).is_err());
        // The images turn 10 deg, the LiDAR says 4.5: no axis.
        let tracks = scene(v, 0.1745, Vector3::new(0.05, 0.0, 0.02), 200, 0.3, 0, 9);
        let got = turn_axis(&tracks, &intr(), 0.0785, &TurnAxisParams::default());
        assert!(got.is_err(), "{got:?}");
    }

    /// Through the front end: with no vanishing point and no floor, three
    /// turning pairs give the vertical; after a knock three more declare
    /// the change and the vertical follows the new mount.
    #[test]
    fn the_front_end_takes_its_vertical_from_the_turns_and_follows_a_knock() {
        use crate::vision::frontend::{FrontEnd, FrontEndParams};
        use crate::vision::vanishing::VpUpdate;
        let mut fe = FrontEnd::new(intr(), FrontEndParams::default());
        let turn = |fe: &mut FrontEnd, v: Vector3<f64>, deg: f64, seed: u64| {
            let (f1, f2) = plane_basis(&v);
            let tracks = scene(
                v,
                deg.to_radians(),
                f1 * 0.1 + f2 * 0.05,
                250,
                0.3,
                10,
                seed,
            );
            fe.observe_turn(&tracks, deg.to_radians()).expect("axis").0
        };
        let a = tilted(4.0, 1.0);
        assert!(fe.vertical().is_none());
        let ups: Vec<_> = (0..3)
            .map(|k| turn(&mut fe, a, 6.0 + k as f64, k))
            .collect();
        assert_eq!(
            ups,
            [VpUpdate::Rejected, VpUpdate::Rejected, VpUpdate::Accepted]
        );
        let v = fe.vertical().expect("a vertical from the turns");
        assert!(angle_deg(&v, &a) < 0.05, "{}", angle_deg(&v, &a));
        assert!(fe.vertical_standard_error_deg().is_some());
        // A knock of 6 deg: held back twice, then the change.
        let b = tilted(10.0, -1.0);
        let ups: Vec<_> = (0..3)
            .map(|k| turn(&mut fe, b, -7.0 - k as f64, 10 + k))
            .collect();
        assert_eq!(
            ups,
            [VpUpdate::Rejected, VpUpdate::Rejected, VpUpdate::Changed]
        );
        let v = fe.vertical().expect("the new vertical");
        assert!(angle_deg(&v, &b) < 0.05, "{}", angle_deg(&v, &b));
        assert_eq!(fe.turn_accumulator().changes(), 1);
    }
}
