//! Line segment detection, LSD-class (after von Gioi et al.'s Line Segment
//! Detector): level-line field from a 2x2 gradient, pseudo-ordering by
//! gradient magnitude, region growing over pixels whose level-line angle
//! agrees within a tolerance, a rectangle fitted to each region by its
//! weighted second moments, density-driven refinement, and a-contrario
//! validation (the number of false alarms, NFA, of the rectangle's aligned
//! pixel count under a binomial background model). Not Hough.
//!
//! Segments are split into vertical ones (candidates for the vertical
//! vanishing point of eq. 1) and the others (ground-wall boundary candidates).

use nalgebra::{Point2, Vector2, Vector3};

use super::image::GrayView;

/// Line detector and vertical split settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LineParams {
    /// Gradient quantisation error bound q (LSD's 2.0), intensity levels.
    pub quant: f32,
    /// Level-line angle tolerance of region growing, degrees (LSD's 22.5).
    pub angle_tolerance_deg: f32,
    /// Minimum fraction of region pixels inside the fitted rectangle.
    pub density: f32,
    /// Detection threshold on -log10(NFA) (0 = at most one false alarm per image).
    pub log_eps: f64,
    /// Magnitude bins of the pseudo-ordering.
    pub bins: usize,
    /// Minimum segment length, level-0 pixels.
    pub min_length: f32,
    /// Without a vanishing point: a segment is vertical if it is within this
    /// angle of the image y axis, degrees.
    pub vertical_tolerance_deg: f32,
    /// With a vanishing point: a segment is vertical if the line from its
    /// midpoint to the vanishing point is within this angle, degrees.
    pub vp_tolerance_deg: f32,
    /// Minimum length of vertical segments, level-0 pixels.
    pub min_vertical_length: f32,
}

impl Default for LineParams {
    fn default() -> Self {
        Self {
            quant: 2.0,
            angle_tolerance_deg: 22.5,
            density: 0.7,
            log_eps: 0.0,
            bins: 1024,
            min_length: 10.0,
            vertical_tolerance_deg: 20.0,
            vp_tolerance_deg: 2.0,
            min_vertical_length: 40.0,
        }
    }
}

/// A detected segment, level-0 pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineSegment {
    /// First endpoint.
    pub a: Point2<f32>,
    /// Second endpoint.
    pub b: Point2<f32>,
    /// Width of the supporting rectangle, level-0 pixels.
    pub width: f32,
    /// -log10(NFA) of the rectangle: larger is more significant.
    pub significance: f32,
}

impl LineSegment {
    /// Length, pixels.
    pub fn length(&self) -> f32 {
        (self.b - self.a).norm()
    }

    /// Midpoint.
    pub fn midpoint(&self) -> Point2<f32> {
        Point2::from((self.a.coords + self.b.coords) * 0.5)
    }

    /// Unit direction from `a` to `b`.
    pub fn direction(&self) -> Vector2<f32> {
        (self.b - self.a).normalize()
    }

    /// Angle between the segment and the line from its midpoint to a
    /// homogeneous image point `v` (a vanishing point, possibly at infinity), radians.
    pub fn angle_to_point(&self, v: &Vector3<f64>) -> f64 {
        let m = self.midpoint();
        let to = Vector2::new(v.x - v.z * m.x as f64, v.y - v.z * m.y as f64);
        let d = Vector2::new((self.b.x - self.a.x) as f64, (self.b.y - self.a.y) as f64);
        let (nt, nd) = (to.norm(), d.norm());
        if nt < 1e-12 || nd < 1e-12 {
            return 0.0;
        }
        (to.perp(&d).abs() / (nt * nd)).clamp(0.0, 1.0).asin()
    }
}

