//! The robot's motion: stop-and-go along a smooth path, keyframes at rest.
//!
//! The robot drives at constant speed (turn rate limited) between keyframes
//! and rests `dwell_s` at each, where the LiDAR revolution and the camera
//! frame of the keyframe are taken (as the paper's robot stopped every
//! 10-20 cm). Between keyframes it keeps moving, so streaming scans taken
//! then show the motion distortion a real spinning LiDAR has.

use crate::scenario::{LidarSpec, TrajectorySpec};
use layoutd_fusion::geometry::{wrap_angle, Se2};
use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Lead time between arriving at a keyframe and starting its revolution, s.
const SETTLE_S: f64 = 0.05;

/// One keyframe: where and when the robot rests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keyframe {
    /// 1-based number, as the dataset's file names.
    pub number: usize,
    /// The LiDAR's pose in the world frame (physical LiDAR frame: x forward,
    /// y left, z up).
    pub pose: Se2,
    /// Arrival time, ns.
    pub arrive_ns: u64,
    /// Departure time, ns.
    pub depart_ns: u64,
    /// Start of the keyframe's LiDAR revolution, ns.
    pub scan_start_ns: u64,
    /// Exposure time of the keyframe's image, ns (mid-revolution).
    pub frame_ns: u64,
}

#[derive(Debug, Clone)]
enum Path {
    /// Densely sampled smooth path: points, headings, arc lengths.
    Dense {
        pts: Vec<Point2<f64>>,
        heading: Vec<f64>,
        s: Vec<f64>,
        /// Arc length of each keyframe.
        key_s: Vec<f64>,
        /// Heading offset of each keyframe from the path's tangent, rad.
        wiggle: Vec<f64>,
    },
    /// Straight interpolation between explicit keyframe poses.
    Poses,
}

/// The whole motion.
#[derive(Debug, Clone)]
pub struct Trajectory {
    keyframes: Vec<Keyframe>,
    path: Path,
}

fn ns(t: f64) -> u64 {
    (t * 1e9).round() as u64
}

/// Dense samples (5 mm) of straight lines joined by circular arcs of radius
/// `radius` (shrunk where segments are short) through the waypoints.
fn fillet_path(wp: &[Point2<f64>], radius: f64) -> (Vec<Point2<f64>>, Vec<f64>) {
    let step = 0.005;
    let mut pts = Vec::new();
    let mut hdg = Vec::new();
    let dirs: Vec<Vector2<f64>> = wp.windows(2).map(|w| (w[1] - w[0]).normalize()).collect();
    let lens: Vec<f64> = wp.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    let mut cursor = wp[0];
    let push_line =
        |pts: &mut Vec<Point2<f64>>, hdg: &mut Vec<f64>, a: Point2<f64>, b: Point2<f64>| {
            let d = b - a;
            let len = d.norm();
            let h = d.y.atan2(d.x);
            let n = (len / step).ceil().max(1.0) as usize;
            for k in 0..n {
                pts.push(a + d * (k as f64 / n as f64));
                hdg.push(h);
            }
        };
    for i in 1..wp.len() - 1 {
        let (din, dout) = (dirs[i - 1], dirs[i]);
        let turn = din.perp(&dout).atan2(din.dot(&dout));
        let tl = (radius * (turn.abs() / 2.0).tan()).min(0.5 * lens[i - 1].min(lens[i]));
        if turn.abs() < 1e-6 || tl < 1e-6 {
            push_line(&mut pts, &mut hdg, cursor, wp[i]);
            cursor = wp[i];
            continue;
        }
        let r = tl / (turn.abs() / 2.0).tan();
        let p_in = wp[i] - din * tl;
        push_line(&mut pts, &mut hdg, cursor, p_in);
        let side = turn.signum();
        let centre = p_in + Vector2::new(-din.y, din.x) * (r * side);
        let h0 = din.y.atan2(din.x);
        let arc = r * turn.abs();
        let n = (arc / step).ceil().max(1.0) as usize;
        for k in 0..n {
            let a = turn * k as f64 / n as f64;
            let h = h0 + a;
            // Position on the circle: centre + r * (sin h, -cos h) * side.
            pts.push(centre + Vector2::new(h.sin(), -h.cos()) * (r * side));
            hdg.push(h);
        }
        cursor = wp[i] + dout * tl;
    }
    let last = wp[wp.len() - 1];
    push_line(&mut pts, &mut hdg, cursor, last);
    pts.push(last);
    hdg.push(dirs[dirs.len() - 1].y.atan2(dirs[dirs.len() - 1].x));
    // Unwrap headings so interpolation never jumps by 2 pi.
    for k in 1..hdg.len() {
        let d = wrap_angle(hdg[k] - hdg[k - 1]);
        hdg[k] = hdg[k - 1] + d;
    }
    (pts, hdg)
}

