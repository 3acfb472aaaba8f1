//! Scanline rendering of walls standing on the floor: the fast path of
//! [`render_labels_into`] for floor plans (docs/design.md §7.4).
//!
//! Every ray of one image starts at the camera centre `o`, and every surface
//! boundary of a walls-on-a-floor world is a plane through `o`:
//!
//! - which wall a ray meets first depends only on its azimuth, and changes
//!   only at the azimuths of wall ends and of wall crossings: the vertical
//!   planes through `o` and those points ("sectors" between them, each with
//!   its visible wall, found once per frame by a 2D cast);
//! - whether the ray meets that wall above its foot (wall) or the floor
//!   first is the side of the plane through `o` and the foot line;
//! - whether it passes over the wall's top is the side of the plane through
//!   `o` and the top line.
//!
//! A pixel's ray is affine in the pixel (`base + u du + v dv`), so each of
//! those planes is an affine function of (u, v) and splits a row at one
//! column, found with a multiply-add and a multiply; crossing a sector's
//! boundary along a row enters the next sector, so only a row's first span
//! looks its sector up. A row is a few spans filled with `fill`, not a cast
//! per pixel (at 1920x1080 about 20x faster than the cast). Rays over a
//! wall's top (only for very tall walls far away and seen steeply upwards)
//! and rows through the nadir or zenith (where the azimuth is undefined)
//! fall back to the per-pixel cast, so the result is the cast's everywhere
//! except for pixel centres within rounding (~1e-12 rad) of a boundary.

use super::angular::{diamond_angle, distance_to_footprint};
use super::labels::{render_labels_into, PixelRays, RenderOptions};
use super::scene::{Scene, View, FLOOR};
use crate::camera::Intrinsics;
use nalgebra::{Isometry3, Point2, Vector2, Vector3};
use std::f64::consts::TAU;
use std::ops::Range;

/// A camera centre closer than this (m) to a wall sees it edge-on or from
/// inside: such frames take the per-pixel cast.
const MIN_WALL_DISTANCE: f64 = 1e-6;

/// Renders like [`render_labels_into`] (same labels, see the module doc for
/// the only differences), scanline by scanline when the scene is walls
/// standing on the floor (no caps, every quad's bottom at or below z = 0,
/// the camera above the floor and below every top, an infinite
/// `max_distance`), per pixel otherwise.
///
/// After each row is written, `on_floor(v, runs, row)` is called with the
/// row's floor pixels as column ranges (ascending, disjoint), when it has
/// any: the caller may relabel them (the floor plan's segmentation marks the
/// floor outside the mapped region), at the cost of its spans, not of a scan
/// of the row.
///
/// # Panics
/// If `out.len()` is not `width * height`.
pub fn render_walls_into<F>(
    scene: &Scene,
    intr: &Intrinsics,
    t_world_cam: &Isometry3<f64>,
    opts: &RenderOptions,
    out: &mut [u8],
    mut on_floor: F,
) where
    F: FnMut(usize, &[Range<usize>], &mut [u8]),
{
    let (w, h) = (intr.width as usize, intr.height as usize);
    assert_eq!(out.len(), w * h, "label buffer must be width * height");
    let rays = PixelRays::new(intr, t_world_cam);
    let mut runs: Vec<Range<usize>> = Vec::new();
    let Some(raster) = Raster::new(scene, &rays, opts) else {
        render_labels_into(scene, intr, t_world_cam, opts, out);
        for (v, row) in out.chunks_exact_mut(w).enumerate() {
            floor_runs(row, &mut runs);
            if !runs.is_empty() {
                on_floor(v, &runs, row);
            }
        }
        return;
    };
    let view = scene.view(rays.origin);
    let mut scratch = RowScratch::default();
    for (v, row) in out.chunks_exact_mut(w).enumerate() {
        let (a, du) = rays.row(v as f64);
        runs.clear();
        if !raster.row(v as f64, a, du, &view, opts, row, &mut runs, &mut scratch) {
            cast_row(&view, a, du, opts, row);
            floor_runs(row, &mut runs);
        }
        if !runs.is_empty() {
            on_floor(v, &runs, row);
        }
    }
}