/// ln Gamma(x) for x > 0 (Lanczos, g = 7).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// -log10(NFA) of `k` aligned pixels out of `n` with alignment probability
/// `p`, for `log_nt` = log10 of the number of tests.
pub fn significance(n: usize, k: usize, p: f64, log_nt: f64) -> f64 {
    if n == 0 || k == 0 {
        return -log_nt;
    }
    let (nf, kf) = (n as f64, k as f64);
    let ln_term = ln_gamma(nf + 1.0) - ln_gamma(kf + 1.0) - ln_gamma(nf - kf + 1.0)
        + kf * p.ln()
        + (nf - kf) * (1.0 - p).ln();
    // Sum of the tail relative to its first term.
    let mut rel = 1.0f64;
    let mut term = 1.0f64;
    let r = p / (1.0 - p);
    for i in k..n {
        term *= (nf - i as f64) / (i as f64 + 1.0) * r;
        rel += term;
        if term < 1e-12 * rel {
            break;
        }
    }
    let log10_tail = ln_term / std::f64::consts::LN_10 + rel.log10();
    -log10_tail - log_nt
}

/// A fitted rectangle.
#[derive(Debug, Clone, Copy)]
struct Rect {
    x1: f64,
    y1: f64,
    x2: f64,
    y2: f64,
    width: f64,
    dx: f64,
    dy: f64,
    prec: f64,
    p: f64,
}

#[inline]
fn angle_diff(a: f64, b: f64) -> f64 {
    // Angles come from atan2 (and a rectangle's theta, within 3pi/2), so the
    // remainder is rarely needed: skip the slow fmod when it is a no-op.
    let mut d = (a - b).abs();
    if d >= 2.0 * std::f64::consts::PI {
        d %= 2.0 * std::f64::consts::PI;
    }
    if d > std::f64::consts::PI {
        d = 2.0 * std::f64::consts::PI - d;
    }
    d
}

/// The level-line field, stored with a one-pixel frame around the image so
/// that region growing visits the eight neighbours of any pixel without
/// bounds checks: image pixel (x, y) is at index `(y + 1) * stride + x + 1`.
struct Field {
    w: usize,
    h: usize,
    /// Row stride of the framed arrays, `w + 2`.
    stride: usize,
    /// Unit level-line direction (cos, sin of the level-line angle), from
    /// the gradient without trigonometry: every angle test is a dot product
    /// against the cosine of the tolerance. Zero where the angle is
    /// undefined (gradient at or below the quantisation threshold) and on
    /// the frame.
    dir: Vec<[f32; 2]>,
    mag: Vec<f32>,
    /// Region-growing state: 0 = free, 1 = taken (by a region, or from the
    /// start: undefined pixels and the frame).
    used: Vec<u8>,
    /// Largest gradient magnitude.
    max: f32,
}

/// One image row of the field: the 2x2 gradient of rows `r0`, `r1` (LSD's),
/// its magnitude, unit level-line direction and initial region state, and
/// the row's largest squared gradient. Branch-free, so that it vectorises.
///
/// The gradient components are integers; the squared norm is kept as one so
/// that its maximum is an integer reduction (which vectorises, a float max
/// does not) and `m > threshold` is `|g|^2 > (2 threshold)^2`.
#[inline(always)]
fn field_row(
    r0: &[u8],
    r1: &[u8],
    thr2: i32,
    mag: &mut [f32],
    dir: &mut [[f32; 2]],
    used: &mut [u8],
) -> i32 {
    let n = mag.len();
    let (a, b) = (&r0[..n], &r0[1..n + 1]);
    let (c, d) = (&r1[..n], &r1[1..n + 1]);
    let mut max = 0i32;
    for x in 0..n {
        let com1 = d[x] as i32 - a[x] as i32;
        let com2 = b[x] as i32 - c[x] as i32;
        let gx = com1 + com2;
        let gy = com1 - com2;
        let g2 = gx * gx + gy * gy;
        let def = g2 > thr2;
        let g = (g2 as f32).sqrt();
        mag[x] = 0.5 * g;
        // |g| = 2m: the level line (-gy, gx) / |g|.
        let inv = if def { 1.0 / g } else { 0.0 };
        dir[x] = [-(gy as f32) * inv, gx as f32 * inv];
        used[x] = u8::from(!def);
        max = max.max(g2);
    }
    max
}

