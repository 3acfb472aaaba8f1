//! Azimuth binning of planar footprints around one origin.
//!
//! Every ray cast from a camera centre (or from a LiDAR centre during one
//! revolution) starts at the same point, so the surfaces a ray can hit are
//! exactly those whose footprint subtends an azimuth interval containing the
//! ray's azimuth. Binning the intervals once per origin turns "test every wall"
//! into "test the one or two walls of this bin", and sorting each bin by the
//! footprint's distance from the origin lets a cast stop as soon as the next
//! candidate is farther than the best hit.
//!
//! Origins that move a little while the index is used (a LiDAR on a moving
//! robot during one revolution) are handled by padding: a footprint at
//! distance rho seen from any point within `pad_radius` of the origin stays
//! within `asin(pad_radius / rho)` of its interval seen from the origin, so
//! the padded index is still conservative (never misses a surface).

use nalgebra::{Point2, Vector2};
use std::f64::consts::{PI, TAU};

/// Monotone, cheap substitute for `atan2(y, x)`: maps a direction to [0, 4)
/// counter-clockwise from +x (0 at +x, 1 at +y, 2 at -x, 3 at -y). No
/// trigonometry, one division: it is evaluated once per pixel.
#[inline]
pub fn diamond_angle(x: f64, y: f64) -> f64 {
    if y >= 0.0 {
        if x >= 0.0 {
            let s = x + y;
            if s > 0.0 {
                y / s
            } else {
                0.0
            }
        } else {
            1.0 - x / (y - x)
        }
    } else if x < 0.0 {
        2.0 - y / (-x - y)
    } else {
        3.0 + x / (x - y)
    }
}

/// Azimuth bins around one origin; each bin lists footprints (by index, as
/// given to [`AngularIndex::build`]) nearest first.
#[derive(Debug, Clone)]
pub struct AngularIndex {
    origin: Point2<f64>,
    scale: f64,
    bins: usize,
    starts: Vec<u32>,
    items: Vec<u32>,
    rho: Vec<f64>,
}

impl AngularIndex {
    /// Builds the index of `footprints` (each a segment as two points, or a
    /// convex polygon) seen from `origin`, padded for origins within
    /// `pad_radius` of it. `bins` is clamped to at least 8.
    pub fn build<P, I>(origin: Point2<f64>, pad_radius: f64, bins: usize, footprints: I) -> Self
    where
        P: AsRef<[Point2<f64>]>,
        I: IntoIterator<Item = P>,
    {
        let bins = bins.max(8);
        let scale = bins as f64 / 4.0;
        let pad_radius = pad_radius.max(0.0);
        // (first bin, bin count, rho) per footprint.
        let mut spans: Vec<(usize, usize, f64)> = Vec::new();
        for fp in footprints {
            let pts = fp.as_ref();
            let rho = distance_to_footprint(origin, pts);
            let full = (bins, bins, rho);
            let span = if pts.is_empty() || !rho.is_finite() {
                (0, 0, f64::INFINITY)
            } else if rho <= pad_radius + 1e-12 {
                full
            } else {
                match azimuth_interval(origin, pts) {
                    None => full,
                    Some((start, width)) => {
                        let pad = (pad_radius / rho).min(1.0).asin() + 1e-9;
                        let (start, width) = (start - pad, width + 2.0 * pad);
                        if width >= 1.9 * PI {
                            full
                        } else {
                            let b0 = bin_of(scale, bins, start.cos(), start.sin());
                            let end = start + width;
                            let b1 = bin_of(scale, bins, end.cos(), end.sin());
                            let count = if b1 >= b0 {
                                b1 - b0 + 1
                            } else {
                                b1 + bins - b0 + 1
                            };
                            (b0, count, rho)
                        }
                    }
                }
            };
            spans.push(span);
        }
        // Insert nearest first so every bin comes out sorted by rho.
        let mut order: Vec<usize> = (0..spans.len()).collect();
        order.sort_by(|&a, &b| spans[a].2.total_cmp(&spans[b].2).then(a.cmp(&b)));
        let mut counts = vec![0u32; bins + 1];
        let each_bin = |span: (usize, usize, f64), f: &mut dyn FnMut(usize)| {
            let (b0, count, _) = span;
            if count >= bins {
                (0..bins).for_each(&mut *f);
            } else {
                (0..count).for_each(|k| f((b0 + k) % bins));
            }
        };
        for &i in &order {
            each_bin(spans[i], &mut |b| counts[b + 1] += 1);
        }
        for b in 0..bins {
            counts[b + 1] += counts[b];
        }
        let starts = counts.clone();
        let mut fill = counts;
        let mut items = vec![0u32; starts[bins] as usize];
        for &i in &order {
            each_bin(spans[i], &mut |b| {
                items[fill[b] as usize] = i as u32;
                fill[b] += 1;
            });
        }
        Self {
            origin,
            scale,
            bins,
            starts,
            items,
            rho: spans.iter().map(|s| s.2).collect(),
        }
    }

    /// The origin the index was built around.
    pub fn origin(&self) -> Point2<f64> {
        self.origin
    }