/// The per-pixel cast of one row (the reference's arithmetic).
fn cast_row(
    view: &View<'_>,
    a: Vector3<f64>,
    du: Vector3<f64>,
    opts: &RenderOptions,
    row: &mut [u8],
) {
    let mut d = a;
    for px in row.iter_mut() {
        *px = cast_label(view, d, opts);
        d += du;
    }
}

#[inline]
fn cast_label(view: &View<'_>, d: Vector3<f64>, opts: &RenderOptions) -> u8 {
    view.cast(d, opts.max_distance)
        .map_or(opts.miss_label, |hit| hit.label)
}

/// The maximal runs of floor pixels of a written row.
fn floor_runs(row: &[u8], runs: &mut Vec<Range<usize>>) {
    runs.clear();
    let mut c = 0;
    while c < row.len() {
        if row[c] == FLOOR {
            let start = c;
            while c < row.len() && row[c] == FLOOR {
                c += 1;
            }
            runs.push(start..c);
        } else {
            c += 1;
        }
    }
}

/// Appends `r` to `runs`, joining it to the last run when they touch.
fn push_run(runs: &mut Vec<Range<usize>>, r: Range<usize>) {
    if r.is_empty() {
        return;
    }
    match runs.last_mut() {
        Some(last) if last.end == r.start => last.end = r.end,
        _ => runs.push(r),
    }
}

/// The columns of `cols` where `g0 + g1 c >= 0` (one range: `g` is affine).
/// The boundary is found by one division and then checked against `g`
/// itself, so the split agrees with evaluating `g` at each column.
pub(crate) fn nonnegative(cols: Range<usize>, g0: f64, g1: f64) -> Range<usize> {
    let neg_inv = if g1 == 0.0 { 0.0 } else { -1.0 / g1 };
    split(cols, g0, g1, neg_inv)
}

/// [`nonnegative`] with `-1 / g1` given (0 for `g1` = 0).
#[inline]
fn split(cols: Range<usize>, g0: f64, g1: f64, neg_inv_g1: f64) -> Range<usize> {
    let g = |c: usize| g0 + g1 * c as f64;
    let (lo, hi) = (cols.start, cols.end);
    if lo >= hi {
        return lo..lo;
    }
    if g1 == 0.0 || !g1.is_finite() {
        return if g(lo) >= 0.0 { lo..hi } else { lo..lo };
    }
    let root = g0 * neg_inv_g1;
    // A column next to the root, clamped into the range (truncation, not
    // `ceil`, a library call on baseline x86-64; the loops below settle it).
    let mut k = if root.is_nan() || root <= lo as f64 {
        lo
    } else if root >= hi as f64 {
        hi
    } else {
        root as usize
    };
    if g1 > 0.0 {
        // Non-negative from k on.
        while k > lo && g(k - 1) >= 0.0 {
            k -= 1;
        }
        while k < hi && g(k) < 0.0 {
            k += 1;
        }
        k..hi
    } else {
        // Non-negative up to k (exclusive).
        while k < hi && g(k) >= 0.0 {
            k += 1;
        }
        while k > lo && g(k - 1) < 0.0 {
            k -= 1;
        }
        lo..k
    }
}

/// A function linear in the ray, `h . d`, as the affine function of the
/// pixel it is: `g(u, v) = g0 + gu u + gv v`. Along row `v` it is zero at
/// `u = (g0 + gv v) * neg_inv_gu` (`neg_inv_gu` = 0 when `gu` is 0).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Linear {
    pub(crate) g0: f64,
    pub(crate) gu: f64,
    pub(crate) gv: f64,
    pub(crate) neg_inv_gu: f64,
}

impl Linear {
    /// `h . d` for the rays of `rays`.
    pub(crate) fn new(h: &Vector3<f64>, rays: &PixelRays) -> Self {
        let (base, du, dv) = rays.basis();
        let gu = h.dot(&du);
        Self {
            g0: h.dot(&base),
            gu,
            gv: h.dot(&dv),
            neg_inv_gu: if gu == 0.0 { 0.0 } else { -1.0 / gu },
        }
    }

