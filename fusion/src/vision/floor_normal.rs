//! The vertical from the floor's motion (docs/design.md §6.1): where the
//! walls show no vertical edges (plain paint, concrete) the vertical
//! vanishing point has nothing to stand on, but the floor still moves under
//! the camera. Tracks of floor texture between two keyframes obey one plane
//! homography `H ~ R + t n^T / d` (normalised image coordinates), whose
//! decomposition gives the floor's normal `n` in the camera frame: the
//! vertical, the same for every pair while the mount holds. The second
//! decomposition's normal lies along the translation, which is parallel to
//! the floor for a ground robot, so it is never a candidate vertical within
//! `max_tilt_deg` of the camera's y axis.
//!
//! Each pair's normal goes through its own [`VpAccumulator`] (the same
//! start and knock rules as the vanishing points), which the front end uses
//! while no vanishing point has been accumulated.

use nalgebra::{DMatrix, Matrix3, Point2, SymmetricEigen, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use super::vanishing::VerticalEstimate;
use crate::camera::Intrinsics;

/// Settings of the floor-homography vertical.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorNormalParams {
    /// RANSAC hypotheses (four tracks each).
    pub iterations: usize,
    /// Inlier threshold on the transfer error, level-0 pixels.
    pub inlier_px: f64,
    /// The inlier threshold the fit is narrowed to around the plane found,
    /// level-0 pixels.
    pub refine_px: f64,
    /// Fewest inlier tracks for a floor homography.
    pub min_inliers: usize,
    /// Fewest inliers as a share of the tracks: the floor must be the
    /// dominant plane of the pair.
    pub min_inlier_share: f64,
    /// Below this `sigma1 - sigma3` of the normalised homography (about
    /// |t| / d) the motion is too small (or a pure rotation) for the normal
    /// to be observable.
    pub min_parallax: f64,
    /// A normal farther than this from the camera's y axis is not a floor
    /// normal, degrees (the vanishing point's `max_tilt_deg`).
    pub max_tilt_deg: f64,
    /// RANSAC seed.
    pub seed: u64,
}

impl Default for FloorNormalParams {
    fn default() -> Self {
        Self {
            iterations: 300,
            inlier_px: 1.5,
            refine_px: 0.5,
            min_inliers: 40,
            min_inlier_share: 0.3,
            min_parallax: 0.03,
            max_tilt_deg: 45.0,
            seed: 0x5eed_0f10,
        }
    }
}

/// Why a pair gives no floor normal.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FloorNormalError {
    /// Too few tracks for a homography with a margin.
    #[error("{found} tracks, at least {needed} needed")]
    TooFewTracks {
        /// Tracks given.
        found: usize,
        /// Tracks needed.
        needed: usize,
    },
    /// No plane carries enough of the tracks.
    #[error("no plane is supported by {needed} tracks (best {best})")]
    NoPlane {
        /// Best inlier count.
        best: usize,
        /// Inliers needed.
        needed: usize,
    },
    /// The camera barely translated between the frames.
    #[error("parallax {parallax:.3} below {min:.3}: the normal is unobservable")]
    NoParallax {
        /// `sigma1 - sigma3` of the normalised homography.
        parallax: f64,
        /// The minimum.
        min: f64,
    },
    /// Neither decomposition is a floor normal near the camera's y axis.
    #[error("the dominant plane is not the floor (normal {tilt_deg:.1} deg from the y axis)")]
    NotFloor {
        /// Angle of the closest candidate to the y axis, degrees.
        tilt_deg: f64,
    },
}

/// The floor normal of one keyframe pair.
///
/// `tracks` are pixel pairs (previous keyframe, this one). Returns the
/// normal as a [`VerticalEstimate`] (towards the floor) whose support is the
/// inlier count and whose `sd_deg` is the normal's standard error from the
/// homography fit's residuals.
pub fn floor_normal(
    tracks: &[(Point2<f64>, Point2<f64>)],
    intr: &Intrinsics,
    params: &FloorNormalParams,
) -> Result<VerticalEstimate, FloorNormalError> {
    floor_plane(tracks, intr, params).map(|p| p.normal)
}

