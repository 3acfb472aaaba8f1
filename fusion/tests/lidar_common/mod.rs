//! Test support for the LiDAR tests: a small 2D ray caster over polygon
//! worlds (walls and clutter boxes as segments), a seeded Gaussian, and
//! trajectories. Independent of the simulator crate on purpose, so the
//! odometry tests do not depend on its progress.
#![allow(dead_code)]

use layoutd_dataset::Return;
use layoutd_fusion::geometry::{Se2, Segment2};
use nalgebra::{Point2, Vector2};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// An axis-aligned box: centre and half sizes (m).
pub type BoxSpec = ((f64, f64), (f64, f64));

/// A world of wall segments.
pub struct World {
    pub segments: Vec<Segment2>,
}

impl World {
    /// A closed polygon (walls) plus axis-aligned boxes (centre, half sizes).
    pub fn room(polygon: &[(f64, f64)], boxes: &[BoxSpec]) -> Self {
        let mut segments = Vec::new();
        for i in 0..polygon.len() {
            let a = polygon[i];
            let b = polygon[(i + 1) % polygon.len()];
            segments.push(Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1)));
        }
        for &((cx, cy), (hx, hy)) in boxes {
            let c = [
                (cx - hx, cy - hy),
                (cx + hx, cy - hy),
                (cx + hx, cy + hy),
                (cx - hx, cy + hy),
            ];
            for i in 0..4 {
                let a = c[i];
                let b = c[(i + 1) % 4];
                segments.push(Segment2::new(Point2::new(a.0, a.1), Point2::new(b.0, b.1)));
            }
        }
        Self { segments }
    }

    /// The 12 x 8 m test room: an L-shaped notch, a recess, and clutter boxes.
    pub fn test_room() -> Self {
        Self::room(
            &[
                (-6.0, -4.0),
                (6.0, -4.0),
                (6.0, 1.5),
                (4.5, 1.5),
                (4.5, 4.0),
                (-2.0, 4.0),
                (-2.0, 4.6),
                (-3.5, 4.6),
                (-3.5, 4.0),
                (-6.0, 4.0),
            ],
            &[
                ((-4.8, -3.0), (0.3, 0.4)),
                ((2.0, 3.2), (0.5, 0.25)),
                ((5.2, -3.2), (0.3, 0.3)),
                ((0.0, 0.0), (0.25, 0.25)),
            ],
        )
    }

    /// Distance along the ray from `o` in direction `d` to the nearest wall.
    pub fn cast(&self, o: Point2<f64>, d: Vector2<f64>, max_range: f64) -> Option<f64> {
        let mut best = max_range;
        let mut hit = false;
        for s in &self.segments {
            let e = s.b - s.a;
            let den = d.x * e.y - d.y * e.x;
            if den.abs() < 1e-12 {
                continue;
            }
            let w = s.a - o;
            let t = (w.x * e.y - w.y * e.x) / den;
            let u = (w.x * d.y - w.y * d.x) / den;
            if t > 1e-9 && t < best && (0.0..=1.0).contains(&u) {
                best = t;
                hit = true;
            }
        }
        hit.then_some(best)
    }

    /// One revolution from `pose` (LiDAR pose in the world): `beams` returns
    /// with a random phase, Gaussian range noise `sigma`, and a fraction
    /// `outliers` of spurious short returns.
    pub fn scan(
        &self,
        pose: &Se2,
        beams: usize,
        max_range: f64,
        sigma: f64,
        outliers: f64,
        rng: &mut ChaCha8Rng,
    ) -> Vec<Return> {
        let phase: f64 = rng.random::<f64>() * std::f64::consts::TAU / beams as f64;
        let o = Point2::new(pose.x, pose.y);
        (0..beams)
            .filter_map(|k| {
                let a = phase + k as f64 * std::f64::consts::TAU / beams as f64;
                let w = pose.theta + a;
                let r = self.cast(o, Vector2::new(w.cos(), w.sin()), max_range)?;
                let r = if rng.random::<f64>() < outliers {
                    r * rng.random::<f64>()
                } else {
                    r + sigma * gaussian(rng)
                };
                Some(Return {
                    angle: a.rem_euclid(std::f64::consts::TAU),
                    range: r.max(0.0),
                    quality: 47,
                })
            })
            .collect()
    }
}

/// A standard normal sample (Box-Muller).
pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Poses every `step` metres along an ellipse (semi-axes `a`, `b`) centred
/// at `c`, heading along the tangent: about 20 m for a = 4, b = 2.
pub fn ellipse_path(c: (f64, f64), a: f64, b: f64, step: f64) -> Vec<Se2> {
    let mut poses = Vec::new();
    let mut t = 0.0f64;
    while t < std::f64::consts::TAU {
        let (s, co) = t.sin_cos();
        poses.push(Se2::new(c.0 + a * co, c.1 + b * s, (b * co).atan2(-a * s)));
        let speed = (a * a * s * s + b * b * co * co).sqrt();
        t += step / speed;
    }
    poses
}

/// Path length of a pose sequence.
pub fn path_length(poses: &[Se2]) -> f64 {
    poses
        .windows(2)
        .map(|w| ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt())
        .sum()
}