    /// `g(0, v)`: the value at the start of row `v`.
    #[inline]
    pub(crate) fn row(&self, v: f64) -> f64 {
        self.g0 + self.gv * v
    }

    /// The columns of `cols` in row `v` where `g >= 0`.
    #[inline]
    fn nonnegative(&self, cols: Range<usize>, v: f64) -> Range<usize> {
        split(cols, self.row(v), self.gu, self.neg_inv_gu)
    }
}

/// A wall's boundary planes through the camera centre.
#[derive(Debug, Clone, Copy)]
struct WallPlanes {
    label: u8,
    /// `foot . d >= 0`: the ray meets the wall at or above its foot.
    foot: Linear,
    /// `top . d >= 0`: the ray meets the wall at or below its top.
    top: Linear,
}

/// A critical direction's vertical plane through the camera centre, as an
/// affine function of the pixel: `g(u, v) = g0 + gu u + gv v`; the row `v`
/// crosses it at `u = (g0 + gv v) * neg_inv_gu`, where the ray's horizontal
/// part points along the direction (not against it) if
/// `f0 + fu u + fv v > 0`.
#[derive(Debug, Clone, Copy)]
struct Critical {
    g0: f64,
    gv: f64,
    neg_inv_gu: f64,
    f0: f64,
    fu: f64,
    fv: f64,
}

/// Reused per-row buffers.
#[derive(Debug, Default)]
struct RowScratch {
    /// Crossing column and critical direction.
    breaks: Vec<(f64, usize)>,
}

/// The per-frame tables of the scanline renderer.
struct Raster {
    /// Critical directions (wall ends, crossings) seen from the centre.
    critical: Vec<Critical>,
    /// Start of each azimuth sector ([`diamond_angle`], ascending): the
    /// sector `k` runs from critical direction `k` to `k + 1`, cyclically.
    starts: Vec<f64>,
    /// The wall seen first in each sector (index into `walls`).
    seen: Vec<Option<usize>>,
    walls: Vec<WallPlanes>,
}

impl Raster {
    /// The tables for the rays `rays`, or `None` when the scene or the
    /// camera needs the per-pixel cast.
    fn new(scene: &Scene, rays: &PixelRays, opts: &RenderOptions) -> Option<Self> {
        let o = rays.origin;
        if !scene.caps().is_empty()
            || opts.max_distance != f64::INFINITY
            || o.z.is_nan()
            || o.z <= 0.0
        {
            return None;
        }
        let o2 = Point2::new(o.x, o.y);
        let quads = scene.quads();
        let mut walls = Vec::with_capacity(quads.len());
        let mut points = Vec::with_capacity(2 * quads.len());
        for q in quads {
            if q.z_min > 0.0
                || q.z_max <= o.z
                || distance_to_footprint(o2, &[q.seg.a, q.seg.b]) < MIN_WALL_DISTANCE
            {
                return None;
            }
            let at = |p: Point2<f64>, z: f64| Vector3::new(p.x - o.x, p.y - o.y, z - o.z);
            let mut foot = at(q.seg.a, 0.0).cross(&at(q.seg.b, 0.0));
            if foot.z < 0.0 {
                foot = -foot;
            }
            let mut top = at(q.seg.a, q.z_max).cross(&at(q.seg.b, q.z_max));
            if top.z > 0.0 {
                top = -top;
            }
            walls.push(WallPlanes {
                label: q.label,
                foot: Linear::new(&foot, rays),
                top: Linear::new(&top, rays),
            });
            points.push(q.seg.a);
            points.push(q.seg.b);
        }
        // Crossings of two walls change which one is nearer.
        for i in 0..quads.len() {
            for j in i + 1..quads.len() {
                if let Some(p) = crossing(&quads[i].seg, &quads[j].seg) {
                    points.push(p);
                }
            }
        }
        let mut dirs: Vec<(f64, Vector2<f64>)> = points
            .iter()
            .map(|p| {
                let r = p - o2;
                (diamond_angle(r.x, r.y), r)
            })
            .collect();
        dirs.sort_by(|x, y| x.0.total_cmp(&y.0));
        // Directions closer than rounding bound sectors no pixel falls in.
        dirs.dedup_by(|x, y| x.0 - y.0 <= 1e-12);
        let n = dirs.len();
        let seen = (0..n)
            .map(|k| {
                // The sector's middle direction, by angles.
                let (r0, r1) = (dirs[k].1, dirs[(k + 1) % n].1);
                let a0 = r0.y.atan2(r0.x);
                let mut gap = (r1.y.atan2(r1.x) - a0).rem_euclid(TAU);
                if n == 1 || gap == 0.0 {
                    gap = TAU;
                }
                let mid = a0 + 0.5 * gap;
                nearest_wall(scene, o2, Vector2::new(mid.cos(), mid.sin()))
            })
            .collect();
        let (base, du, dv) = rays.basis();
        let critical = dirs
            .iter()
            .map(|(_, r)| {
                let m = Vector3::new(-r.y, r.x, 0.0);
                let f = Vector3::new(r.x, r.y, 0.0);
                let gu = m.dot(&du);
                Critical {
                    g0: m.dot(&base),
                    gv: m.dot(&dv),
                    neg_inv_gu: if gu == 0.0 { 0.0 } else { -1.0 / gu },
                    f0: f.dot(&base),
                    fu: f.dot(&du),
                    fv: f.dot(&dv),
                }
            })
            .collect();
        Some(Self {
            critical,
            starts: dirs.iter().map(|d| d.0).collect(),
            seen,
            walls,
        })
    }