/// [`field_row`] over all rows, compiled for AVX2 (8 pixels a step).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn field_rows_avx2(img: &GrayView, thr2: i32, f: &mut Field) -> i32 {
    field_rows(img, thr2, f)
}

#[inline(always)]
fn field_rows(img: &GrayView, thr2: i32, f: &mut Field) -> i32 {
    let (w, h, st) = (f.w, f.h, f.stride);
    let mut max = 0i32;
    // A plain loop (no closure), so that `field_rows_avx2`'s target features
    // apply to the inlined row kernel.
    for y in 0..h - 1 {
        let o = (y + 1) * st + 1;
        max = max.max(field_row(
            img.row(y),
            img.row(y + 1),
            thr2,
            &mut f.mag[o..o + w - 1],
            &mut f.dir[o..o + w - 1],
            &mut f.used[o..o + w - 1],
        ));
    }
    max
}

impl Field {
    fn new(img: &GrayView, threshold: f32) -> Self {
        let (w, h) = (img.width(), img.height());
        let stride = w + 2;
        let len = stride * (h + 2);
        let mut f = Self {
            w,
            h,
            stride,
            dir: vec![[0.0f32; 2]; len],
            mag: vec![0.0f32; len],
            // The frame, the last row and the last column (no 2x2 gradient)
            // stay taken.
            used: vec![1u8; len],
            max: 0.0,
        };
        let t2 = 2.0 * threshold as f64;
        // Largest integer |g|^2 with 0.5 |g| <= threshold.
        let thr2 = (t2 * t2).floor().min(i32::MAX as f64) as i32;
        #[cfg(target_arch = "x86_64")]
        let max2 = if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features the function is compiled for.
            unsafe { field_rows_avx2(img, thr2, &mut f) }
        } else {
            field_rows(img, thr2, &mut f)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let max2 = field_rows(img, thr2, &mut f);
        f.max = if max2 > thr2 {
            0.5 * (max2 as f32).sqrt()
        } else {
            0.0
        };
        f
    }

    /// Framed index of image pixel (x, y).
    #[inline]
    fn index(&self, x: usize, y: usize) -> usize {
        (y + 1) * self.stride + x + 1
    }
}

/// A region pixel: framed index and image coordinates (no divisions to get
/// them back).
#[derive(Debug, Clone, Copy)]
struct RegPx {
    i: u32,
    x: u16,
    y: u16,
}

/// Region pixels and the region's mean level-line angle.
///
/// The test "angle within `prec` of the region's mean angle" is done as
/// `cos(difference) >= cos(prec)` with the pixel's unit direction and the
/// region's summed direction, which needs a square root per added pixel
/// instead of an atan2, and no cos/sin per pixel. Neighbours are visited in
/// raster order, as LSD does.
fn grow_region(f: &Field, used: &mut [u8], seed: RegPx, prec: f64, reg: &mut Vec<RegPx>) -> f64 {
    reg.clear();
    reg.push(seed);
    used[seed.i as usize] = 1;
    let [c0, s0] = f.dir[seed.i as usize];
    let (mut sx, mut sy) = (c0 as f64, s0 as f64);
    let mut norm = (sx * sx + sy * sy).sqrt();
    let cos_prec = prec.min(std::f64::consts::PI).cos();
    let st = f.stride as isize;
    let nb: [(isize, i32, i32); 8] = [
        (-st - 1, -1, -1),
        (-st, 0, -1),
        (-st + 1, 1, -1),
        (-1, -1, 0),
        (1, 1, 0),
        (st - 1, -1, 1),
        (st, 0, 1),
        (st + 1, 1, 1),
    ];
    let mut k = 0;
    while k < reg.len() {
        let px = reg[k];
        for &(off, dx, dy) in &nb {
            // The frame is taken, so every neighbour index is in bounds.
            let j = (px.i as isize + off) as usize;
            if used[j] != 0 {
                continue;
            }
            let [c, s] = f.dir[j];
            let (c, s) = (c as f64, s as f64);
            if c * sx + s * sy >= cos_prec * norm {
                used[j] = 1;
                reg.push(RegPx {
                    i: j as u32,
                    x: (px.x as i32 + dx) as u16,
                    y: (px.y as i32 + dy) as u16,
                });
                sx += c;
                sy += s;
                norm = (sx * sx + sy * sy).sqrt();
            }
        }
        k += 1;
    }
    if reg.len() == 1 {
        // The level-line angle, atan2(gx, -gy).
        (s0 as f64).atan2(c0 as f64)
    } else {
        sy.atan2(sx)
    }
}

