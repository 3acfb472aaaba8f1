//! Motion cues of one keyframe pair (eq. 3-5) and the floor's above-view motion.
//!
//! For a floor point seen in keyframes `i` and `j`, eq. 3 in the world frame is
//! `q_j = R q_i + w`, `w = (1/d) R_phi^T (R o + t - o)`: every floor track of
//! the pair shares `w`. With `R != I`, `p_s = (I-R)^-1 (q_j - R q_i)` and
//! `p_d = (I-R)^-1 t` satisfy `p_d = d R_phi p_s + o` (eq. 4-5).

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

    /// `p_s` of one track (above-view points in `i` and `j`), eq. 5.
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

/// [`fit_floor_motion_adaptive`]: after the given gates, rounds whose gate
/// is this many robust standard deviations of the inliers' transfer errors.
pub const ADAPTIVE_GATE_SIGMAS: f64 = 3.0;
/// The adaptive gate never goes below this (pixels): sub-pixel KLT noise is
/// not modelled more finely than that.
pub const ADAPTIVE_GATE_MIN_PX: f64 = 0.5;
/// At most this many adaptive rounds.
pub const ADAPTIVE_ROUNDS: usize = 4;

/// Fits the floor's above-view motion of a pair starting from a predicted
/// `(theta, w)`: gate the pixel transfer error, fit, re-gate (`gates` in px,
/// loosest first). [`fit_floor_motion_adaptive`] also tightens the gate to
/// the inliers' own noise, which the motion cues need.
pub fn fit_floor_motion(
    td: &TopDown,
    tracks: &[Track],
    theta0: f64,
    w0: Vector2<f64>,
    gates: &[f64],
) -> Option<FloorMotion> {
    fit_floor_motion_rounds(td, tracks, theta0, w0, gates, 0)
}

/// [`fit_floor_motion`] through `gates`, then tightens the gate to the
/// inliers' own noise ([`ADAPTIVE_GATE_SIGMAS`] robust standard deviations, at least
/// [`ADAPTIVE_GATE_MIN_PX`], never looser than the last given gate).
///
/// Why the adaptive rounds: a point at height `h` above the floor moves in
/// the above view like a floor point of a camera `d - h` high, i.e. by
/// `w d / (d - h)` instead of `w`. Its pixel transfer error is that excess
/// parallax, which is small when the pair barely translates (the robot
/// turning on the spot): on the simulator's `bump` corridor, corners of the
/// brick courses 8 and 16 cm up the walls pass a 3 px gate in such pairs
/// with excesses of 1-4 px, a quarter of the inliers, all on the same side
/// (`|w|` too long by 1.5 %, its heading off by 1.8 deg, hence the camera
/// height 12-16 mm low and the yaw biased). Their excess is tens of times
/// the floor points' KLT noise, so a gate at the inliers' own noise level
/// removes them; the fixed gates stay what they were for noisy images.
pub fn fit_floor_motion_adaptive(
    td: &TopDown,
    tracks: &[Track],
    theta0: f64,
    w0: Vector2<f64>,
    gates: &[f64],
) -> Option<FloorMotion> {
    fit_floor_motion_rounds(td, tracks, theta0, w0, gates, ADAPTIVE_ROUNDS)
}