    /// The wall seen first along horizontal direction `d` (plan view).
    #[inline]
    fn seen_along(&self, d: Vector2<f64>) -> Option<usize> {
        if self.starts.is_empty() {
            return None;
        }
        let a = diamond_angle(d.x, d.y);
        let k = self.starts.partition_point(|&s| s <= a);
        // Before the first start: the last sector, which wraps around.
        self.seen[if k == 0 { self.seen.len() - 1 } else { k - 1 }]
    }

    /// Renders row `v` (rays `a + c du`, c the column) into `row` and its
    /// floor runs into `runs`; `false` (nothing written) for a row through
    /// the nadir or the zenith.
    #[allow(clippy::too_many_arguments)]
    fn row(
        &self,
        v: f64,
        a: Vector3<f64>,
        du: Vector3<f64>,
        view: &View<'_>,
        opts: &RenderOptions,
        row: &mut [u8],
        runs: &mut Vec<Range<usize>>,
        scratch: &mut RowScratch,
    ) -> bool {
        let w = row.len();
        let (a2, du2) = (a.xy(), du.xy());
        // The row's horizontal directions sweep a line; through the origin
        // (a vertical ray in the row) the azimuth jumps by pi unseen.
        let l2 = du2.norm_squared();
        if l2 > 0.0 {
            let dist = a2.perp(&du2).abs() / l2.sqrt();
            let u0 = -a2.dot(&du2) / l2;
            if dist <= 1e-9 * l2.sqrt() && u0 > -1.0 && u0 < w as f64 {
                return false;
            }
        } else if a2.norm_squared() <= 1e-24 {
            return false;
        }
        // The crossings of the critical directions, in column order: each
        // enters a sector (the one it starts sweeping counter-clockwise, the
        // one before it sweeping clockwise), so the sector of every span
        // follows from the first one's.
        let breaks = &mut scratch.breaks;
        breaks.clear();
        let last = (w - 1) as f64;
        for (k, c) in self.critical.iter().enumerate() {
            let u = (c.g0 + c.gv * v) * c.neg_inv_gu;
            if u > 0.0 && u < last && c.f0 + c.fu * u + c.fv * v > 0.0 {
                breaks.push((u, k));
            }
        }
        breaks.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
        let ccw = a2.perp(&du2) > 0.0;
        let n = self.seen.len();
        let mut seen = self.seen_along(a2);
        let mut start = 0;
        for b in 0..=breaks.len() {
            // The first column at or past the crossing.
            let end = breaks.get(b).map_or(w, |&(u, _)| {
                let k = u as usize;
                if (k as f64) < u {
                    k + 1
                } else {
                    k
                }
            });
            if end > start {
                let span = start..end;
                match seen {
                    Some(i) => self.wall_span(i, v, a, du, span, view, opts, row, runs),
                    None => self.open_span(a, du, span, opts, row, runs),
                }
                start = end;
            }
            if let Some(&(_, k)) = breaks.get(b) {
                seen = self.seen[if ccw { k } else { (k + n - 1) % n }];
            }
        }
        true
    }