/// The floor plane of one keyframe pair: its normal and the homography it
/// was decomposed from.
#[derive(Debug, Clone)]
pub struct FloorPlane {
    /// The normal, as [`floor_normal`] gives it.
    pub normal: VerticalEstimate,
    /// The floor homography, level-0 pixels of the previous keyframe to
    /// pixels of this one: what the next pair's KLT prior is learned from
    /// ([`super::floor_motion`]).
    pub h_px: Matrix3<f64>,
}

/// [`floor_normal`] with the homography.
pub fn floor_plane(
    tracks: &[(Point2<f64>, Point2<f64>)],
    intr: &Intrinsics,
    params: &FloorNormalParams,
) -> Result<FloorPlane, FloorNormalError> {
    let needed = params.min_inliers.max(8);
    if tracks.len() < needed {
        return Err(FloorNormalError::TooFewTracks {
            found: tracks.len(),
            needed,
        });
    }
    let kinv = intr.k_inv();
    let norm = |p: &Point2<f64>| {
        let v = kinv * Vector3::new(p.x, p.y, 1.0);
        Point2::new(v.x / v.z, v.y / v.z)
    };
    let pts: Vec<(Point2<f64>, Point2<f64>)> =
        tracks.iter().map(|(a, b)| (norm(a), norm(b))).collect();
    let thr = params.inlier_px / intr.fx.max(1.0);
    let thr2 = thr * thr;
    let transfer2 = |h: &Matrix3<f64>, (a, b): &(Point2<f64>, Point2<f64>)| {
        let q = h * Vector3::new(a.x, a.y, 1.0);
        if q.z.abs() < 1e-12 {
            return f64::INFINITY;
        }
        (q.x / q.z - b.x).powi(2) + (q.y / q.z - b.y).powi(2)
    };
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let n = pts.len();
    let mut best: Option<(usize, Matrix3<f64>)> = None;
    for _ in 0..params.iterations {
        let idx: [usize; 4] = std::array::from_fn(|_| rng.random_range(0..n));
        if (0..4).any(|i| (i + 1..4).any(|j| idx[i] == idx[j])) {
            continue;
        }
        let sample: Vec<_> = idx.iter().map(|&i| pts[i]).collect();
        let Some(h) = dlt(&sample) else { continue };
        let count = pts.iter().filter(|p| transfer2(&h, p) < thr2).count();
        if best.as_ref().is_none_or(|(c, _)| count > *c) {
            best = Some((count, h));
        }
    }
    let share_needed = ((params.min_inlier_share * n as f64).ceil() as usize).max(needed);
    let Some((_, mut h)) = best else {
        return Err(FloorNormalError::NoPlane {
            best: 0,
            needed: share_needed,
        });
    };
    let mut inliers: Vec<(Point2<f64>, Point2<f64>)> = Vec::new();
    for _ in 0..3 {
        inliers = pts
            .iter()
            .copied()
            .filter(|p| transfer2(&h, p) < thr2)
            .collect();
        if inliers.len() < share_needed {
            return Err(FloorNormalError::NoPlane {
                best: inliers.len(),
                needed: share_needed,
            });
        }
        match dlt(&inliers) {
            Some(r) => h = r,
            None => break,
        }
    }
    // Narrowed towards `refine_px` around the plane found: the tracks of
    // floor texture fit it to a few tenths of a pixel, while those of wall
    // texture just above the floor line, shadows and edges pass the coarse
    // threshold a pixel off and tilt the normal by tenths of a degree. Each
    // step keeps the model it starts from (a tight threshold alone would
    // let RANSAC settle on a wrong plane of a few close tracks).
    let mut step = params.inlier_px;
    while step > params.refine_px {
        step = (step * 0.7).max(params.refine_px);
        let s2 = step / intr.fx.max(1.0);
        let s2 = s2 * s2;
        let narrow: Vec<_> = pts
            .iter()
            .copied()
            .filter(|p| transfer2(&h, p) < s2)
            .collect();
        if narrow.len() < needed || 2 * narrow.len() < inliers.len() {
            break;
        }
        match dlt(&narrow) {
            Some(r) => {
                h = r;
                inliers = narrow;
            }
            None => break,
        }
    }
    let (normal, parallax) = decompose_floor_normal(&h, &inliers, params)?;
    // The normal's standard error: the transfer residual over the parallax,
    // shrunk by the root of the inliers (each constrains the plane once).
    let rms = (inliers.iter().map(|p| transfer2(&h, p)).sum::<f64>() / inliers.len() as f64).sqrt();
    let sd_deg = (rms / parallax / (inliers.len() as f64).sqrt()).to_degrees();
    let h_px = intr.k() * h * kinv;
    Ok(FloorPlane {
        normal: VerticalEstimate {
            direction: normal,
            vp: intr.k() * normal,
            inliers: Vec::new(),
            support: inliers.len() as f64,
            rms_deg: (rms / parallax).to_degrees(),
            sd_deg,
        },
        h_px,
    })
}