fn region_to_rect(f: &Field, reg: &[RegPx], reg_angle: f64, prec: f64, p: f64) -> Rect {
    let (mut sw, mut sx, mut sy) = (0.0f64, 0.0f64, 0.0f64);
    for px in reg {
        let w = f.mag[px.i as usize] as f64;
        sw += w;
        sx += w * (px.x as f64 + 0.5);
        sy += w * (px.y as f64 + 0.5);
    }
    let (cx, cy) = (sx / sw, sy / sw);
    let (mut sxx, mut sxy, mut syy) = (0.0f64, 0.0f64, 0.0f64);
    for px in reg {
        let w = f.mag[px.i as usize] as f64;
        let dx = px.x as f64 + 0.5 - cx;
        let dy = px.y as f64 + 0.5 - cy;
        sxx += w * dx * dx;
        sxy += w * dx * dy;
        syy += w * dy * dy;
    }
    let mut theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    if angle_diff(theta, reg_angle) > prec {
        theta += std::f64::consts::PI;
    }
    let (dx, dy) = (theta.cos(), theta.sin());
    let (mut l_min, mut l_max, mut w_min, mut w_max) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for px in reg {
        let qx = px.x as f64 + 0.5 - cx;
        let qy = px.y as f64 + 0.5 - cy;
        let l = qx * dx + qy * dy;
        let w = -qx * dy + qy * dx;
        l_min = l_min.min(l);
        l_max = l_max.max(l);
        w_min = w_min.min(w);
        w_max = w_max.max(w);
    }
    // As LSD: the line passes through the weighted centroid (a stray pixel
    // widens the rectangle but does not move the line).
    let (ccx, ccy) = (cx, cy);
    Rect {
        x1: ccx + l_min * dx,
        y1: ccy + l_min * dy,
        x2: ccx + l_max * dx,
        y2: ccy + l_max * dy,
        width: (w_max - w_min).max(1.0),
        dx,
        dy,
        prec,
        p,
    }
}

