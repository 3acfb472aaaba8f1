//! Corner detection for tracking: Shi-Tomasi (minimum eigenvalue of the
//! structure tensor) on one pyramid level, non-maximum suppression, a quality
//! threshold relative to the strongest corner, and per-cell quotas over a grid
//! that grow towards the bottom of the image, where the floor is: floor points
//! are what the motion cues (eq. 3) are built from.

use nalgebra::Point2;

use super::pyramid::{sobel, Pyramid};

/// Corner detector settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CornerParams {
    /// Upper bound on the number of corners returned.
    pub max_corners: usize,
    /// Pyramid level the detector runs on (1 = half size: 4x fewer pixels and
    /// the corners are just as trackable).
    pub level: usize,
    /// Half-size of the structure tensor window at that level (1 = 3x3).
    pub block_radius: usize,
    /// Minimum score, as a fraction of the strongest score in the image.
    pub quality: f32,
    /// Minimum distance between returned corners, level-0 pixels.
    pub min_distance: f32,
    /// Grid columns for the spatial quotas.
    pub grid_cols: usize,
    /// Grid rows for the spatial quotas.
    pub grid_rows: usize,
    /// Quota of the bottom grid row relative to the top row (linear in between).
    pub bottom_weight: f32,
    /// Margin from the image border, level-0 pixels.
    pub border: f32,
}

impl Default for CornerParams {
    fn default() -> Self {
        Self {
            max_corners: 1000,
            level: 1,
            block_radius: 1,
            quality: 0.003,
            min_distance: 10.0,
            grid_cols: 8,
            grid_rows: 6,
            bottom_weight: 3.0,
            border: 12.0,
        }
    }
}

/// Box sum of radius `r` along x then y of a w x h f32 image, in place
/// (the window is cut at the image border).
///
/// Both passes add whole shifted rows, tap by tap in window order, so the
/// inner loops are element-wise and vectorise; the sums are the same as
/// adding each window left to right.
fn box_filter(data: &mut [f32], w: usize, h: usize, r: usize, tmp: &mut Vec<f32>) {
    tmp.clear();
    tmp.resize(w.max(h), 0.0);
    for y in 0..h {
        let row = &mut data[y * w..(y + 1) * w];
        tmp[..w].copy_from_slice(row);
        if w > 2 * r {
            // Interior: x - r >= 0 and x + r < w.
            let n = w - 2 * r;
            let o = &mut row[r..r + n];
            o.copy_from_slice(&tmp[..n]);
            for k in 1..=2 * r {
                for (o, &v) in o.iter_mut().zip(&tmp[k..k + n]) {
                    *o += v;
                }
            }
        }
        for x in (0..r.min(w)).chain(w.saturating_sub(r).max(r.min(w))..w) {
            let lo = x.saturating_sub(r);
            let hi = (x + r).min(w - 1);
            row[x] = tmp[lo..=hi].iter().sum();
        }
    }
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        let lo = y.saturating_sub(r);
        let hi = (y + r).min(h - 1);
        let acc = &mut out[y * w..(y + 1) * w];
        acc.copy_from_slice(&data[lo * w..(lo + 1) * w]);
        for yy in lo + 1..=hi {
            for (a, v) in acc.iter_mut().zip(&data[yy * w..(yy + 1) * w]) {
                *a += *v;
            }
        }
    }
    data.copy_from_slice(&out);
}

/// Minimum-eigenvalue (Shi-Tomasi) response of a pyramid level, w x h.
pub fn min_eigen_response(
    pyr: &Pyramid,
    level: usize,
    block_radius: usize,
) -> (Vec<f32>, usize, usize) {
    let img = pyr.level(level.min(pyr.num_levels() - 1));
    let (w, h) = (img.width(), img.height());
    let (gx, gy) = sobel(&img);
    // Sobel is 8x the slope; scale products to intensity^2/px^2.
    let s = 1.0 / 64.0;
    let mut a: Vec<f32> = gx.iter().map(|&v| (v as f32) * (v as f32) * s).collect();
    let mut b: Vec<f32> = gx
        .iter()
        .zip(&gy)
        .map(|(&u, &v)| (u as f32) * (v as f32) * s)
        .collect();
    let mut c: Vec<f32> = gy.iter().map(|&v| (v as f32) * (v as f32) * s).collect();
    let mut tmp = Vec::new();
    box_filter(&mut a, w, h, block_radius, &mut tmp);
    box_filter(&mut b, w, h, block_radius, &mut tmp);
    box_filter(&mut c, w, h, block_radius, &mut tmp);
    let resp = a
        .iter()
        .zip(&b)
        .zip(&c)
        .map(|((&a, &b), &c)| {
            let m = 0.5 * (a + c);
            let d = (0.25 * (a - c) * (a - c) + b * b).sqrt();
            m - d
        })
        .collect();
    (resp, w, h)
}

