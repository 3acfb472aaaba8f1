//! The segmentation of a floor plan (DESIGN.md step 7; the paper projects
//! its floor plan onto the images, section III): the plan's walls rendered
//! with the camera pose, nearest surface first, and the floor seen beyond the
//! mapped region marked as a wall the map does not hold.

use super::layout::{FloorPlan, BEYOND_LABEL};
use crate::camera::Intrinsics;
use crate::render::{render_plan_labels, PixelRays, RenderOptions, FLOOR};
use nalgebra::{Isometry3, Point2};

/// Floor seen farther than this outside the floor region (m) is not floor
/// the map knows: the view through an opening ends on a wall beyond the map.
const BEYOND_MARGIN: f64 = 1.0;

/// The floor region as a raster, grown by a margin, for per-pixel tests.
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
/// (DESIGN step 7; the paper projects the floor plan onto the images): row
/// major `width x height`, 0 floor, 1..=253 the wall plane
/// ([`FloorPlan::label_walls`]), nearest surface wins (occlusion by the
/// walls in front). Walls reach the top of the image (the ground truth of
/// the paper's data labels no ceiling). What is seen beyond the map, above
/// the horizon through an opening or the floor farther than `BEYOND_MARGIN`
/// outside the floor region, is [`BEYOND_LABEL`]: a wall the map does not
/// hold. `None` for a plan without walls.
pub fn render_plan(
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
    let mut labels = render_plan_labels(&walls, 0.0, 1.0e3, intr, t_world_cam, &opts).ok()?;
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