    /// Footprints a ray with horizontal direction `dir` (any length, not zero)
    /// may hit, nearest first.
    #[inline]
    pub fn candidates(&self, dir: Vector2<f64>) -> &[u32] {
        let b = bin_of(self.scale, self.bins, dir.x, dir.y);
        &self.items[self.starts[b] as usize..self.starts[b + 1] as usize]
    }

    /// Distance from the origin to footprint `item` (a lower bound of the
    /// horizontal distance to any point of it).
    #[inline]
    pub fn rho(&self, item: u32) -> f64 {
        self.rho[item as usize]
    }
}

#[inline]
fn bin_of(scale: f64, bins: usize, x: f64, y: f64) -> usize {
    ((diamond_angle(x, y) * scale) as usize).min(bins - 1)
}

/// Start azimuth and width (radians) of the smallest arc containing every
/// point's direction from `o`, for a footprint not containing `o`.
fn azimuth_interval(o: Point2<f64>, pts: &[Point2<f64>]) -> Option<(f64, f64)> {
    let r0 = pts[0] - o;
    if r0.norm_squared() == 0.0 {
        return None;
    }
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for p in pts {
        let r = p - o;
        let a = (r0.x * r.y - r0.y * r.x).atan2(r0.dot(&r));
        lo = lo.min(a);
        hi = hi.max(a);
    }
    let width = hi - lo;
    if width >= PI {
        return None;
    }
    let start = (r0.y.atan2(r0.x) + lo).rem_euclid(TAU);
    Some((start, width))
}

/// Distance from `o` to a segment (two points) or convex polygon (zero inside).
pub(crate) fn distance_to_footprint(o: Point2<f64>, pts: &[Point2<f64>]) -> f64 {
    match pts.len() {
        0 => f64::INFINITY,
        1 => (pts[0] - o).norm(),
        n => {
            if n >= 3 && convex_contains(pts, o) {
                return 0.0;
            }
            let closed = n >= 3;
            let edges = if closed { n } else { n - 1 };
            (0..edges)
                .map(|i| point_segment_distance(o, pts[i], pts[(i + 1) % n]))
                .fold(f64::INFINITY, f64::min)
        }
    }
}

fn point_segment_distance(p: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
    let d = b - a;
    let l2 = d.norm_squared();
    if l2 == 0.0 {
        return (p - a).norm();
    }
    let t = ((p - a).dot(&d) / l2).clamp(0.0, 1.0);
    (p - (a + d * t)).norm()
}

/// Whether a convex polygon (either orientation) contains `p` (boundary included).
pub(crate) fn convex_contains(pts: &[Point2<f64>], p: Point2<f64>) -> bool {
    let n = pts.len();
    let (mut pos, mut neg) = (false, false);
    for i in 0..n {
        let a = pts[i];
        let b = pts[(i + 1) % n];
        let c = (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x);
        pos |= c > 0.0;
        neg |= c < 0.0;
        if pos && neg {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn diamond_is_monotone_in_angle() {
        let mut prev = -1.0;
        for k in 0..3600 {
            let a = k as f64 * TAU / 3600.0;
            let d = diamond_angle(a.cos(), a.sin());
            assert!(
                d > prev - 1e-12 && (0.0..4.0).contains(&d),
                "{k} {d} {prev}"
            );
            prev = d;
        }
    }

    /// The index is conservative: every segment a ray hits is a candidate,
    /// also for rays from origins inside the padding radius.
    #[test]
    fn index_never_misses_a_hit_segment() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let segs: Vec<[Point2<f64>; 2]> = (0..60)
            .map(|_| {
                let a = Point2::new(rng.random_range(-8.0..8.0), rng.random_range(-8.0..8.0));
                let b = a + Vector2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0));
                [a, b]
            })
            .collect();
        let o = Point2::new(0.3, -0.2);
        let pad = 0.05;
        let idx = AngularIndex::build(o, pad, 512, segs.iter());
        for _ in 0..20000 {
            let a: f64 = rng.random_range(0.0..TAU);
            let dir = Vector2::new(a.cos(), a.sin());
            let shift = Vector2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let oo = o + shift.normalize() * pad * rng.random_range(0.0..1.0);
            let cands = idx.candidates(dir);
            for (i, s) in segs.iter().enumerate() {
                let e = s[1] - s[0];
                let den = dir.x * e.y - dir.y * e.x;
                if den.abs() < 1e-12 {
                    continue;
                }
                let ar = s[0] - oo;
                let t = (ar.x * e.y - ar.y * e.x) / den;
                let u = (ar.x * dir.y - ar.y * dir.x) / den;
                if t > 0.0 && (0.0..=1.0).contains(&u) {
                    assert!(
                        cands.contains(&(i as u32)),
                        "segment {i} missed at angle {a}"
                    );
                }
            }
            let rhos: Vec<f64> = cands.iter().map(|&c| idx.rho(c)).collect();
            assert!(rhos.windows(2).all(|w| w[0] <= w[1]), "bin not sorted");
        }
    }
}
