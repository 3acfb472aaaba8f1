//! The segmentation of a floor plan (docs/design.md §7.4; the paper projects
//! its floor plan onto the images, section III): the plan's walls rendered
//! with the camera pose, nearest surface first, and the floor seen beyond the
//! mapped region marked as a wall the map does not hold.

use super::layout::{FloorPlan, BEYOND_LABEL};
use crate::camera::Intrinsics;
use crate::render::{render_walls_into, Linear, PixelRays, RenderOptions, Scene, FLOOR};
use nalgebra::{Isometry3, Point2, Point3, Vector3};
use std::ops::Range;

/// Floor seen farther than this outside the floor region (m) is not floor
/// the map knows: the view through an opening ends on a wall beyond the map.
const BEYOND_MARGIN: f64 = 1.0;

/// Height of the rendered walls (m): above every camera, so a wall reaches
/// the top of the image.
const WALL_TOP: f64 = 1.0e3;

/// The floor region as a raster, grown by a margin, for per-pixel tests
/// ([`render_plan_per_pixel`], the reference).
struct RegionMask {
    cell: f64,
    x0: f64,
    y0: f64,
    w: usize,
    h: usize,
    inside: Vec<bool>,
}

impl RegionMask {
    fn new(region: &[Point2<f64>], cell: f64, margin: f64) -> Option<Self> {
        if region.len() < 3 {
            return None;
        }
        let (mut x0, mut y0, mut x1, mut y1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for p in region {
            x0 = x0.min(p.x);
            y0 = y0.min(p.y);
            x1 = x1.max(p.x);
            y1 = y1.max(p.y);
        }
        let (x0, y0) = (x0 - margin - cell, y0 - margin - cell);
        let w = ((x1 + margin + cell - x0) / cell).ceil() as usize + 1;
        let h = ((y1 + margin + cell - y0) / cell).ceil() as usize + 1;
        if w.saturating_mul(h) > 50_000_000 {
            return None;
        }
        let mut inside = vec![false; w * h];
        let n = region.len();
        let mut xs: Vec<f64> = Vec::new();
        for cy in 0..h {
            let y = y0 + (cy as f64 + 0.5) * cell;
            xs.clear();
            for i in 0..n {
                let (a, b) = (region[i], region[(i + 1) % n]);
                if (a.y > y) != (b.y > y) {
                    xs.push(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                let c0 = ((pair[0] - x0) / cell - 0.5).ceil().max(0.0) as usize;
                let c1 = ((pair[1] - x0) / cell - 0.5).floor();
                if c1 < 0.0 {
                    continue;
                }
                for c in c0..=(c1 as usize).min(w - 1) {
                    inside[cy * w + c] = true;
                }
            }
        }
        // Grow by the margin (a square structuring element, separable).
        let k = (margin / cell).ceil() as usize;
        let grow = |src: &[bool], horizontal: bool| -> Vec<bool> {
            let mut out = vec![false; w * h];
            for y in 0..h {
                for x in 0..w {
                    if !src[y * w + x] {
                        continue;
                    }
                    if horizontal {
                        for xx in x.saturating_sub(k)..=(x + k).min(w - 1) {
                            out[y * w + xx] = true;
                        }
                    } else {
                        for yy in y.saturating_sub(k)..=(y + k).min(h - 1) {
                            out[yy * w + x] = true;
                        }
                    }
                }
            }
            out
        };
        let inside = grow(&grow(&inside, true), false);
        Some(Self {
            cell,
            x0,
            y0,
            w,
            h,
            inside,
        })
    }

    fn contains(&self, x: f64, y: f64) -> bool {
        let cx = ((x - self.x0) / self.cell).floor();
        let cy = ((y - self.y0) / self.cell).floor();
        cx >= 0.0
            && cy >= 0.0
            && (cx as usize) < self.w
            && (cy as usize) < self.h
            && self.inside[cy as usize * self.w + cx as usize]
    }
}

/// The segmentation of a floor plan seen by camera `intr` at `t_world_cam`
/// (docs/design.md §7.4; the paper projects the floor plan onto the images): row
/// major `width x height`, 0 floor, 1..=253 the wall plane
/// ([`FloorPlan::label_walls`]), nearest surface wins (occlusion by the
/// walls in front). Walls reach the top of the image (the ground truth of
/// the paper's data labels no ceiling). What is seen beyond the map, above
/// the horizon through an opening or the floor farther than `BEYOND_MARGIN`
/// outside the floor region (in the maximum norm: outside the region grown
/// by a square of that half-width), is [`BEYOND_LABEL`]: a wall the map does
/// not hold. `None` for a plan without walls.
///
/// Rendered scanline by scanline ([`render_walls_into`]) with the region
/// tested as spans of each row (`RegionSpans`): tens of times faster
/// (`benches/render.rs`, figures in docs/results.md §1) than
/// [`render_plan_per_pixel`], the per-pixel reference. The two agree
/// except in a thin band along the grown region's outline, where the
/// reference's 5 cm raster cells shift it (measured on
/// the paper's scenes by `examples/render_diff.rs`: docs/results.md §1).
pub fn render_plan(
    plan: &FloorPlan,
    intr: &Intrinsics,
    t_world_cam: &Isometry3<f64>,
) -> Option<Vec<u8>> {
    let walls = plan.label_walls();
    if walls.is_empty() {
        return None;
    }
    let scene = Scene::from_walls(&walls, 0.0, WALL_TOP).ok()?;
    let opts = RenderOptions {
        miss_label: BEYOND_LABEL,
        ..RenderOptions::default()
    };
    let mut labels = vec![FLOOR; intr.width as usize * intr.height as usize];
    let rays = PixelRays::new(intr, t_world_cam);
    match RegionSpans::new(&plan.region, BEYOND_MARGIN, &rays) {
        Some(region) => {
            let mut scratch = SpanScratch::default();
            render_walls_into(
                &scene,
                intr,
                t_world_cam,
                &opts,
                &mut labels,
                |v, runs, row| {
                    let (a, du) = rays.row(v as f64);
                    region.mark_beyond(v as f64, a, du, runs, row, &mut scratch);
                },
            );
        }
        None => render_walls_into(&scene, intr, t_world_cam, &opts, &mut labels, |_, _, _| {}),
    }
    Some(labels)
}

/// [`render_plan`] by a ray cast per pixel and a raster of the grown region
/// (5 cm cells) looked up per floor pixel: the slow reference the scanline
/// renderer is checked against (tests, `examples/render_diff.rs`).
pub fn render_plan_per_pixel(
    plan: &FloorPlan,
    intr: &Intrinsics,
    t_world_cam: &Isometry3<f64>,
) -> Option<Vec<u8>> {
    let walls = plan.label_walls();
    if walls.is_empty() {
        return None;
    }
    let opts = RenderOptions {
        miss_label: BEYOND_LABEL,
        ..RenderOptions::default()
    };
    let scene = Scene::from_walls(&walls, 0.0, WALL_TOP).ok()?;
    let mut labels = crate::render::render_labels(&scene, intr, t_world_cam, &opts);
    if let Some(mask) = RegionMask::new(&plan.region, 0.05, BEYOND_MARGIN) {
        let rays = PixelRays::new(intr, t_world_cam);
        let o = rays.origin;
        let w = intr.width as usize;
        for (v, row) in labels.chunks_exact_mut(w).enumerate() {
            let (mut d, step) = rays.row(v as f64);
            for px in row.iter_mut() {
                if *px == FLOOR && d.z < 0.0 {
                    let t = -o.z / d.z;
                    if !mask.contains(o.x + t * d.x, o.y + t * d.y) {
                        *px = BEYOND_LABEL;
                    }
                }
                d += step;
            }
        }
    }
    Some(labels)
}

/// The floor region grown by a square margin, as constraints on the rays of
/// floor pixels, so an image row's floor is split into inside and beyond
/// with a multiply-add per constraint, not a lookup per pixel.
///
/// A floor constraint `n . q <= c` on the floor point `q = o + t d` of a ray
/// `d` going down (`t = -o_z / d_z > 0`) is, multiplied by `-d_z > 0`,
/// `h . d <= 0` with `h = (o_z n_x, o_z n_y, c - n . o_xy)`: linear in the
/// ray, hence affine in the pixel (`g0 + gu u + gv v`), and a row meets its
/// boundary at one column. The grown region is the region itself (the
/// row's floor line crossing its edges, by parity) united with every edge
/// grown by the square, each a convex hexagon of six such constraints (the
/// Minkowski sum of a segment and a square: its bounding box grown by the
/// margin, and the two lines along the edge offset by the square's support).
struct RegionSpans {
    /// Camera centre.
    o: Point3<f64>,
    /// Per vertex: the side of row `v`'s plane it lies on is the sign of
    /// `s0 + v sv`.
    sides: Vec<(f64, f64)>,
    /// Per edge `i -> i + 1`: the plane through the centre and the edge's
    /// line.
    edges: Vec<Linear>,
    /// Per edge: the hexagon.
    hexes: Vec<Hexagon>,
}

/// One edge grown by the square.
#[derive(Debug, Clone, Copy)]
struct Hexagon {
    /// Bounding box `(x0, y0, x1, y1)` (m), for culling.
    bbox: (f64, f64, f64, f64),
    /// `h . d <= 0` inside.
    sides: [Linear; 6],
}

/// Reused per-row buffers of [`RegionSpans::mark_beyond`].
#[derive(Debug, Default)]
struct SpanScratch {
    crossings: Vec<f64>,
    inside: Vec<Range<usize>>,
}

impl RegionSpans {
    /// `None` when the region is no polygon (no floor is then beyond).
    fn new(region: &[Point2<f64>], margin: f64, rays: &PixelRays) -> Option<Self> {
        if region.len() < 3 || !region.iter().all(|p| p.x.is_finite() && p.y.is_finite()) {
            return None;
        }
        let o = rays.origin;
        let (base, du, dv) = rays.basis();
        let rel = |p: &Point2<f64>| Vector3::new(p.x - o.x, p.y - o.y, -o.z);
        let verts: Vec<Vector3<f64>> = region.iter().map(rel).collect();
        let n = verts.len();
        // Row v's plane through the centre: (base + v dv) x du.
        let (p0, pv) = (base.cross(&du), dv.cross(&du));
        let sides = verts.iter().map(|x| (p0.dot(x), pv.dot(x))).collect();
        let edges = (0..n)
            .map(|i| Linear::new(&verts[i].cross(&verts[(i + 1) % n]), rays))
            .collect();
        // n . q <= c as a constraint on rays.
        let ray = |nx: f64, ny: f64, c: f64| {
            Linear::new(
                &Vector3::new(o.z * nx, o.z * ny, c - (nx * o.x + ny * o.y)),
                rays,
            )
        };
        let hexes = (0..n)
            .map(|i| {
                let (a, b) = (region[i], region[(i + 1) % n]);
                let e = b - a;
                let len = e.norm();
                let (nx, ny) = if len > 0.0 {
                    (-e.y / len, e.x / len)
                } else {
                    (1.0, 0.0)
                };
                let support = margin * (nx.abs() + ny.abs());
                let along = nx * a.x + ny * a.y;
                let (x0, x1) = (a.x.min(b.x) - margin, a.x.max(b.x) + margin);
                let (y0, y1) = (a.y.min(b.y) - margin, a.y.max(b.y) + margin);
                Hexagon {
                    bbox: (x0, y0, x1, y1),
                    sides: [
                        ray(1.0, 0.0, x1),
                        ray(-1.0, 0.0, -x0),
                        ray(0.0, 1.0, y1),
                        ray(0.0, -1.0, -y0),
                        ray(nx, ny, along + support),
                        ray(-nx, -ny, support - along),
                    ],
                }
            })
            .collect();
        Some(Self {
            o,
            sides,
            edges,
            hexes,
        })
    }

    /// The floor point of ray `d` (going down).
    fn floor_point(&self, d: Vector3<f64>) -> (f64, f64) {
        let t = -self.o.z / d.z;
        (self.o.x + t * d.x, self.o.y + t * d.y)
    }

    /// Relabels the floor of row `v` (rays `a + c du`, c the column) that
    /// lies outside the grown region as [`BEYOND_LABEL`]; `runs` are the
    /// row's floor pixels (ascending, not empty).
    fn mark_beyond(
        &self,
        v: f64,
        a: Vector3<f64>,
        du: Vector3<f64>,
        runs: &[Range<usize>],
        row: &mut [u8],
        scratch: &mut SpanScratch,
    ) {
        let (Some(first), Some(last)) = (runs.first(), runs.last()) else {
            return;
        };
        let w = row.len();
        let cols = |lo: f64, hi: f64| -> Range<usize> {
            let start = if lo.is_nan() || lo <= 0.0 {
                0
            } else if lo >= w as f64 {
                w
            } else {
                let k = lo as usize;
                if (k as f64) < lo {
                    k + 1
                } else {
                    k
                }
            };
            let end = if hi.is_nan() || hi < 0.0 {
                0
            } else if hi >= (w - 1) as f64 {
                w
            } else {
                hi as usize + 1
            };
            start..end.max(start)
        };
        let inside = &mut scratch.inside;
        inside.clear();
        // The region itself: where the row's floor line crosses its edges.
        let crossings = &mut scratch.crossings;
        crossings.clear();
        let n = self.sides.len();
        let side = |k: usize| self.sides[k].0 + self.sides[k].1 * v > 0.0;
        let mut side_prev = side(n - 1);
        for i in 0..n {
            let side_i = side(i);
            if side_i != side_prev {
                // Edge (i - 1) -> i crosses the row's floor line ...
                let e = &self.edges[(i + n - 1) % n];
                let u = e.row(v) * e.neg_inv_gu;
                // ... in front of the camera (where the ray goes down).
                if e.gu != 0.0 && a.z + u * du.z < 0.0 {
                    crossings.push(u);
                }
            }
            side_prev = side_i;
        }
        crossings.sort_unstable_by(f64::total_cmp);
        // Parity from the end of the floor line at infinity (the horizon),
        // which is outside; the other end may be a finite point inside.
        let m = crossings.len();
        if du.z > 0.0 {
            // The horizon is at the high end.
            let mut k = m;
            while k >= 2 {
                inside.push(cols(crossings[k - 2], crossings[k - 1]));
                k -= 2;
            }
            if k == 1 {
                inside.push(cols(f64::NEG_INFINITY, crossings[0]));
            }
        } else {
            let mut k = 0;
            while k + 1 < m {
                inside.push(cols(crossings[k], crossings[k + 1]));
                k += 2;
            }
            if k < m {
                inside.push(cols(crossings[k], f64::INFINITY));
            }
        }
        // The margin: every edge grown by the square, culled by the bounding
        // box of the row's floor between its first and last floor pixel.
        let (xa, ya) = self.floor_point(a + du * first.start as f64);
        let (xb, yb) = self.floor_point(a + du * (last.end - 1) as f64);
        let pad = 1e-9;
        let (bx0, bx1) = (xa.min(xb) - pad, xa.max(xb) + pad);
        let (by0, by1) = (ya.min(yb) - pad, ya.max(yb) + pad);
        'hex: for hex in &self.hexes {
            let (x0, y0, x1, y1) = hex.bbox;
            if x0 > bx1 || x1 < bx0 || y0 > by1 || y1 < by0 {
                continue;
            }
            let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
            for h in &hex.sides {
                let g0 = h.row(v);
                if h.gu > 0.0 {
                    hi = hi.min(g0 * h.neg_inv_gu);
                } else if h.gu < 0.0 {
                    lo = lo.max(g0 * h.neg_inv_gu);
                } else if g0 > 0.0 {
                    continue 'hex;
                }
            }
            if lo <= hi {
                inside.push(cols(lo, hi));
            }
        }
        inside.retain(|r| !r.is_empty());
        inside.sort_unstable_by_key(|r| r.start);
        for run in runs {
            let mut c = run.start;
            for r in inside.iter() {
                if c >= run.end {
                    break;
                }
                if r.end <= c {
                    continue;
                }
                if r.start > c {
                    let stop = r.start.min(run.end);
                    row[c..stop].fill(BEYOND_LABEL);
                }
                c = c.max(r.end);
            }
            if c < run.end {
                row[c..run.end].fill(BEYOND_LABEL);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::layout::PlanWall;
    use crate::geometry::Segment2;
    use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    // `camera`, `camera_rolled`, `room_with_door`: shared with the render bench.
    include!("../../tests/render_fixtures/mod.rs");

    /// An 8 x 5 m room with a 1.4 m door at x = 8, y in [1.8, 3.2], and the
    /// explored floor a little inside it (a concave outline: an alcove).
    fn room() -> FloorPlan {
        room_with_door((1.8, 3.2), 5)
    }

    /// Whether the square of half-width `m` around `q` meets segment `ab`
    /// (Liang-Barsky clipping of the segment to the square).
    fn square_meets(q: Point2<f64>, m: f64, a: Point2<f64>, b: Point2<f64>) -> bool {
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let d = b - a;
        for (p, dd) in [(a.x - q.x, d.x), (a.y - q.y, d.y)] {
            // -m <= p + t dd <= m
            if dd == 0.0 {
                if p.abs() > m {
                    return false;
                }
                continue;
            }
            let (s0, s1) = ((-m - p) / dd, (m - p) / dd);
            t0 = t0.max(s0.min(s1));
            t1 = t1.min(s0.max(s1));
        }
        t0 <= t1
    }

    fn contains(poly: &[Point2<f64>], q: Point2<f64>) -> bool {
        let n = poly.len();
        let mut inside = false;
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            if (a.y > q.y) != (b.y > q.y) && q.x < a.x + (q.y - a.y) * (b.x - a.x) / (b.y - a.y) {
                inside = !inside;
            }
        }
        inside
    }

    /// The floor of every pixel is beyond exactly when its floor point lies
    /// farther than the margin (maximum norm) outside the region, judged
    /// point by point with an independent test; everything else is the
    /// per-pixel cast's.
    #[test]
    fn beyond_is_the_grown_region_complement() {
        let plan = room();
        let intr = Intrinsics::paper_dataset().scaled(640, 360);
        let (w, h) = (640usize, 360usize);
        let mut seen_beyond_floor = 0;
        let (mut differ, mut total) = (0usize, 0usize);
        // Level views through the door, then random ones: rolled (rows not
        // level, so a row's floor line may start inside the region) and
        // steep (the nadir in view).
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let mut poses: Vec<Isometry3<f64>> = [
            (1.0, 1.5, 0.25),
            (5.0, 2.5, 0.0),
            (6.5, 4.0, -0.8),
            (3.0, 4.0, 2.0),
        ]
        .iter()
        .map(|&(x, y, yaw)| camera(x, y, yaw))
        .collect();
        for _ in 0..8 {
            poses.push(camera_rolled(
                rng.random_range(0.5..7.5),
                rng.random_range(0.5..4.5),
                rng.random_range(-PI..PI),
                rng.random_range(0.0..1.5),
                rng.random_range(-0.8..0.8),
            ));
        }
        for t in poses {
            let fast = render_plan(&plan, &intr, &t).expect("walls");
            let reference = render_plan_per_pixel(&plan, &intr, &t).expect("walls");
            let rays = PixelRays::new(&intr, &t);
            let o = rays.origin;
            for v in 0..h {
                for u in 0..w {
                    let (f, r) = (fast[v * w + u], reference[v * w + u]);
                    total += 1;
                    if f != r {
                        differ += 1;
                        // Only the grown region's outline may differ.
                        assert_eq!((f.min(r), f.max(r)), (FLOOR, BEYOND_LABEL), "({u}, {v})");
                    }
                    if r != FLOOR && r != BEYOND_LABEL {
                        assert_eq!(f, r, "walls are the cast's at ({u}, {v})");
                    }
                    let d = rays.ray(u as f64, v as f64);
                    // Floor rays (misses above the horizon are beyond too).
                    if (f == FLOOR || f == BEYOND_LABEL) && d.z < 0.0 {
                        let s = -o.z / d.z;
                        let q = Point2::new(o.x + s * d.x, o.y + s * d.y);
                        let n = plan.region.len();
                        let near = contains(&plan.region, q)
                            || (0..n).any(|i| {
                                square_meets(
                                    q,
                                    BEYOND_MARGIN,
                                    plan.region[i],
                                    plan.region[(i + 1) % n],
                                )
                            });
                        assert_eq!(f == FLOOR, near, "({u}, {v}) floor at {q:?}");
                        seen_beyond_floor += usize::from(!near);
                    }
                }
            }
        }
        println!("{seen_beyond_floor} floor pixels beyond; {differ} of {total} differ from the reference");
        assert!(
            seen_beyond_floor > 1000,
            "the door shows floor beyond: {seen_beyond_floor}"
        );
        // The raster reference's 5 cm cells shift the outline a little.
        assert!(differ * 200 < total, "{differ} of {total}");
    }

    #[test]
    fn no_walls_no_labels() {
        let plan = FloorPlan::default();
        let intr = Intrinsics::paper_dataset().scaled(64, 36);
        assert!(render_plan(&plan, &intr, &camera(0.0, 0.0, 0.0)).is_none());
    }
}
