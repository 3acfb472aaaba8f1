//! The 2D LiDAR model (an RPLIDAR A3 by default), by exact ray casting.
//!
//! Each sample is cast from the LiDAR's pose at the sample's own time (a
//! moving robot distorts the scan as a real one does) against the wall,
//! furniture and glass segments at the scan height. The casts of one
//! revolution share an [`AngularIndex`] around the revolution's mid position,
//! padded by how far the LiDAR moves during it, so every cast tests only the
//! few segments in its azimuth bin and the result is still exact.
//!
//! Effects: Gaussian range noise (constant plus proportional), dropouts
//! (random, beyond the maximum range, below the minimum, at grazing incidence),
//! mixed pixels (a beam footprint straddling a depth edge returns a range in
//! between), glass that mostly lets the beam through, and the mirrored angle
//! sense of a LiDAR mounted upside down.

use crate::noise::{gaussian, mix_seed};
use crate::scenario::LidarSpec;
use crate::trajectory::Trajectory;
use crate::world::{LidarKind, World};
use layoutd_fusion::geometry::{Se2, Segment2};
use layoutd_fusion::render::AngularIndex;
use nalgebra::{Point2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::TAU;

const BINS: usize = 2048;

/// Quality of a clean return (the paper's recordings show 188).
pub const QUALITY_GOOD: u8 = 188;
/// Quality of a mixed-pixel return.
pub const QUALITY_MIXED: u8 = 100;
/// Quality of a glass reflection.
pub const QUALITY_GLASS: u8 = 60;

/// One return as the device reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarSample {
    /// Counter-clockwise angle in the device frame, radians in [0, 2pi): the
    /// point is (r cos a, r sin a) in the device frame (the dataset's
    /// convention). For a mirrored LiDAR the device frame is the physical
    /// frame turned upside down (y and z negated).
    pub angle: f64,
    /// Range, metres; 0 = no return.
    pub range: f64,
    /// Quality 0..=255 (0 with no return).
    pub quality: u8,
    /// Acquisition time, ns.
    pub t_ns: u64,
}

/// One revolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Time of the first sample, ns.
    pub start_ns: u64,
    /// Time one revolution after the start, ns.
    pub end_ns: u64,
    /// Samples in acquisition order (increasing device angle).
    pub samples: Vec<LidarSample>,
    /// Whether angles are in a mirrored (upside-down) device frame.
    pub mirrored: bool,
}

impl Scan {
    /// The dataset's `lidar/N.txt` text: `#` comments, then
    /// `angle_deg range_mm quality` per sample, acquisition order, no returns
    /// as range 0 with quality 0.
    /// Written by [`layoutd_dataset::format_scan`], the format's one home.
    pub fn to_dataset_text(&self) -> String {
        layoutd_dataset::format_scan(
            " (layoutd-sim)",
            &[format!(
                "START_NS={} END_NS={} MIRRORED={}",
                self.start_ns, self.end_ns, self.mirrored
            )],
            self.samples.iter().map(|p| layoutd_dataset::Return {
                angle: p.angle,
                range: p.range,
                quality: p.quality,
            }),
        )
    }
}

/// First hit of a horizontal ray among the LiDAR segments.
struct Caster<'a> {
    segs: &'a [(Segment2, LidarKind)],
    index: AngularIndex,
}

impl<'a> Caster<'a> {
    fn new(segs: &'a [(Segment2, LidarKind)], origin: Point2<f64>, pad: f64) -> Self {
        let index = AngularIndex::build(origin, pad, BINS, segs.iter().map(|s| [s.0.a, s.0.b]));
        Self { segs, index }
    }

    /// (distance, segment index) of the first hit from `o` along unit `dir`.
    #[inline]
    fn cast(&self, o: Point2<f64>, dir: Vector2<f64>, skip_glass: bool) -> Option<(f64, usize)> {
        let mut best = f64::INFINITY;
        let mut which = None;
        let offset = (o - self.index.origin()).norm();
        for &item in self.index.candidates(dir) {
            // Candidates are nearest first; rho bounds distances from the
            // index origin, the padding covers the offset of `o`.
            if self.index.rho(item) - offset >= best {
                break;
            }
            let (seg, kind) = &self.segs[item as usize];
            if skip_glass && matches!(kind, LidarKind::Glass(_)) {
                continue;
            }
            if let Some(t) = ray_segment(o, dir, seg) {
                if t < best {
                    best = t;
                    which = Some(item as usize);
                }
            }
        }
        which.map(|i| (best, i))
    }
}

/// Distance along `dir` (unit) from `o` to `seg`, if hit.
#[inline]
pub(crate) fn ray_segment(o: Point2<f64>, dir: Vector2<f64>, seg: &Segment2) -> Option<f64> {
    let e = seg.b - seg.a;
    let den = dir.x * e.y - dir.y * e.x;
    if den == 0.0 {
        return None;
    }
    let a = seg.a - o;
    let t = (a.x * e.y - a.y * e.x) / den;
    let u = (a.x * dir.y - a.y * dir.x) / den;
    (t > 1e-9 && (0.0..=1.0).contains(&u)).then_some(t)
}

/// Noise-free range from `pose` along physical LiDAR angle `angle`
/// (counter-clockwise, radians), glass ignored: the analytic truth the
/// model perturbs.
pub fn exact_range(world: &World, pose: &Se2, angle: f64) -> Option<f64> {
    let o = Point2::new(pose.x, pose.y);
    let a = pose.theta + angle;
    let dir = Vector2::new(a.cos(), a.sin());
    world
        .lidar_segments
        .iter()
        .filter(|s| !matches!(s.1, LidarKind::Glass(_)))
        .filter_map(|s| ray_segment(o, dir, &s.0))
        .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.min(t))))
}