/// Detects corners and returns them in level-0 pixel coordinates, strongest
/// first within the quota pass.
pub fn detect(pyr: &Pyramid, params: &CornerParams) -> Vec<Point2<f32>> {
    let level = params.level.min(pyr.num_levels() - 1);
    let scale = (1usize << level) as f32;
    let (resp, w, h) = min_eigen_response(pyr, level, params.block_radius.max(1));
    let max = resp.iter().cloned().fold(0.0f32, f32::max);
    if max <= 0.0 || w < 3 || h < 3 || params.max_corners == 0 {
        return Vec::new();
    }
    let thr = max * params.quality;
    let border = ((params.border / scale).ceil() as usize).max(1);
    // Local maxima (3x3) above the threshold.
    let mut cand: Vec<(f32, f32, f32)> = Vec::new();
    for y in border..h.saturating_sub(border) {
        let r = &resp[y * w..(y + 1) * w];
        let ru = &resp[(y - 1) * w..y * w];
        let rd = &resp[(y + 1) * w..(y + 2) * w];
        for x in border..w.saturating_sub(border) {
            let v = r[x];
            if v < thr {
                continue;
            }
            if v >= r[x - 1]
                && v > r[x + 1]
                && v >= ru[x - 1]
                && v >= ru[x]
                && v >= ru[x + 1]
                && v > rd[x - 1]
                && v > rd[x]
                && v > rd[x + 1]
            {
                // Sub-pixel peak by a parabola through the neighbours.
                let sub = |m: f32, c: f32, p: f32| {
                    let den = m - 2.0 * c + p;
                    if den < 0.0 {
                        (0.5 * (m - p) / den).clamp(-0.5, 0.5)
                    } else {
                        0.0
                    }
                };
                let dx = sub(r[x - 1], v, r[x + 1]);
                let dy = sub(ru[x], v, rd[x]);
                cand.push((v, (x as f32 + dx) * scale, (y as f32 + dy) * scale));
            }
        }
    }
    cand.sort_by(|p, q| q.0.total_cmp(&p.0));

    let (w0, h0) = pyr.size();
    let cols = params.grid_cols.max(1);
    let rows = params.grid_rows.max(1);
    let weights: Vec<f32> = (0..rows)
        .map(|r| {
            let t = if rows > 1 {
                r as f32 / (rows - 1) as f32
            } else {
                0.0
            };
            1.0 + (params.bottom_weight.max(0.0) - 1.0) * t
        })
        .collect();
    let wsum: f32 = weights.iter().sum();
    let quota: Vec<usize> = weights
        .iter()
        .map(|wr| ((params.max_corners as f32 * wr / (wsum * cols as f32)).round() as usize).max(1))
        .collect();
    let mut used = vec![0usize; rows * cols];

    // Minimum-distance grid: cells of size min_distance hold accepted points.
    let md = params.min_distance.max(1.0);
    let gcols = (w0 as f32 / md).ceil() as usize + 1;
    let grows = (h0 as f32 / md).ceil() as usize + 1;
    let mut occ: Vec<Vec<(f32, f32)>> = vec![Vec::new(); gcols * grows];
    let md2 = md * md;
    let mut out = Vec::with_capacity(params.max_corners);
    let mut taken = vec![false; cand.len()];
    let free = |occ: &Vec<Vec<(f32, f32)>>, x: f32, y: f32| -> bool {
        let gx = (x / md) as usize;
        let gy = (y / md) as usize;
        for yy in gy.saturating_sub(1)..=(gy + 1).min(grows - 1) {
            for xx in gx.saturating_sub(1)..=(gx + 1).min(gcols - 1) {
                for &(px, py) in &occ[yy * gcols + xx] {
                    if (px - x) * (px - x) + (py - y) * (py - y) < md2 {
                        return false;
                    }
                }
            }
        }
        true
    };
    for pass in 0..2 {
        for (i, &(_, x, y)) in cand.iter().enumerate() {
            if out.len() >= params.max_corners {
                break;
            }
            if taken[i] {
                continue;
            }
            let cx = ((x / w0 as f32 * cols as f32) as usize).min(cols - 1);
            let cy = ((y / h0 as f32 * rows as f32) as usize).min(rows - 1);
            if pass == 0 && used[cy * cols + cx] >= quota[cy] {
                continue;
            }
            if !free(&occ, x, y) {
                continue;
            }
            taken[i] = true;
            used[cy * cols + cx] += 1;
            occ[(y / md) as usize * gcols + (x / md) as usize].push((x, y));
            out.push(Point2::new(x, y));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::image::GrayImage;

    #[test]
    fn finds_checkerboard_corners() {
        // 16-pixel squares: inner corners at multiples of 16.
        let img = GrayImage::from_fn(160, 128, |x, y| {
            if ((x / 16) + (y / 16)) % 2 == 0 {
                40
            } else {
                210
            }
        });
        let pyr = Pyramid::build(&img.view(), 3);
        let params = CornerParams {
            level: 0,
            min_distance: 8.0,
            border: 8.0,
            ..CornerParams::default()
        };
        let c = detect(&pyr, &params);
        assert!(c.len() >= 30, "found {}", c.len());
        for p in &c {
            // Sobel corners sit between pixels 15 and 16: within 1 px of a grid point.
            let ex = (p.x + 0.5) / 16.0;
            let ey = (p.y + 0.5) / 16.0;
            assert!((ex - ex.round()).abs() * 16.0 <= 1.0, "{p:?}");
            assert!((ey - ey.round()).abs() * 16.0 <= 1.0, "{p:?}");
        }
    }

    #[test]
    fn quotas_favour_the_bottom() {
        // Uniform random texture: the bottom half must get more corners.
        let mut s = 12345u32;
        let img = GrayImage::from_fn(640, 480, |_, _| {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 24) as u8
        });
        let pyr = Pyramid::build(&img.view(), 3);
        let params = CornerParams {
            max_corners: 300,
            ..CornerParams::default()
        };
        let c = detect(&pyr, &params);
        assert_eq!(c.len(), 300);
        let bottom = c.iter().filter(|p| p.y > 240.0).count();
        assert!(bottom > 180, "bottom {bottom} of 300");
        for (i, p) in c.iter().enumerate() {
            for q in &c[i + 1..] {
                assert!((p - q).norm() >= params.min_distance - 1e-3);
            }
        }
    }
}