/// The fixed `gates`, then at most `adaptive` rounds at the inliers' noise.
fn fit_floor_motion_rounds(
    td: &TopDown,
    tracks: &[Track],
    theta0: f64,
    w0: Vector2<f64>,
    gates: &[f64],
    adaptive: usize,
) -> Option<FloorMotion> {
    let q: Vec<Option<(Vector2<f64>, Vector2<f64>)>> = tracks
        .iter()
        .map(|t| Some((td.to_q(&t.0)?, td.to_q(&t.1)?)))
        .collect();
    let usable = q.iter().filter(|x| x.is_some()).count();
    let mut fit = FloorFit {
        td,
        tracks,
        q: &q,
        usable,
        a: Vec::new(),
        b: Vec::new(),
        wt: Vec::new(),
    };
    let mut last: Option<FloorMotion> = None;
    let (mut theta, mut w) = (theta0, w0);
    for &gate in gates {
        match fit.round(theta, w, gate) {
            Some(f) => {
                theta = f.theta;
                w = f.w;
                last = Some(f);
            }
            None => return last,
        }
    }
    let Some(mut gate) = gates.last().copied() else {
        return last;
    };
    for _ in 0..adaptive {
        let Some(cur) = last else { break };
        // Transfer errors of the inliers under the latest fit.
        let r = rot2(cur.theta);
        let mut errs: Vec<f64> = tracks
            .iter()
            .zip(&q)
            .filter_map(|(tr, qq)| {
                let (qi, _) = qq.as_ref()?;
                let e = (td.to_px(&(r * qi + cur.w))? - tr.1).norm();
                (e < gate).then_some(e)
            })
            .collect();
        if errs.len() < 3 {
            break;
        }
        let mid = errs.len() / 2;
        let (_, median, _) = errs.select_nth_unstable_by(mid, f64::total_cmp);
        // The median of a 2D Gaussian error's norm is 1.1774 sigma.
        let sigma = *median / 1.1774;
        let next = (ADAPTIVE_GATE_SIGMAS * sigma).clamp(ADAPTIVE_GATE_MIN_PX, gate);
        if next >= gate * 0.95 {
            break;
        }
        gate = next;
        match fit.round(cur.theta, cur.w, gate) {
            Some(f) => last = Some(f),
            None => break,
        }
    }
    last
}

/// Scratch state of [`fit_floor_motion`]'s rounds.
struct FloorFit<'a> {
    td: &'a TopDown,
    tracks: &'a [Track],
    q: &'a [Option<(Vector2<f64>, Vector2<f64>)>],
    usable: usize,
    a: Vec<Vector2<f64>>,
    b: Vec<Vector2<f64>>,
    wt: Vec<f64>,
}

impl FloorFit<'_> {
    /// One round: the tracks whose transfer error under `(theta, w)` is
    /// below `gate` (px), fitted; `None` with fewer than 3.
    fn round(&mut self, theta: f64, w: Vector2<f64>, gate: f64) -> Option<FloorMotion> {
        self.a.clear();
        self.b.clear();
        self.wt.clear();
        let r = rot2(theta);
        let mut sq = 0.0;
        for (tr, qq) in self.tracks.iter().zip(self.q) {
            let Some((qi, qj)) = qq else { continue };
            let Some(pj) = self.td.to_px(&(r * qi + w)) else {
                continue;
            };
            let e2 = (pj - tr.1).norm_squared();
            if e2 < gate * gate {
                self.a.push(*qi);
                self.b.push(*qj);
                self.wt.push(q_weight(qi).min(q_weight(qj)));
                sq += e2;
            }
        }
        if self.a.len() < 3 {
            return None;
        }
        let (th, ww) = fit_rigid2(&self.a, &self.b, &self.wt)?;
        // Residual spread of the fit in the above view, for w's variance.
        let r2 = rot2(th);
        let sw: f64 = self.wt.iter().sum();
        let mut res = 0.0;
        for ((pa, pb), wi) in self.a.iter().zip(&self.b).zip(&self.wt) {
            res += wi * (pb - (r2 * pa + ww)).norm_squared();
        }
        let n = self.a.len() as f64;
        let sigma2 = res / sw.max(1e-300) * n / (n - 3.0).max(1.0) * 0.5;
        Some(FloorMotion {
            theta: th,
            w: ww,
            inliers: self.a.len(),
            usable: self.usable,
            rms_px: (sq / n).sqrt(),
            w_variance: sigma2 / n,
        })
    }
}