/// Direct linear transform of a homography from normalised point pairs
/// (`b ~ H a`), least squares over all of them; `None` when degenerate.
fn dlt(pairs: &[(Point2<f64>, Point2<f64>)]) -> Option<Matrix3<f64>> {
    let mut a = DMatrix::<f64>::zeros(2 * pairs.len().max(4), 9);
    for (r, (p, q)) in pairs.iter().enumerate() {
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        let row0 = [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u];
        let row1 = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        for c in 0..9 {
            a[(2 * r, c)] = row0[c];
            a[(2 * r + 1, c)] = row1[c];
        }
    }
    // The null vector of A^T A (9x9), its smallest eigenvector.
    let ata = a.transpose() * &a;
    let eig = SymmetricEigen::new(ata);
    let k = eig.eigenvalues.imin();
    let hv = eig.eigenvectors.column(k);
    let h = Matrix3::from_row_slice(hv.as_slice());
    (h.determinant().abs() > 1e-12 && h.iter().all(|x| x.is_finite())).then_some(h)
}

/// The floor normal from a plane homography in normalised coordinates (the
/// SVD decomposition of Faugeras and Lustman): `H` scaled so that its
/// middle singular value is 1 is `R + t n^T`; with `H^T H = V diag(s1^2, 1,
/// s3^2) V^T` the two normals are `v2 x u` for `u = (sqrt(1 - s3^2) v1 +-
/// sqrt(s1^2 - 1) v3) / sqrt(s1^2 - s3^2)`. Of the two (each up to sign)
/// the one within `max_tilt_deg` of the y axis, towards the floor, is kept;
/// the points must lie in front of the camera on its side (`n . m > 0` for
/// their rays `m`). Returns the normal and `s1 - s3`.
fn decompose_floor_normal(
    h: &Matrix3<f64>,
    inliers: &[(Point2<f64>, Point2<f64>)],
    params: &FloorNormalParams,
) -> Result<(Vector3<f64>, f64), FloorNormalError> {
    let svd = h.svd(false, false);
    let mut s = svd.singular_values.as_slice().to_vec();
    s.sort_by(|a, b| b.total_cmp(a));
    let hn = h / s[1];
    let eig = SymmetricEigen::new(hn.transpose() * hn);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let (l1, l3) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[2]]);
    let (v1, v2, v3) = (
        eig.eigenvectors.column(order[0]).into_owned(),
        eig.eigenvectors.column(order[1]).into_owned(),
        eig.eigenvectors.column(order[2]).into_owned(),
    );
    let parallax = l1.max(0.0).sqrt() - l3.max(0.0).sqrt();
    if parallax < params.min_parallax || l1 - l3 <= 1e-12 {
        return Err(FloorNormalError::NoParallax {
            parallax,
            min: params.min_parallax,
        });
    }
    let a = (1.0 - l3).max(0.0).sqrt();
    let b = (l1 - 1.0).max(0.0).sqrt();
    let d = (l1 - l3).sqrt();
    let cos_gate = params.max_tilt_deg.to_radians().cos();
    let mut closest = f64::INFINITY;
    let mut found: Option<Vector3<f64>> = None;
    for sign in [1.0, -1.0] {
        let u = (v1 * a + v3 * (sign * b)) / d;
        let Some(n0) = v2.cross(&u).try_normalize(1e-12) else {
            continue;
        };
        let mut nrm = n0;
        // The floor is below the camera: positive y in the OpenCV frame.
        if nrm.y < 0.0 {
            nrm = -nrm;
        }
        let tilt = nrm.y.clamp(-1.0, 1.0).acos();
        closest = closest.min(tilt.to_degrees());
        let in_front = inliers
            .iter()
            .filter(|(p, _)| nrm.dot(&Vector3::new(p.x, p.y, 1.0)) > 0.0)
            .count();
        if nrm.y >= cos_gate && 2 * in_front > inliers.len() {
            found = match found {
                // Both admissible (a camera pitched near 45 degrees moving
                // along its axis): the one closer to the y axis.
                Some(f) if f.y >= nrm.y => Some(f),
                _ => Some(nrm),
            };
        }
    }
    found
        .map(|n| (n, parallax))
        .ok_or(FloorNormalError::NotFloor { tilt_deg: closest })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Unit};

    /// Floor points seen from a camera `height` above the floor with the
    /// given down direction, before and after a move `t` (camera frame)
    /// and a turn `yaw` about the vertical.
    fn pair_tracks(
        intr: &Intrinsics,
        down: &Vector3<f64>,
        height: f64,
        t: Vector3<f64>,
        yaw: f64,
        noise_seed: Option<u64>,
    ) -> Vec<(Point2<f64>, Point2<f64>)> {
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(*down), yaw);
        let k = intr.k();
        let mut rng = ChaCha8Rng::seed_from_u64(noise_seed.unwrap_or(1));
        let mut out = Vec::new();
        for i in 0..40 {
            for j in 0..25 {
                let u = 40.0 + i as f64 * (intr.width as f64 - 80.0) / 40.0;
                let v = intr.height as f64 * 0.45 + j as f64 * (intr.height as f64 * 0.5) / 25.0;
                let ray = intr.k_inv() * Vector3::new(u, v, 1.0);
                let depth = height / ray.dot(down);
                if depth <= 0.0 || depth > 20.0 {
                    continue;
                }
                let x = ray * depth;
                // The camera moves by t then turns: the point in the new frame.
                let x2 = r.inverse() * (x - t);
                if x2.z <= 0.1 {
                    continue;
                }
                let q = k * x2;
                let mut b = Point2::new(q.x / q.z, q.y / q.z);
                if noise_seed.is_some() {
                    b.x += rng.random_range(-0.5..0.5);
                    b.y += rng.random_range(-0.5..0.5);
                }
                out.push((Point2::new(u, v), b));
            }
        }
        out
    }

    fn down_at(tilt_deg: f64, roll_deg: f64) -> Vector3<f64> {
        Rotation3::from_euler_angles(tilt_deg.to_radians(), 0.0, roll_deg.to_radians())
            * Vector3::y()
    }

    #[test]
    fn recovers_the_floor_normal_of_tilted_cameras() {
        let intr = Intrinsics::paper_dataset();
        for (tilt, roll) in [(0.0, 0.0), (15.0, 3.0), (30.0, -4.0), (35.0, 5.0)] {
            let down = down_at(tilt, roll);
            // Forward along the floor (perpendicular to the normal).
            let fwd = (Vector3::z() - down * Vector3::z().dot(&down)).normalize();
            let tracks = pair_tracks(&intr, &down, 0.8, fwd * 0.15, 0.05, Some(7));
            let e = floor_normal(&tracks, &intr, &FloorNormalParams::default())
                .unwrap_or_else(|e| panic!("tilt {tilt}: {e}"));
            let err = super::super::vanishing::angle_deg(&e.direction, &down);
            assert!(err < 0.5, "tilt {tilt} roll {roll}: {err} deg off");
            assert!(e.sd_deg > 0.0 && e.sd_deg < 0.5, "sd {}", e.sd_deg);
        }
    }

    #[test]
    fn a_turn_in_place_gives_no_normal() {
        let intr = Intrinsics::paper_dataset();
        let down = down_at(20.0, 0.0);
        let tracks = pair_tracks(&intr, &down, 0.8, Vector3::zeros(), 0.2, None);
        let r = floor_normal(&tracks, &intr, &FloorNormalParams::default());
        assert!(
            matches!(r, Err(FloorNormalError::NoParallax { .. })),
            "{r:?}"
        );
    }

    #[test]
    fn too_few_tracks_is_an_error() {
        let intr = Intrinsics::paper_dataset();
        let r = floor_normal(&[], &intr, &FloorNormalParams::default());
        assert!(matches!(r, Err(FloorNormalError::TooFewTracks { .. })));
    }
}