/// Pixels inside the rectangle; `dots` receives, for each of them with a
/// defined angle, the cosine of its angle to the rectangle's direction
/// (aligned within `prec` means `dot >= cos(prec)`, see [`count_aligned`]).
fn rect_dots(f: &Field, r: &Rect, dots: &mut Vec<f64>) -> usize {
    dots.clear();
    let hw = 0.5 * r.width;
    let xs = [
        r.x1 - r.dy * hw,
        r.x1 + r.dy * hw,
        r.x2 - r.dy * hw,
        r.x2 + r.dy * hw,
    ];
    let ys = [
        r.y1 + r.dx * hw,
        r.y1 - r.dx * hw,
        r.y2 + r.dx * hw,
        r.y2 - r.dx * hw,
    ];
    let x0 = xs.iter().cloned().fold(f64::MAX, f64::min).floor().max(0.0) as usize;
    let x1 = (xs.iter().cloned().fold(f64::MIN, f64::max).ceil() as isize).min(f.w as isize - 1);
    let y0 = ys.iter().cloned().fold(f64::MAX, f64::min).floor().max(0.0) as usize;
    let y1 = (ys.iter().cloned().fold(f64::MIN, f64::max).ceil() as isize).min(f.h as isize - 1);
    if x1 < 0 || y1 < 0 {
        return 0;
    }
    let half_len = 0.5 * ((r.x2 - r.x1).powi(2) + (r.y2 - r.y1).powi(2)).sqrt();
    let (mx, my) = (0.5 * (r.x1 + r.x2), 0.5 * (r.y1 + r.y2));
    let mut n = 0usize;
    // Per row, only the x interval where both rectangle constraints can
    // hold (one pixel of slack) is scanned: a diagonal rectangle covers a
    // small part of its bounding box. Every pixel still gets the exact test.
    let limit = |a: f64, lo: f64, hi: f64, range: &mut (f64, f64)| {
        if a.abs() > 1e-9 {
            let (p, q) = (lo / a, hi / a);
            range.0 = range.0.max(p.min(q));
            range.1 = range.1.min(p.max(q));
        }
    };
    for y in y0..=y1 as usize {
        let py = y as f64 + 0.5 - my;
        let mut range = (f64::MIN, f64::MAX);
        let lh = half_len + 0.5;
        limit(r.dx, -lh - py * r.dy, lh - py * r.dy, &mut range);
        limit(-r.dy, -hw - py * r.dx, hw - py * r.dx, &mut range);
        if range.0 > range.1 {
            continue;
        }
        let xa = (range.0 + mx - 0.5).floor() - 1.0;
        let xb = (range.1 + mx - 0.5).ceil() + 1.0;
        let xs = (xa.max(x0 as f64)) as usize;
        let xe = xb.min(x1 as f64);
        if xe < xs as f64 {
            continue;
        }
        for x in xs..=xe as usize {
            let px = x as f64 + 0.5 - mx;
            let py = y as f64 + 0.5 - my;
            let l = px * r.dx + py * r.dy;
            let w = -px * r.dy + py * r.dx;
            if l.abs() > half_len + 0.5 || w.abs() > hw {
                continue;
            }
            n += 1;
            let [c, s] = f.dir[f.index(x, y)];
            // Undefined pixels have a zero direction.
            if c != 0.0 || s != 0.0 {
                dots.push(c as f64 * r.dx + s as f64 * r.dy);
            }
        }
    }
    n
}

/// How many of `dots` are aligned within `prec`: angle difference <= prec
/// is cos(difference) >= cos(prec).
fn count_aligned(dots: &[f64], prec: f64) -> usize {
    let c = prec.min(std::f64::consts::PI).cos();
    dots.iter().filter(|&&d| d >= c).count()
}

fn rect_significance(f: &Field, r: &Rect, log_nt: f64, dots: &mut Vec<f64>) -> f64 {
    let n = rect_dots(f, r, dots);
    significance(n, count_aligned(dots, r.prec), r.p, log_nt)
}

/// LSD's rectangle improvement: finer precision, then thinner rectangles.
/// The precision steps keep the rectangle, so its pixels are scanned once
/// for all of them.
fn improve_rect(f: &Field, r: &mut Rect, log_nt: f64) -> f64 {
    let mut dots = Vec::new();
    let n = rect_dots(f, r, &mut dots);
    let mut best = significance(n, count_aligned(&dots, r.prec), r.p, log_nt);
    let mut cand = *r;
    for _ in 0..5 {
        cand.p *= 0.5;
        cand.prec = cand.p * std::f64::consts::PI;
        let s = significance(n, count_aligned(&dots, cand.prec), cand.p, log_nt);
        if s > best {
            best = s;
            *r = cand;
        }
    }
    let mut cand = *r;
    for _ in 0..5 {
        if cand.width - 0.5 < 1.0 {
            break;
        }
        cand.width -= 0.5;
        let s = rect_significance(f, &cand, log_nt, &mut dots);
        if s > best {
            best = s;
            *r = cand;
        }
    }
    best
}

fn density(reg_len: usize, r: &Rect) -> f64 {
    let len = ((r.x2 - r.x1).powi(2) + (r.y2 - r.y1).powi(2)).sqrt();
    reg_len as f64 / (len * r.width).max(1.0)
}