    /// A span of columns whose rays meet no wall: floor where they go down.
    fn open_span(
        &self,
        a: Vector3<f64>,
        du: Vector3<f64>,
        span: Range<usize>,
        opts: &RenderOptions,
        row: &mut [u8],
        runs: &mut Vec<Range<usize>>,
    ) {
        let up = nonnegative(span.clone(), a.z, du.z);
        let miss = opts.miss_label;
        if up.start > span.start {
            row[span.start..up.start].fill(FLOOR);
            push_run(runs, span.start..up.start);
            row[up.clone()].fill(miss);
        } else {
            row[up.clone()].fill(miss);
            row[up.end..span.end].fill(FLOOR);
            push_run(runs, up.end..span.end);
        }
    }

    /// A span of columns whose rays all meet wall `i` first (in plan).
    #[allow(clippy::too_many_arguments)]
    fn wall_span(
        &self,
        i: usize,
        v: f64,
        a: Vector3<f64>,
        du: Vector3<f64>,
        span: Range<usize>,
        view: &View<'_>,
        opts: &RenderOptions,
        row: &mut [u8],
        runs: &mut Vec<Range<usize>>,
    ) {
        let wp = &self.walls[i];
        let above = wp.foot.nonnegative(span.clone(), v);
        // Below the foot line the floor is met first.
        row[span.start..above.start].fill(FLOOR);
        push_run(runs, span.start..above.start);
        let below_top = wp.top.nonnegative(above.clone(), v);
        for c in (above.start..below_top.start).chain(below_top.end..above.end) {
            // Over the top: whatever is behind, by the full cast.
            row[c] = cast_label(view, a + du * c as f64, opts);
            if row[c] == FLOOR {
                push_run(runs, c..c + 1);
            }
        }
        row[below_top.clone()].fill(wp.label);
        row[above.end..span.end].fill(FLOOR);
        push_run(runs, above.end..span.end);
    }
}

/// The crossing point of two segments (interior or touching), if any.
fn crossing(s: &crate::geometry::Segment2, t: &crate::geometry::Segment2) -> Option<Point2<f64>> {
    let (e, f) = (s.b - s.a, t.b - t.a);
    let den = e.perp(&f);
    if den == 0.0 {
        return None;
    }
    let g = t.a - s.a;
    let (x, y) = (g.perp(&f) / den, g.perp(&e) / den);
    ((0.0..=1.0).contains(&x) && (0.0..=1.0).contains(&y)).then(|| s.a + e * x)
}