impl Trajectory {
    /// Builds the motion; keyframe spacing is drawn from `rng_seed`.
    pub fn build(spec: &TrajectorySpec, lidar: &LidarSpec, rng_seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
        let rev = 1.0 / lidar.rate_hz;
        let omega = spec.turn_rate_dps.to_radians();
        let max_k = spec.max_keyframes.unwrap_or(usize::MAX);
        let (path, poses, legs): (Path, Vec<Se2>, Vec<f64>) = match (&spec.waypoints, &spec.poses) {
            (Some(wp), _) => {
                let wp: Vec<Point2<f64>> = wp.iter().map(|p| Point2::new(p[0], p[1])).collect();
                let (pts, heading) = fillet_path(&wp, spec.turn_radius_m);
                let mut s = vec![0.0; pts.len()];
                for k in 1..pts.len() {
                    s[k] = s[k - 1] + (pts[k] - pts[k - 1]).norm();
                }
                let total = s[s.len() - 1];
                let [lo, hi] = spec.keyframe_spacing_m;
                let mut key_s = vec![0.0];
                loop {
                    let last = key_s[key_s.len() - 1];
                    let drawn = if hi > lo {
                        rng.random_range(lo..=hi)
                    } else {
                        lo
                    };
                    let step = arc_limited_step(&heading, &s, last, drawn, total);
                    if last + step > total + 1e-9 || key_s.len() >= max_k {
                        break;
                    }
                    key_s.push(last + step);
                }
                let wiggle = heading_wiggle(&heading, &s, &key_s, &mut rng);
                let at = |k: usize| {
                    let p = dense_at(&pts, &heading, &s, key_s[k]);
                    Se2::new(p.x, p.y, p.theta + wiggle[k])
                };
                let poses: Vec<Se2> = (0..key_s.len()).map(at).collect();
                let legs = key_s
                    .windows(2)
                    .zip(poses.windows(2))
                    .map(|(w, p)| {
                        let dh = (p[1].theta - p[0].theta).abs();
                        ((w[1] - w[0]) / spec.speed_mps).max(dh / omega)
                    })
                    .collect();
                (
                    Path::Dense {
                        pts,
                        heading,
                        s,
                        key_s,
                        wiggle,
                    },
                    poses,
                    legs,
                )
            }
            (None, Some(p)) => {
                let poses: Vec<Se2> = p
                    .iter()
                    .take(max_k)
                    .map(|q| Se2::new(q[0], q[1], q[2].to_radians()))
                    .collect();
                let legs = poses
                    .windows(2)
                    .map(|w| {
                        let d = ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt();
                        let dh = wrap_angle(w[1].theta - w[0].theta).abs();
                        (d / spec.speed_mps).max(dh / omega).max(1e-3)
                    })
                    .collect();
                (Path::Poses, poses, legs)
            }
            (None, None) => (Path::Poses, vec![Se2::identity()], Vec::new()),
        };
        let mut t = 0.0;
        let mut keyframes = Vec::with_capacity(poses.len());
        for (k, pose) in poses.iter().enumerate() {
            let arrive = t;
            let depart = arrive + spec.dwell_s;
            keyframes.push(Keyframe {
                number: k + 1,
                pose: *pose,
                arrive_ns: ns(arrive),
                depart_ns: ns(depart),
                scan_start_ns: ns(arrive + SETTLE_S),
                frame_ns: ns(arrive + SETTLE_S + rev / 2.0),
            });
            t = depart + legs.get(k).copied().unwrap_or(0.0);
        }
        Self { keyframes, path }
    }