/// Detects line segments in `img` (typically pyramid level 1) and returns
/// them in level-0 pixels: a pixel position p of `img` maps to `scale * p`.
pub fn detect_segments(img: &GrayView, scale: f32, params: &LineParams) -> Vec<LineSegment> {
    let (w, h) = (img.width(), img.height());
    if w < 3 || h < 3 {
        return Vec::new();
    }
    let tau = (params.angle_tolerance_deg as f64).to_radians();
    let p = tau / std::f64::consts::PI;
    let threshold = (params.quant as f64 / tau.sin()) as f32;
    let field = Field::new(img, threshold);
    let max_mag = field.max;
    if max_mag <= 0.0 {
        return Vec::new();
    }
    let log_nt = 2.5 * ((w as f64).log10() + (h as f64).log10()) + 11f64.log10();
    let min_reg = (-log_nt / p.log10()).ceil() as usize;

    // Pseudo-ordering: counting sort of the defined (initially free) pixels
    // by magnitude, strongest first; raster order within a bin.
    let bins = params.bins.clamp(2, u16::MAX as usize);
    let to_bin = (bins - 1) as f32 / max_mag;
    let mut bin = vec![u16::MAX; field.mag.len()];
    let mut counts = vec![0u32; bins + 1];
    for ((b, &m), &u) in bin.iter_mut().zip(&field.mag).zip(&field.used) {
        if u == 0 {
            let k = bins - 1 - ((m * to_bin) as usize).min(bins - 1);
            *b = k as u16;
            counts[k] += 1;
        }
    }
    let mut fill = vec![0u32; bins + 1];
    for k in 0..bins {
        fill[k + 1] = fill[k] + counts[k];
    }
    let mut order = vec![0u32; fill[bins] as usize];
    for (i, &b) in bin.iter().enumerate() {
        if b != u16::MAX {
            let f = &mut fill[b as usize];
            order[*f as usize] = i as u32;
            *f += 1;
        }
    }
    drop(bin);

    let mut used = field.used.clone();
    let mut reg = Vec::with_capacity(1024);
    let mut out = Vec::new();
    let min_len = (params.min_length / scale) as f64;
    let st = field.stride;
    for &seed in &order {
        if used[seed as usize] != 0 {
            continue;
        }
        let seed = RegPx {
            i: seed,
            x: (seed as usize % st - 1) as u16,
            y: (seed as usize / st - 1) as u16,
        };
        let reg_angle = grow_region(&field, &mut used, seed, tau, &mut reg);
        if reg.len() < min_reg {
            continue;
        }
        let mut rect = region_to_rect(&field, &reg, reg_angle, tau, p);
        // Refinement: a region much wider than its pixels (a curve, or two
        // lines joined) is regrown with a tighter tolerance, then shrunk
        // around its seed until it is dense enough.
        if density(reg.len(), &rect) < params.density as f64 {
            for px in &reg {
                used[px.i as usize] = 0;
            }
            let tau2 = tau * 0.5;
            let ang2 = grow_region(&field, &mut used, seed, tau2, &mut reg);
            if reg.len() < 2 {
                continue;
            }
            rect = region_to_rect(&field, &reg, ang2, tau, p);
            let (sx, sy) = (seed.x as f64 + 0.5, seed.y as f64 + 0.5);
            let mut radius =
                0.5 * ((rect.x2 - rect.x1).powi(2) + (rect.y2 - rect.y1).powi(2)).sqrt();
            while density(reg.len(), &rect) < params.density as f64 {
                radius *= 0.75;
                let r2 = radius * radius;
                let before = reg.len();
                reg.retain(|px| {
                    let dx = px.x as f64 + 0.5 - sx;
                    let dy = px.y as f64 + 0.5 - sy;
                    let keep = dx * dx + dy * dy <= r2;
                    if !keep {
                        used[px.i as usize] = 0;
                    }
                    keep
                });
                if reg.len() < 2 || reg.len() == before && radius < 1.0 {
                    break;
                }
                rect = region_to_rect(&field, &reg, ang2, tau, p);
            }
            if reg.len() < 2 || density(reg.len(), &rect) < params.density as f64 {
                continue;
            }
        }
        // The improvement only changes the rectangle's precision and width,
        // never its endpoints: reject short segments before paying for it.
        let len = ((rect.x2 - rect.x1).powi(2) + (rect.y2 - rect.y1).powi(2)).sqrt();
        if len < min_len {
            continue;
        }
        let sig = improve_rect(&field, &mut rect, log_nt);
        if sig <= params.log_eps {
            continue;
        }
        out.push(LineSegment {
            a: Point2::new(rect.x1 as f32 * scale, rect.y1 as f32 * scale),
            b: Point2::new(rect.x2 as f32 * scale, rect.y2 as f32 * scale),
            width: rect.width as f32 * scale,
            significance: sig as f32,
        });
    }
    out
}