/// Bottom-of-image sampling weight of a pixel (`(v / height)^power`).
#[inline]
pub fn bottom_weight(px: &Point2<f64>, height: f64, power: f64) -> f64 {
    (px.y / height).clamp(0.0, 1.0).powf(power).max(1e-6)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Tracks of pixels in `x` x `y` whose above-view points move by
    /// `(r, w)`, with uniform noise of +-0.17 px (0.1 px rms) per axis.
    fn tracks(
        td: &TopDown,
        k: &Intrinsics,
        (r, w): (&Matrix2<f64>, Vector2<f64>),
        (x, y): (std::ops::Range<f64>, std::ops::Range<f64>),
        n: usize,
        rng: &mut ChaCha8Rng,
    ) -> Vec<Track> {
        let mut out = Vec::new();
        for _ in 0..n {
            let px = Point2::new(rng.random_range(x.clone()), rng.random_range(y.clone()));
            let Some(pj) = td.to_q(&px).and_then(|q| td.to_px(&(r * q + w))) else {
                continue;
            };
            let noise = Vector2::new(rng.random_range(-0.17..0.17), rng.random_range(-0.17..0.17));
            let pj = pj + noise;
            if pj.x >= 0.0 && pj.y >= 0.0 && pj.x < f64::from(k.width) && pj.y < f64::from(k.height)
            {
                out.push((px, pj));
            }
        }
        out
    }

    /// A pair of the robot turning nearly on the spot (9.5 deg, 5 cm): floor
    /// tracks plus a quarter as many corners 8 cm up a wall on the right.
    /// The wall points' excess parallax (a few px) passes the fixed 3 px gate
    /// and lengthens `w`; the adaptive rounds remove it.
    #[test]
    fn points_low_on_a_wall_do_not_bias_the_floor_motion() {
        let k = Intrinsics::paper_dataset();
        let tilt = 19f64.to_radians();
        let down = Vector3::new(0.02, tilt.cos(), tilt.sin());
        let r_g = crate::vision::topdown::TopDown::from_vertical(&k, &down)
            .expect("vertical")
            .r_g;
        let td = TopDown::new(&k, &r_g);
        let (d, h) = (0.9, 0.08);
        let theta = -9.5f64.to_radians();
        let w = Vector2::new(0.04, -0.036);
        let r = rot2(theta);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut all = tracks(
            &td,
            &k,
            (&r, w),
            (0.0..1500.0, 600.0..1080.0),
            400,
            &mut rng,
        );
        // A point `h` above the floor moves by `w d / (d - h)` in the above view.
        let wall = tracks(
            &td,
            &k,
            (&r, w * d / (d - h)),
            (1200.0..1700.0, 550.0..900.0),
            100,
            &mut rng,
        );
        let mut excess: Vec<f64> = wall
            .iter()
            .filter_map(|t| transfer_error(&td, &r, &w, t))
            .collect();
        excess.sort_by(f64::total_cmp);
        println!(
            "{} floor, {} wall tracks; excess {:?}",
            all.len(),
            wall.len(),
            excess.iter().step_by(10).collect::<Vec<_>>()
        );
        all.extend(wall);
        let gates = [25.0, 9.0, 3.0];
        let scale_err = |f: &FloorMotion| (f.w.norm() / w.norm() - 1.0) * 100.0;
        let heading_err = |f: &FloorMotion| {
            crate::geometry::wrap_angle(f.w.y.atan2(f.w.x) - w.y.atan2(w.x)).to_degrees()
        };
        let fixed = fit_floor_motion(&td, &all, theta, w, &gates).expect("fits");
        let adaptive = fit_floor_motion_adaptive(&td, &all, theta, w, &gates).expect("fits");
        println!(
            "fixed gates: {:+.3} % / {:+.3} deg, {} inliers; adaptive: {:+.3} % / {:+.3} deg, {} inliers",
            scale_err(&fixed),
            heading_err(&fixed),
            fixed.inliers,
            scale_err(&adaptive),
            heading_err(&adaptive),
            adaptive.inliers
        );
        // (Through the fitted turn the bias shows in both the length and the
        // heading of `w`.)
        assert!(
            scale_err(&fixed).abs() > 0.3 && heading_err(&fixed).abs() > 0.3,
            "the wall points bias the fixed gates"
        );
        assert!(scale_err(&adaptive).abs() < 0.1, "{}", scale_err(&adaptive));
        assert!(
            heading_err(&adaptive).abs() < 0.1,
            "{}",
            heading_err(&adaptive)
        );
        assert!((adaptive.theta - theta).abs() < 1e-3);
    }
}