    /// The keyframes in order.
    pub fn keyframes(&self) -> &[Keyframe] {
        &self.keyframes
    }

    /// Time of the last departure, ns.
    pub fn end_ns(&self) -> u64 {
        self.keyframes.last().map_or(0, |k| k.depart_ns)
    }

    /// The LiDAR pose in the world at time `t_ns` (at rest before the first
    /// keyframe and after the last).
    pub fn pose_at(&self, t_ns: u64) -> Se2 {
        let kf = &self.keyframes;
        let k = kf.partition_point(|k| k.arrive_ns <= t_ns);
        if k == 0 {
            return kf[0].pose;
        }
        let cur = &kf[k - 1];
        if t_ns <= cur.depart_ns || k == kf.len() {
            return cur.pose;
        }
        let next = &kf[k];
        let tau = (t_ns - cur.depart_ns) as f64 / (next.arrive_ns - cur.depart_ns).max(1) as f64;
        match &self.path {
            Path::Dense {
                pts,
                heading,
                s,
                key_s,
                wiggle,
            } => {
                let q = key_s[k - 1] + (key_s[k] - key_s[k - 1]) * tau;
                let p = dense_at(pts, heading, s, q);
                let w = wiggle[k - 1] + (wiggle[k] - wiggle[k - 1]) * tau;
                Se2::new(p.x, p.y, p.theta + w)
            }
            Path::Poses => {
                let (a, b) = (cur.pose, next.pose);
                Se2::new(
                    a.x + (b.x - a.x) * tau,
                    a.y + (b.y - a.y) * tau,
                    a.theta + wrap_angle(b.theta - a.theta) * tau,
                )
            }
        }
    }
}

/// At most this much turn of the path (rad) between two keyframes: the
/// spacing shrinks on arcs so KLT keeps its tracks through corners, as the
/// real robot's keyframes turn by a few degrees, not by a corner at once.
const MAX_PATH_TURN: f64 = 6.0 * std::f64::consts::PI / 180.0;
/// At most this much total heading change (rad) between two keyframes.
const MAX_KEYFRAME_TURN: f64 = 9.5 * std::f64::consts::PI / 180.0;
/// Range of the heading wiggle's amplitude (rad): the paper's robot steers
/// left and right by a few degrees between stops (its pose.txt turns 2-7
/// degrees per keyframe on straight runs), which is what gives the
/// motion-cue alignment its rotations (eq. 4-5 need `R^l != I`).
const WIGGLE_AMPLITUDE: [f64; 2] = [
    1.0 * std::f64::consts::PI / 180.0,
    3.5 * std::f64::consts::PI / 180.0,
];
/// Shortest keyframe step on an arc, m.
const MIN_ARC_STEP: f64 = 0.02;