/// Splits segments into (vertical, other). Without a vanishing point, vertical
/// means within `vertical_tolerance_deg` of the image y axis; with one
/// (homogeneous pixels, possibly at infinity), pointing at it within
/// `vp_tolerance_deg`. Vertical segments shorter than `min_vertical_length`
/// go to neither list (too short to constrain the vanishing point, too
/// vertical to be a ground-wall boundary).
pub fn split_vertical(
    segs: &[LineSegment],
    vp: Option<&Vector3<f64>>,
    params: &LineParams,
) -> (Vec<LineSegment>, Vec<LineSegment>) {
    let mut vert = Vec::new();
    let mut other = Vec::new();
    let sin_tol = (params.vertical_tolerance_deg as f64).to_radians().sin();
    let vp_tol = (params.vp_tolerance_deg as f64).to_radians();
    for s in segs {
        let is_vert = match vp {
            Some(v) => s.angle_to_point(v) <= vp_tol,
            None => {
                let d = s.b - s.a;
                (d.x.abs() as f64) <= sin_tol * d.norm() as f64
            }
        };
        if is_vert {
            if s.length() >= params.min_vertical_length {
                vert.push(*s);
            }
        } else {
            other.push(*s);
        }
    }
    (vert, other)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::image::GrayImage;

    #[test]
    fn ln_gamma_values() {
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-10);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-10);
        assert!((ln_gamma(101.0) - 363.739_375_555_563_5).abs() < 1e-8);
    }

    #[test]
    fn significance_grows_with_alignment() {
        let a = significance(100, 20, 0.125, 10.0);
        let b = significance(100, 60, 0.125, 10.0);
        assert!(b > a);
        assert!(b > 10.0);
        // k = n: tail = p^n exactly.
        let c = significance(10, 10, 0.125, 0.0);
        assert!((c + 10.0 * 0.125f64.log10()).abs() < 1e-9);
    }

    #[test]
    fn finds_the_edges_of_a_rectangle() {
        // A bright axis-aligned box on a dark background, slightly noisy.
        let mut s = 99u32;
        let img = GrayImage::from_fn(200, 160, |x, y| {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            let n = (s >> 29) as u8;
            if (50..150).contains(&x) && (40..120).contains(&y) {
                180 + n
            } else {
                60 + n
            }
        });
        let segs = detect_segments(&img.view(), 1.0, &LineParams::default());
        // Four long sides.
        let long: Vec<_> = segs.iter().filter(|s| s.length() > 60.0).collect();
        assert!(long.len() >= 4, "{segs:?}");
        let (vert, other) = split_vertical(&segs, None, &LineParams::default());
        // Edges lie between pixel centres 49|50, 149|150, 39|40 and 119|120.
        assert!(vert
            .iter()
            .any(|s| (s.midpoint().x - 49.5).abs() < 0.05 && s.length() > 70.0));
        assert!(vert
            .iter()
            .any(|s| (s.midpoint().x - 149.5).abs() < 0.05 && s.length() > 70.0));
        let top: f32 = other
            .iter()
            .filter(|s| (s.midpoint().y - 39.5).abs() < 0.05)
            .map(|s| s.length())
            .sum();
        assert!(top > 80.0, "top edge covered by {top} px");
        assert!(other
            .iter()
            .any(|s| (s.midpoint().y - 119.5).abs() < 0.05 && s.length() > 90.0));
    }
}
