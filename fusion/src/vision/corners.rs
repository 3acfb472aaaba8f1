//! Corner detection for tracking: Shi-Tomasi (minimum eigenvalue of the
//! structure tensor) on one pyramid level, non-maximum suppression, a quality
//! threshold relative to the strongest corner, and per-cell quotas over a grid
//! that grow towards the bottom of the image, where the floor is: floor points
//! are what the motion cues (eq. 3) are built from.

use nalgebra::Point2;

use super::image::GrayView;
use super::pyramid::Pyramid;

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

/// Sobel gradients (3x3, unnormalised: 8x the slope) of row `y`, rows and
/// columns replicated at the border, as [`super::pyramid::sobel`] computes them.
#[inline(always)]
fn sobel_row(img: &GrayView, y: usize, gx: &mut [f32], gy: &mut [f32]) {
    let (w, h) = (img.width(), img.height());
    let rm = img.row(y.saturating_sub(1));
    let r0 = img.row(y);
    let rp = img.row((y + 1).min(h - 1));
    let n = w - 2;
    // Shifted equal-length slices: element-wise, vectorisable.
    let (m0, m2) = (&rm[..n], &rm[2..]);
    let (c0, c2) = (&r0[..n], &r0[2..]);
    let (p0, p1, p2) = (&rp[..n], &rp[1..n + 1], &rp[2..]);
    let m1 = &rm[1..n + 1];
    let (ox, oy) = (&mut gx[1..n + 1], &mut gy[1..n + 1]);
    for x in 0..n {
        let a = |v: u8| v as i16;
        let sx = (a(m2[x]) - a(m0[x])) + 2 * (a(c2[x]) - a(c0[x])) + (a(p2[x]) - a(p0[x]));
        let sy = (a(p0[x]) - a(m0[x])) + 2 * (a(p1[x]) - a(m1[x])) + (a(p2[x]) - a(m2[x]));
        ox[x] = sx as f32;
        oy[x] = sy as f32;
    }
    gx[0] = gx[1];
    gy[0] = gy[1];
    gx[w - 1] = gx[w - 2];
    gy[w - 1] = gy[w - 2];
}

/// Box sum of radius `r` along a row (the window is cut at the ends): taps
/// added in window order, whole shifted rows at a time, so that the loops
/// are element-wise and vectorise.
#[inline(always)]
fn box_row(src: &[f32], r: usize, out: &mut [f32]) {
    let w = src.len();
    if w > 2 * r {
        // Interior: x - r >= 0 and x + r < w.
        let n = w - 2 * r;
        let o = &mut out[r..r + n];
        o.copy_from_slice(&src[..n]);
        for k in 1..=2 * r {
            for (o, &v) in o.iter_mut().zip(&src[k..k + n]) {
                *o += v;
            }
        }
    }
    for x in (0..r.min(w)).chain(w.saturating_sub(r).max(r.min(w))..w) {
        let lo = x.saturating_sub(r);
        let hi = (x + r).min(w - 1);
        out[x] = src[lo..=hi].iter().sum();
    }
}

/// Shi-Tomasi response, streamed row by row: Sobel gradients, their
/// products (the structure tensor's entries), box sums over the block and
/// the smaller eigenvalue, with only `2 r + 1` rows of box-summed products
/// kept (no full-image intermediate planes).
#[inline(always)]
fn response_rows(img: &GrayView, r: usize, resp: &mut [f32]) {
    let (w, h) = (img.width(), img.height());
    let nring = 2 * r + 1;
    // Sobel is 8x the slope; scale products to intensity^2/px^2.
    let s = 1.0 / 64.0;
    let mut gx = vec![0.0f32; w];
    let mut gy = vec![0.0f32; w];
    let mut prod = vec![0.0f32; 3 * w];
    // Box-summed rows of the products a = gx^2, b = gx gy, c = gy^2; row k in
    // slot k % nring.
    let mut ring = vec![0.0f32; 3 * nring * w];
    let mut acc = vec![0.0f32; 3 * w];
    let mut next = 0;
    for y in 0..h {
        let need = (y + r).min(h - 1);
        while next <= need {
            sobel_row(img, next, &mut gx, &mut gy);
            let (pa, rest) = prod.split_at_mut(w);
            let (pb, pc) = rest.split_at_mut(w);
            for x in 0..w {
                let (u, v) = (gx[x], gy[x]);
                pa[x] = u * u * s;
                pb[x] = u * v * s;
                pc[x] = v * v * s;
            }
            let slot = &mut ring[3 * w * (next % nring)..3 * w * (next % nring + 1)];
            for q in 0..3 {
                box_row(&prod[q * w..(q + 1) * w], r, &mut slot[q * w..(q + 1) * w]);
            }
            next += 1;
        }
        let lo = y.saturating_sub(r);
        let first = lo % nring;
        acc.copy_from_slice(&ring[3 * w * first..3 * w * (first + 1)]);
        for k in lo + 1..=need {
            let sl = &ring[3 * w * (k % nring)..3 * w * (k % nring + 1)];
            for (a, &v) in acc.iter_mut().zip(sl) {
                *a += v;
            }
        }
        let (a, rest) = acc.split_at(w);
        let (b, c) = rest.split_at(w);
        let out = &mut resp[y * w..(y + 1) * w];
        for x in 0..w {
            let (a, b, c) = (a[x], b[x], c[x]);
            let m = 0.5 * (a + c);
            let d = (0.25 * (a - c) * (a - c) + b * b).sqrt();
            out[x] = m - d;
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn response_rows_avx2(img: &GrayView, r: usize, resp: &mut [f32]) {
    response_rows(img, r, resp);
}

/// Minimum-eigenvalue (Shi-Tomasi) response of a pyramid level, w x h.
pub fn min_eigen_response(
    pyr: &Pyramid,
    level: usize,
    block_radius: usize,
) -> (Vec<f32>, usize, usize) {
    let img = pyr.level(level.min(pyr.num_levels() - 1));
    let (w, h) = (img.width(), img.height());
    let mut resp = vec![0.0f32; w * h];
    if w < 3 || h < 3 {
        return (resp, w, h);
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        unsafe { response_rows_avx2(&img, block_radius, &mut resp) };
        return (resp, w, h);
    }
    response_rows(&img, block_radius, &mut resp);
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
    fn streamed_response_matches_the_direct_computation() {
        let mut s = 3u32;
        let img = GrayImage::from_fn(45, 23, |_, _| {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 24) as u8
        });
        let pyr = Pyramid::build(&img.view(), 1);
        let (gx, gy) = crate::vision::pyramid::sobel(&img.view());
        let (w, h) = (45usize, 23usize);
        for r in [1usize, 2] {
            let (resp, rw, rh) = min_eigen_response(&pyr, 0, r);
            assert_eq!((rw, rh), (w, h));
            for y in 0..h {
                for x in 0..w {
                    let (mut a, mut b, mut c) = (0.0f32, 0.0f32, 0.0f32);
                    for yy in y.saturating_sub(r)..=(y + r).min(h - 1) {
                        for xx in x.saturating_sub(r)..=(x + r).min(w - 1) {
                            let (u, v) = (gx[yy * w + xx] as f32, gy[yy * w + xx] as f32);
                            a += u * u / 64.0;
                            b += u * v / 64.0;
                            c += v * v / 64.0;
                        }
                    }
                    let want = 0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt();
                    let got = resp[y * w + x];
                    assert!(
                        (got - want).abs() <= 1e-3 * (a + c).max(1.0),
                        "r {r} ({x}, {y}): {got} vs {want}"
                    );
                }
            }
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