/// The drawn step from arc length `from`, shortened so that the path turns by
/// at most [`MAX_PATH_TURN`] over it.
fn arc_limited_step(heading: &[f64], s: &[f64], from: f64, drawn: f64, total: f64) -> f64 {
    let h0 = interp_heading(heading, s, from);
    let turn = |step: f64| (interp_heading(heading, s, (from + step).min(total)) - h0).abs();
    if turn(drawn) <= MAX_PATH_TURN {
        return drawn;
    }
    // The heading is monotonic within an arc: bisect the longest step that fits.
    let (mut lo, mut hi) = (0.0, drawn);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if turn(mid) <= MAX_PATH_TURN {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo.max(MIN_ARC_STEP.min(drawn))
}

/// Heading offsets of the keyframes from the path's tangent: alternating
/// left and right with a random amplitude in [`WIGGLE_AMPLITUDE`] (so
/// consecutive keyframes turn by 2-7 degrees on straight parts), clamped so
/// no keyframe turns more than [`MAX_KEYFRAME_TURN`] in all; the first
/// keyframe has none (it defines the map frame's heading).
fn heading_wiggle<R: Rng>(heading: &[f64], s: &[f64], key_s: &[f64], rng: &mut R) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::with_capacity(key_s.len());
    let [lo, hi] = WIGGLE_AMPLITUDE;
    for (k, &q) in key_s.iter().enumerate() {
        if k == 0 {
            out.push(0.0);
            continue;
        }
        let side = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
        let w = side * rng.random_range(lo..=hi);
        let prev = out[k - 1];
        let path_turn = interp_heading(heading, s, q) - interp_heading(heading, s, key_s[k - 1]);
        // Total turn path_turn + w - prev within +-MAX_KEYFRAME_TURN.
        let w = w.clamp(
            prev - path_turn - MAX_KEYFRAME_TURN,
            prev - path_turn + MAX_KEYFRAME_TURN,
        );
        out.push(w);
    }
    out
}

fn interp_heading(heading: &[f64], s: &[f64], q: f64) -> f64 {
    let i = s.partition_point(|&v| v <= q).clamp(1, s.len() - 1);
    let f = ((q - s[i - 1]) / (s[i] - s[i - 1]).max(1e-12)).clamp(0.0, 1.0);
    heading[i - 1] + (heading[i] - heading[i - 1]) * f
}

fn dense_at(pts: &[Point2<f64>], heading: &[f64], s: &[f64], q: f64) -> Se2 {
    let i = s.partition_point(|&v| v <= q).clamp(1, s.len() - 1);
    let f = ((q - s[i - 1]) / (s[i] - s[i - 1]).max(1e-12)).clamp(0.0, 1.0);
    let p = pts[i - 1] + (pts[i] - pts[i - 1]) * f;
    Se2::new(p.x, p.y, heading[i - 1] + (heading[i] - heading[i - 1]) * f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fillet_path_is_smooth_and_spaced() {
        let spec = TrajectorySpec {
            waypoints: Some(vec![[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]]),
            poses: None,
            turn_radius_m: 0.5,
            speed_mps: 0.3,
            turn_rate_dps: 45.0,
            keyframe_spacing_m: [0.1, 0.2],
            dwell_s: 0.4,
            max_keyframes: None,
        };
        let t = Trajectory::build(&spec, &LidarSpec::default(), 1);
        let k = t.keyframes();
        assert!(k.len() > 25, "{}", k.len());
        for w in k.windows(2) {
            let d =
                ((w[1].pose.x - w[0].pose.x).powi(2) + (w[1].pose.y - w[0].pose.y).powi(2)).sqrt();
            // Full steps on the straights, shorter ones on the arc.
            assert!((0.019..=0.201).contains(&d), "step {d}");
            let dh = wrap_angle(w[1].pose.theta - w[0].pose.theta).abs();
            assert!(dh <= MAX_KEYFRAME_TURN + 1e-9, "turn {dh}");
            assert!(w[1].arrive_ns > w[0].depart_ns);
        }
        // Straight parts wiggle by 2-7 degrees per keyframe, like the real robot.
        for w in k[1..8].windows(2) {
            let dh = wrap_angle(w[1].pose.theta - w[0].pose.theta).abs();
            assert!(
                (1.9f64.to_radians()..=7.1f64.to_radians()).contains(&dh),
                "wiggle {dh}"
            );
        }
        let last = k[k.len() - 1].pose;
        assert!((last.theta - std::f64::consts::FRAC_PI_2).abs() < WIGGLE_AMPLITUDE[1] + 1e-9);
        // At rest between arrival and departure.
        let mid = t.pose_at((k[3].arrive_ns + k[3].depart_ns) / 2);
        assert_eq!(mid, k[3].pose);
    }
}