/// Casts the revolution that starts at `start_ns`.
pub(crate) fn revolution(
    world: &World,
    spec: &LidarSpec,
    traj: &Trajectory,
    start_ns: u64,
    seed: u64,
) -> Scan {
    let n = spec.samples_per_rev;
    let period_ns = 1e9 / spec.rate_hz;
    let dt = period_ns / n as f64;
    let t_of = |i: usize| start_ns + (dt * i as f64).round() as u64;
    // Exact poses at 33 knots of the revolution, linear in between: over 1/32
    // of a revolution the path is a line or a gentle arc, whose chord differs
    // from it by well under a micrometre (sagitta L^2 / 8R).
    const KNOTS: usize = 32;
    let knot_t: Vec<u64> = (0..=KNOTS).map(|k| t_of(k * n / KNOTS)).collect();
    let knots: Vec<Se2> = knot_t.iter().map(|&t| traj.pose_at(t)).collect();
    let mid = knots[KNOTS / 2];
    let origin = Point2::new(mid.x, mid.y);
    let pad = knots
        .iter()
        .map(|p| (Point2::new(p.x, p.y) - origin).norm())
        .fold(0.0, f64::max);
    let pad = if pad > 0.0 { pad * 1.25 + 1e-4 } else { 0.0 };
    let at_rest = pad == 0.0 && knots.iter().all(|p| p.theta == mid.theta);
    let pose_of = |i: usize, t: u64| -> (Point2<f64>, f64) {
        if at_rest {
            return (origin, mid.theta);
        }
        let k = (i * KNOTS / n).min(KNOTS - 1);
        let (t0, t1) = (knot_t[k], knot_t[k + 1]);
        let f = if t1 > t0 {
            (t - t0) as f64 / (t1 - t0) as f64
        } else {
            0.0
        };
        let (a, b) = (knots[k], knots[k + 1]);
        let dth = layoutd_fusion::geometry::wrap_angle(b.theta - a.theta);
        (
            Point2::new(a.x + (b.x - a.x) * f, a.y + (b.y - a.y) * f),
            a.theta + dth * f,
        )
    };
    let caster = Caster::new(&world.lidar_segments, origin, pad);
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(seed, start_ns, 0x11da));
    let step = TAU / n as f64;
    let start_angle = rng.random_range(0.0..step);
    let half_beam = spec.beam_width_deg.to_radians() / 2.0;
    let angle_sigma = spec.angle_sigma_deg.to_radians();
    let sense = if spec.mirrored { -1.0 } else { 1.0 };
    let mut samples = Vec::with_capacity(n);
    for i in 0..n {
        let t = t_of(i);
        let (o, theta) = pose_of(i, t);
        let a_dev = start_angle + step * i as f64;
        let a_world = theta + sense * a_dev;
        let dir0 = Vector2::new(a_world.cos(), a_world.sin());
        let cast = |dir: Vector2<f64>, rng: &mut ChaCha8Rng| -> Option<(f64, usize)> {
            let hit = caster.cast(o, dir, false)?;
            if let LidarKind::Glass(p) = caster.segs[hit.1].1 {
                if rng.random::<f64>() >= p {
                    return caster.cast(o, dir, true);
                }
            }
            Some(hit)
        };
        let centre = cast(dir0, &mut rng);
        let mut range = 0.0;
        let mut quality = 0u8;
        if let Some((r0, seg_i)) = centre {
            let (seg, kind) = caster.segs[seg_i];
            let mut r = r0;
            quality = if matches!(kind, LidarKind::Glass(_)) {
                QUALITY_GLASS
            } else {
                QUALITY_GOOD
            };
            if half_beam > 0.0 && spec.mixed_pixel_prob > 0.0 {
                let (hs, hc) = (half_beam.sin(), half_beam.cos());
                let left = Vector2::new(dir0.x * hc + dir0.y * hs, dir0.y * hc - dir0.x * hs);
                let right = Vector2::new(dir0.x * hc - dir0.y * hs, dir0.y * hc + dir0.x * hs);
                let rl = cast(left, &mut rng).map(|h| h.0);
                let rr = cast(right, &mut rng).map(|h| h.0);
                if let (Some(rl), Some(rr)) = (rl, rr) {
                    let (near, far) = (r0.min(rl).min(rr), r0.max(rl).max(rr));
                    if far - near > spec.mixed_threshold_m
                        && rng.random::<f64>() < spec.mixed_pixel_prob
                    {
                        r = near + (far - near) * rng.random::<f64>();
                        quality = QUALITY_MIXED;
                    }
                }
            }
            // Grazing incidence loses the return.
            let e = seg.direction();
            let cos_inc = (dir0.x * e.y - dir0.y * e.x).abs();
            let graze_drop = if cos_inc < 0.12 {
                1.0 - cos_inc / 0.12
            } else {
                0.0
            };
            let sigma = spec.range_sigma_m + spec.range_sigma_rel * r;
            r += sigma * gaussian(&mut rng);
            let drop = rng.random::<f64>() < spec.dropout_prob || rng.random::<f64>() < graze_drop;
            if drop || r > spec.max_range_m || r < spec.min_range_m {
                quality = 0;
            } else {
                range = r;
            }
        }
        if quality == 0 {
            range = 0.0;
        }
        let reported = (a_dev * (1.0 + spec.angle_scale_error) + angle_sigma * gaussian(&mut rng))
            .rem_euclid(TAU);
        samples.push(LidarSample {
            angle: reported,
            range,
            quality,
            t_ns: t,
        });
    }
    Scan {
        start_ns,
        end_ns: start_ns + period_ns.round() as u64,
        samples,
        mirrored: spec.mirrored,
    }
}