/// The wall a horizontal ray from `o2` along `d` meets first (any height).
fn nearest_wall(scene: &Scene, o2: Point2<f64>, d: Vector2<f64>) -> Option<usize> {
    let mut best: Option<(f64, usize)> = None;
    for (i, q) in scene.quads().iter().enumerate() {
        let e = q.seg.b - q.seg.a;
        let den = d.perp(&e);
        if den == 0.0 {
            continue;
        }
        let g = q.seg.a - o2;
        let t = g.perp(&e) / den;
        let u = g.perp(&d) / den;
        if t > 0.0 && (0.0..=1.0).contains(&u) && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, i));
        }
    }
    best.map(|(_, i)| i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Segment2;
    use crate::render::{VerticalQuad, UNKNOWN};
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    #[test]
    fn nonnegative_agrees_with_evaluation() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            let g0: f64 = rng.random_range(-100.0..100.0);
            let g1: f64 = rng.random_range(-1.0..1.0);
            let r = nonnegative(3..90, g0, g1);
            for c in 3..90 {
                assert_eq!(r.contains(&c), g0 + g1 * c as f64 >= 0.0, "{g0} {g1} {c}");
            }
        }
        assert_eq!(nonnegative(5..9, 1.0, 0.0), 5..9);
        assert_eq!(nonnegative(5..9, -1.0, 0.0), 5..5);
    }

    /// Random rooms of crossing walls, random cameras: the scanline labels
    /// equal the per-pixel cast except within rounding of boundaries.
    #[test]
    fn equals_per_pixel_cast() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let intr = Intrinsics::paper_dataset().scaled(320, 180);
        let (mut differ, mut total) = (0usize, 0usize);
        for k in 0..40 {
            let quads: Vec<VerticalQuad> = (0..12)
                .map(|i| {
                    let a = Point2::new(rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0));
                    let b =
                        a + Vector2::new(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0));
                    VerticalQuad {
                        label: 1 + i as u8,
                        seg: Segment2::new(a, b),
                        z_min: 0.0,
                        // Low walls in some scenes: rays over the top.
                        z_max: if k % 4 == 0 { 1.5 } else { 1.0e3 },
                    }
                })
                .collect();
            let scene = Scene::new(quads, Vec::new()).expect("valid");
            let rot = UnitQuaternion::from_euler_angles(
                rng.random_range(-PI..PI),
                rng.random_range(-PI..PI),
                rng.random_range(-PI..PI),
            );
            let pose = Isometry3::from_parts(
                Translation3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(0.3..1.4),
                ),
                rot,
            );
            let opts = RenderOptions {
                miss_label: if k % 2 == 0 { UNKNOWN } else { 254 },
                ..RenderOptions::default()
            };
            let mut reference = vec![0u8; 320 * 180];
            render_labels_into(&scene, &intr, &pose, &opts, &mut reference);
            let mut fast = vec![7u8; 320 * 180];
            let mut floor_seen = vec![false; 320 * 180];
            render_walls_into(&scene, &intr, &pose, &opts, &mut fast, |v, runs, row| {
                for r in runs {
                    for c in r.clone() {
                        assert_eq!(row[c], FLOOR);
                        floor_seen[v * 320 + c] = true;
                    }
                }
            });
            for (i, (x, y)) in reference.iter().zip(&fast).enumerate() {
                // Every floor pixel is reported to the hook, and only those.
                assert_eq!(floor_seen[i], *y == FLOOR, "pixel {i}");
                differ += usize::from(x != y);
            }
            total += reference.len();
        }
        println!("{differ} of {total} pixels differ from the per-pixel cast");
        assert!(
            differ * 100_000 <= total,
            "{differ} of {total} pixels differ"
        );
    }

    #[test]
    fn scenes_it_cannot_render_take_the_cast() {
        let seg = Segment2::new(Point2::new(3.0, -5.0), Point2::new(3.0, 5.0));
        let floating = VerticalQuad {
            label: 3,
            seg,
            z_min: 0.5,
            z_max: 2.0,
        };
        let scene = Scene::new(vec![floating], Vec::new()).expect("valid");
        let intr = Intrinsics::paper_dataset().scaled(64, 36);
        let at = |x: f64| {
            PixelRays::new(
                &intr,
                &Isometry3::from_parts(Translation3::new(x, 0.0, 1.0), UnitQuaternion::identity()),
            )
        };
        let rays = at(0.0);
        assert!(Raster::new(&scene, &rays, &RenderOptions::default()).is_none());
        let finite = RenderOptions {
            max_distance: 10.0,
            ..RenderOptions::default()
        };
        let walls = Scene::from_walls(&[(3, seg)], 0.0, 2.0).expect("valid");
        assert!(Raster::new(&walls, &rays, &finite).is_none());
        assert!(Raster::new(&walls, &rays, &RenderOptions::default()).is_some());
        // On the wall's footprint.
        assert!(Raster::new(&walls, &at(3.0), &RenderOptions::default()).is_none());
    }
}
