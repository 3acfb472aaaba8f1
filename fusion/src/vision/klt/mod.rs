//! Pyramidal Kanade-Lucas-Tomasi tracking (forward-additive Lucas-Kanade with
//! the template's gradients, as in Bouguet's pyramidal formulation), with
//! bilinear interpolation, bias-compensated residuals, a forward-backward
//! check, and an optional motion prior.
//!
//! The prior is a 3x3 homography of the floor plane mapping pixels of image i
//! to pixels of image j. Consecutive keyframes are 10-25 cm apart, so floor
//! points near the camera move by a hundred pixels or more and their patches
//! shear and scale; a pure pyramid search from zero motion loses them. With a
//! prior, each feature starts at `H p` and its template is sampled in image i
//! through the inverse of the local affine part `A` of `H` (its Jacobian at
//! `p`): `J(H p + y) = I(p + A^-1 y)`, so an axis-aligned window of image j is
//! compared with a template of the right shape, and the iterations keep the
//! fast translational sampling (the template is warped once per level). Features off the floor get a
//! wrong initial guess; the pyramid search still recovers those whose error
//! is within its reach, and the forward-backward check rejects the others.

use nalgebra::{Matrix2, Matrix3, Point2, Vector3};

use super::image::GrayView;
use super::pyramid::{Pyramid, BORDER};

#[cfg(target_arch = "x86_64")]
mod simd;
#[cfg(target_arch = "x86_64")]
use simd::{sample_patch_avx2, sample_residual_avx2, template_core_avx2};

/// KLT settings.
#[derive(Debug, Clone, PartialEq)]
pub struct KltParams {
    /// Window side, pixels (odd).
    pub window: usize,
    /// Pyramid levels used (capped by the pyramids'). 5 levels (a 1/16 top)
    /// reach the 150 px motions of floor points between the dataset's keyframes.
    pub levels: usize,
    /// Gauss-Newton iterations per level, at most.
    pub max_iterations: usize,
    /// Stop when the update is below this, pixels of the level.
    pub epsilon: f32,
    /// Minimum of the smallest eigenvalue of the gradient matrix divided by
    /// the window area, intensity^2/px^2: below it the patch is untextured.
    pub min_eigen: f32,
    /// Forward-backward round-trip error above which a track is rejected, pixels.
    pub fb_threshold: f32,
    /// Subtract the patch means before comparing (robust to exposure
    /// changes). Without it, a gain change of a tenth between keyframes
    /// (auto-exposure) loses most tracks of a low-contrast floor and moves
    /// the others by 0.3-0.6 px, which tilted each pair's floor normal by
    /// 0.2-1.5 deg (`sim/examples/frontend_diag.rs`, docs/design.md §5.2).
    pub bias_compensation: bool,
    /// With a prior, the template is sampled through the prior's local affine
    /// shape on the finest `affine_levels` levels (once per level; coarser
    /// levels use the plain template).
    pub affine_levels: usize,
}

impl Default for KltParams {
    fn default() -> Self {
        Self {
            window: 21,
            levels: 5,
            max_iterations: 10,
            epsilon: 0.03,
            min_eigen: 0.3,
            fb_threshold: 1.0,
            bias_compensation: true,
            affine_levels: 5,
        }
    }
}

/// Outcome of tracking one feature.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackStatus {
    /// Tracked both ways and the round trip closes within the threshold.
    Tracked,
    /// Left the image.
    OutOfBounds,
    /// The window has too little texture to be tracked.
    Untextured,
    /// Tracked, but the backward track does not return to the start.
    ForwardBackward,
}

/// A feature tracked from image i to image j.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Position in image i, level-0 pixels.
    pub p_i: Point2<f32>,
    /// Position in image j, level-0 pixels.
    pub p_j: Point2<f32>,
    /// Status.
    pub status: TrackStatus,
    /// Forward-backward round-trip error, pixels (infinite if not tracked back).
    pub fb_error: f32,
}

impl Track {
    /// Whether the track passed every check.
    #[inline]
    pub fn is_ok(&self) -> bool {
        self.status == TrackStatus::Tracked
    }
}

/// Reusable per-call buffers (no allocation per feature).
///
/// Window rows are stored with a stride of `n` rounded up to the SIMD width
/// ([`LANES`]): every row is then whole vectors, where a 21-wide row would
/// leave a 5-pixel scalar remainder per row. The padding columns of the
/// template gradients are zero, so they add nothing to the sums; `mask` is 1
/// on the window's columns and 0 on the padding (for the patch mean).
struct Scratch {
    n: usize,
    /// Row stride of the window buffers.
    stride: usize,
    /// Row stride of the template's apron patch (`stride + 2` columns are
    /// used), also whole vectors.
    pstride: usize,
    mask: Vec<f32>,
    patch: Vec<f32>,
    t: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    /// The level-0 template while the coarser levels use `t`, `gx`, `gy`.
    t0: Vec<f32>,
    gx0: Vec<f32>,
    gy0: Vec<f32>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        let stride = n.div_ceil(LANES) * LANES;
        let pstride = (stride + 2).div_ceil(LANES) * LANES;
        let len = n * stride;
        Self {
            n,
            stride,
            pstride,
            mask: (0..len)
                .map(|i| if i % stride < n { 1.0 } else { 0.0 })
                .collect(),
            patch: vec![0.0; ((n + 2) * pstride).max(len)],
            t: vec![0.0; len],
            gx: vec![0.0; len],
            gy: vec![0.0; len],
            t0: vec![0.0; len],
            gx0: vec![0.0; len],
            gy0: vec![0.0; len],
        }
    }

    /// Exchanges the working template with the stashed level-0 one (buffer
    /// swaps, no copy).
    fn swap_level0(&mut self) {
        std::mem::swap(&mut self.t, &mut self.t0);
        std::mem::swap(&mut self.gx, &mut self.gx0);
        std::mem::swap(&mut self.gy, &mut self.gy0);
    }
}

/// SIMD width the window buffers are laid out for (AVX2: 8 floats).
const LANES: usize = 8;

/// Samples a `rows` x `size` patch (row-major, rows `ostride` apart) whose
/// top-left sample is at (x0, y0).
#[inline(always)]
fn sample_translated(
    img: &GrayView,
    x0: f32,
    y0: f32,
    rows: usize,
    size: usize,
    ostride: usize,
    out: &mut [f32],
) {
    let fx = x0.floor();
    let fy = y0.floor();
    let (ax, ay) = (x0 - fx, y0 - fy);
    let (ix, iy) = (fx as isize, fy as isize);
    let (w, h) = (img.width() as isize, img.height() as isize);
    let w00 = (1.0 - ax) * (1.0 - ay);
    let w10 = ax * (1.0 - ay);
    let w01 = (1.0 - ax) * ay;
    let w11 = ax * ay;
    if ix >= 0 && iy >= 0 && ix + size as isize + 1 < w && iy + rows as isize + 1 < h {
        let (ix, iy) = (ix as usize, iy as usize);
        for r in 0..rows {
            let r0 = &img.row(iy + r)[ix..ix + size + 1];
            let r1 = &img.row(iy + r + 1)[ix..ix + size + 1];
            let o = &mut out[r * ostride..r * ostride + size];
            // Four shifted slices of equal length: bounds-check free, vectorisable.
            let (a, b) = (&r0[..size], &r0[1..]);
            let (c, d) = (&r1[..size], &r1[1..]);
            for ((((o, &a), &b), &c), &d) in o.iter_mut().zip(a).zip(b).zip(c).zip(d) {
                *o = w00 * a as f32 + w10 * b as f32 + w01 * c as f32 + w11 * d as f32;
            }
        }
    } else {
        let cx = |v: isize| v.clamp(0, w - 1) as usize;
        let cy = |v: isize| v.clamp(0, h - 1) as usize;
        for r in 0..rows {
            let y = iy + r as isize;
            let r0 = img.row(cy(y));
            let r1 = img.row(cy(y + 1));
            for c in 0..size {
                let x = ix + c as isize;
                let (xa, xb) = (cx(x), cx(x + 1));
                out[r * ostride + c] = w00 * r0[xa] as f32
                    + w10 * r0[xb] as f32
                    + w01 * r1[xa] as f32
                    + w11 * r1[xb] as f32;
            }
        }
    }
}

/// `(sum (j - t) gx, sum (j - t) gy, sum mask j)` over a patch, with
/// independent lane accumulators so that the compiler vectorises the reduction.
#[inline(always)]
fn residual_sums(j: &[f32], t: &[f32], gx: &[f32], gy: &[f32], mask: &[f32]) -> (f32, f32, f32) {
    const L: usize = LANES;
    let m = j.len() / L * L;
    let mut ax = [0.0f32; L];
    let mut ay = [0.0f32; L];
    let mut aj = [0.0f32; L];
    for ((((jc, tc), xc), yc), mc) in j[..m]
        .chunks_exact(L)
        .zip(t[..m].chunks_exact(L))
        .zip(gx[..m].chunks_exact(L))
        .zip(gy[..m].chunks_exact(L))
        .zip(mask[..m].chunks_exact(L))
    {
        for l in 0..L {
            let e = jc[l] - tc[l];
            ax[l] += e * xc[l];
            ay[l] += e * yc[l];
            aj[l] += jc[l] * mc[l];
        }
    }
    let (mut bx, mut by, mut sj) = (
        ax.iter().sum::<f32>(),
        ay.iter().sum::<f32>(),
        aj.iter().sum::<f32>(),
    );
    for k in m..j.len() {
        let e = j[k] - t[k];
        bx += e * gx[k];
        by += e * gy[k];
        sj += j[k] * mask[k];
    }
    (bx, by, sj)
}

/// Samples a `size` x `size` patch at `center + A (c - half, r - half)`
/// into rows of `stride` (>= `size`) floats; the padding is left as is.
#[inline(always)]
fn sample_affine(
    img: &GrayView,
    center: (f32, f32),
    a: &[f32; 4],
    size: usize,
    stride: usize,
    out: &mut [f32],
) {
    let half = (size / 2) as f32;
    let (w, h) = (img.width() as isize, img.height() as isize);
    for r in 0..size {
        let v = r as f32 - half;
        for c in 0..size {
            let u = c as f32 - half;
            let x = center.0 + a[0] * u + a[1] * v;
            let y = center.1 + a[2] * u + a[3] * v;
            let fx = x.floor();
            let fy = y.floor();
            let (ax, ay) = (x - fx, y - fy);
            let xa = (fx as isize).clamp(0, w - 1) as usize;
            let xb = (fx as isize + 1).clamp(0, w - 1) as usize;
            let ya = (fy as isize).clamp(0, h - 1) as usize;
            let yb = (fy as isize + 1).clamp(0, h - 1) as usize;
            let r0 = img.row(ya);
            let r1 = img.row(yb);
            out[r * stride + c] = (1.0 - ay) * ((1.0 - ax) * r0[xa] as f32 + ax * r0[xb] as f32)
                + ay * ((1.0 - ax) * r1[xa] as f32 + ax * r1[xb] as f32);
        }
    }
}

/// Jacobian of the homography `h` at `p` (pixels of the same level scale:
/// the Jacobian is invariant to the common pyramid scaling).
fn homography_jacobian(h: &Matrix3<f64>, p: Point2<f32>) -> Option<Matrix2<f64>> {
    let v = h * Vector3::new(p.x as f64, p.y as f64, 1.0);
    if v.z.abs() < 1e-12 {
        return None;
    }
    let (u, w) = (v.x / v.z, v.y / v.z);
    let iz = 1.0 / v.z;
    Some(Matrix2::new(
        (h[(0, 0)] - u * h[(2, 0)]) * iz,
        (h[(0, 1)] - u * h[(2, 1)]) * iz,
        (h[(1, 0)] - w * h[(2, 0)]) * iz,
        (h[(1, 1)] - w * h[(2, 1)]) * iz,
    ))
}

fn apply_h(h: &Matrix3<f64>, p: Point2<f32>) -> Option<Point2<f32>> {
    let v = h * Vector3::new(p.x as f64, p.y as f64, 1.0);
    if v.z.abs() < 1e-12 {
        return None;
    }
    Some(Point2::new((v.x / v.z) as f32, (v.y / v.z) as f32))
}

/// Gradient statistics of a template (see [`template`]).
#[derive(Clone, Copy)]
struct Template {
    sxx: f32,
    sxy: f32,
    syy: f32,
    gsx: f32,
    gsy: f32,
    tmean: f32,
    /// `sum t gx` and `sum t gy`: the template's part of the residual
    /// sums, constant while iterating.
    tgx: f32,
    tgy: f32,
}

impl Template {
    /// Smallest eigenvalue of the gradient matrix per window pixel.
    fn min_eigen(&self, npix: f32) -> f32 {
        let (a, b, c) = (self.sxx, self.sxy, self.syy);
        0.5 * (a + c - ((a - c) * (a - c) + 4.0 * b * b).sqrt()) / npix
    }
}

/// Template gradients and sums from the sampled apron patch in `s.patch`
/// (portable path): see [`template`].
#[inline(always)]
fn template_core(s: &mut Scratch, ait: Option<&[f32; 4]>) -> [f32; 8] {
    let (n, st) = (s.n, s.stride);
    let m = s.pstride;
    let nn = n * st;
    for r in 0..n {
        let pm = &s.patch[r * m..(r + 1) * m];
        let p0 = &s.patch[(r + 1) * m..(r + 2) * m];
        let pp = &s.patch[(r + 2) * m..(r + 3) * m];
        let tr = &mut s.t[r * st..(r + 1) * st];
        let gxr = &mut s.gx[r * st..(r + 1) * st];
        let gyr = &mut s.gy[r * st..(r + 1) * st];
        // Equal-length shifted slices: bounds-check free, vectorisable.
        let (pm0, pm1, pm2) = (&pm[..st], &pm[1..st + 1], &pm[2..st + 2]);
        let (p00, p01, p02) = (&p0[..st], &p0[1..st + 1], &p0[2..st + 2]);
        let (pp0, pp1, pp2) = (&pp[..st], &pp[1..st + 1], &pp[2..st + 2]);
        tr.copy_from_slice(p01);
        for c in 0..st {
            // Scharr: [3 10 3]/32 smoothing times a central difference.
            gxr[c] = (3.0 * (pm2[c] - pm0[c]) + 10.0 * (p02[c] - p00[c]) + 3.0 * (pp2[c] - pp0[c]))
                * (1.0 / 32.0);
            gyr[c] = (3.0 * (pp0[c] - pm0[c]) + 10.0 * (pp1[c] - pm1[c]) + 3.0 * (pp2[c] - pm2[c]))
                * (1.0 / 32.0);
        }
        // Padding columns: no contribution to any sum.
        tr[n..].fill(0.0);
        gxr[n..].fill(0.0);
        gyr[n..].fill(0.0);
    }
    if let Some(a) = ait {
        // Gradient of the warped image j: A^-T grad(I).
        for (gx, gy) in s.gx[..nn].iter_mut().zip(&mut s.gy[..nn]) {
            let (u, v) = (*gx, *gy);
            *gx = a[0] * u + a[1] * v;
            *gy = a[2] * u + a[3] * v;
        }
    }
    const L: usize = 8;
    let mm = nn / L * L;
    let mut acc = [[0.0f32; L]; 8];
    for ((tc, xc), yc) in s.t[..mm]
        .chunks_exact(L)
        .zip(s.gx[..mm].chunks_exact(L))
        .zip(s.gy[..mm].chunks_exact(L))
    {
        for l in 0..L {
            let (gx, gy) = (xc[l], yc[l]);
            acc[0][l] += gx * gx;
            acc[1][l] += gx * gy;
            acc[2][l] += gy * gy;
            acc[3][l] += gx;
            acc[4][l] += gy;
            acc[5][l] += tc[l];
            acc[6][l] += tc[l] * gx;
            acc[7][l] += tc[l] * gy;
        }
    }
    let mut sums = acc.map(|a| a.iter().sum::<f32>());
    for k in mm..nn {
        let (gx, gy) = (s.gx[k], s.gy[k]);
        sums[0] += gx * gx;
        sums[1] += gx * gy;
        sums[2] += gy * gy;
        sums[3] += gx;
        sums[4] += gy;
        sums[5] += s.t[k];
        sums[6] += s.t[k] * gx;
        sums[7] += s.t[k] * gy;
    }
    sums
}

/// Samples the template of image i around (x, y) (padded-level coordinates)
/// into `s.t`, its Scharr gradients mapped by `A^-T` into `s.gx`, `s.gy`, and
/// returns their statistics (centred if `bias`).
///
/// Two passes so that both vectorise: the element-wise gradient pass (no
/// loop-carried dependency), then the sums with independent lane
/// accumulators (a single scalar accumulator would serialise on the adder's
/// latency, since the compiler may not reorder float additions).
#[inline(always)]
fn template<const SIMD: bool>(
    img: &GrayView,
    x: f32,
    y: f32,
    warp: Option<&[f32; 4]>,
    bias: bool,
    s: &mut Scratch,
) -> Template {
    let (n, st) = (s.n, s.stride);
    let m = s.pstride;
    let half = (n / 2) as f32;
    let (x0, y0) = (x - half - 1.0, y - half - 1.0);
    let sampled = match warp {
        // The template seen through the prior's local shape: offsets of the
        // window in image j map to `A^-1` offsets in image i. Sampled once
        // per level, so the iterations keep the fast translational path.
        Some(w) => {
            sample_affine(img, (x, y), w, n + 2, m, &mut s.patch);
            true
        }
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `SIMD` is only set by `track_all_avx2`, which runs on CPUs
        // with AVX2 and FMA.
        None if SIMD => unsafe { sample_patch_avx2(img, x0, y0, n + 2, m, &mut s.patch) },
        None => false,
    };
    if !sampled {
        sample_translated(img, x0, y0, n + 2, st + 2, m, &mut s.patch);
    }
    #[cfg(target_arch = "x86_64")]
    let simd_sums = if SIMD {
        // SAFETY: `SIMD` is only set by `track_all_avx2`, which runs on CPUs
        // with AVX2 and FMA.
        Some(unsafe { template_core_avx2(s, None) })
    } else {
        None
    };
    #[cfg(not(target_arch = "x86_64"))]
    let simd_sums: Option<[f32; 8]> = None;
    let sums = match simd_sums {
        Some(v) => v,
        None => template_core(s, None),
    };
    let [mut sxx, mut sxy, mut syy, gsx, gsy, tsum, tgx, tgy] = sums;
    let npix = (n * n) as f32;
    if bias {
        // Gauss-Newton for (translation, bias): the bias is eliminated by
        // centring, which replaces the gradients' scatter by their covariance.
        sxx -= gsx * gsx / npix;
        sxy -= gsx * gsy / npix;
        syy -= gsy * gsy / npix;
    }
    Template {
        sxx,
        sxy,
        syy,
        gsx,
        gsy,
        tmean: tsum / npix,
        tgx,
        tgy,
    }
}

/// Tracks one feature at `p` in `prev` to `next`, starting from `guess`
/// (level-0 pixels). `shape` is the local affine map of the prior.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn track_feature<const SIMD: bool>(
    prev: &Pyramid,
    next: &Pyramid,
    levels: usize,
    p: Point2<f32>,
    guess: Point2<f32>,
    shape: Option<Matrix2<f64>>,
    params: &KltParams,
    s: &mut Scratch,
) -> (Point2<f32>, TrackStatus) {
    let n = s.n;
    let half = (n / 2) as f32;
    let npix = (n * n) as f32;
    let bo = BORDER as f32;
    // The prior's local shape `A` (window offsets in image i to image j),
    // inverted: the template is sampled through `A^-1` (see [`template`]).
    let ainv = shape.and_then(|a| a.try_inverse()).map(|m| {
        [
            m[(0, 0)] as f32,
            m[(0, 1)] as f32,
            m[(1, 0)] as f32,
            m[(1, 1)] as f32,
        ]
    });
    // Texture test first, on the full-resolution template: an untextured
    // window is rejected before any tracking work.
    let t0 = template::<SIMD>(
        &prev.padded_level(0),
        p.x + bo,
        p.y + bo,
        ainv.as_ref(),
        params.bias_compensation,
        s,
    );
    if t0.min_eigen(npix) < params.min_eigen {
        return (guess, TrackStatus::Untextured);
    }
    if levels > 1 {
        // Keep the level-0 template for the last level.
        s.swap_level0();
    }
    let top = levels - 1;
    let sc = 1.0 / (1u32 << top) as f32;
    let mut d = (guess.x * sc, guess.y * sc);
    for level in (0..levels).rev() {
        let sc = 1.0 / (1u32 << level) as f32;
        // Padded levels: coordinates shift by BORDER, windows near the image
        // edge read replicated pixels on the fast path.
        let img_j = next.padded_level(level);
        let (wl, hl) = next.level_size(level);
        let (wl, hl) = (wl as f32, hl as f32);
        let affine_here = level < params.affine_levels.max(1);
        let t = if level == 0 {
            t0
        } else {
            template::<SIMD>(
                &prev.padded_level(level),
                p.x * sc + bo,
                p.y * sc + bo,
                if affine_here { ainv.as_ref() } else { None },
                params.bias_compensation,
                s,
            )
        };
        if level == 0 && levels > 1 {
            // The scratch buffers hold a coarser template: restore level 0.
            s.swap_level0();
        }
        let det = t.sxx * t.syy - t.sxy * t.sxy;
        if det.abs() < 1e-6 * (t.sxx + t.syy) * (t.sxx + t.syy) + f32::MIN_POSITIVE {
            if level > 0 {
                d = (d.0 * 2.0, d.1 * 2.0);
            }
            continue;
        }
        let idet = 1.0 / det;
        let mut prev_delta = (0.0f32, 0.0f32);
        // Coarse levels only seed the finer ones, which refine anyway: the
        // tolerance doubles per level, up to 0.2 pixels of the level.
        let eps_l = (params.epsilon * (1u32 << level) as f32).min(0.2f32.max(params.epsilon));
        let eps2 = eps_l * eps_l;
        for it in 0..params.max_iterations {
            if d.0 < -half || d.1 < -half || d.0 > wl - 1.0 + half || d.1 > hl - 1.0 + half {
                return (Point2::new(d.0 / sc, d.1 / sc), TrackStatus::OutOfBounds);
            }
            // Reuse the apron buffer for the current patch of image j.
            let st = s.stride;
            #[cfg(target_arch = "x86_64")]
            let fused = if SIMD {
                // SAFETY: `SIMD` is only set by `track_all_avx2`, which runs
                // on CPUs with AVX2 and FMA.
                unsafe {
                    sample_residual_avx2(
                        &img_j,
                        d.0 - half + bo,
                        d.1 - half + bo,
                        n,
                        st,
                        (t.tgx, t.tgy),
                        &s.gx,
                        &s.gy,
                        &s.mask,
                        params.bias_compensation,
                    )
                }
            } else {
                None
            };
            #[cfg(not(target_arch = "x86_64"))]
            let fused: Option<(f32, f32, f32)> = None;
            let (mut bx, mut by, jsum) = match fused {
                Some(r) => r,
                None => {
                    let jp = &mut s.patch[..n * st];
                    sample_translated(&img_j, d.0 - half + bo, d.1 - half + bo, n, st, st, jp);
                    residual_sums(jp, &s.t, &s.gx, &s.gy, &s.mask)
                }
            };
            if params.bias_compensation {
                // Residual with both patch means removed: sum (e - mean e) g.
                let off = jsum / npix - t.tmean;
                bx -= off * t.gsx;
                by -= off * t.gsy;
            }
            let dx = -(t.syy * bx - t.sxy * by) * idet;
            let dy = -(t.sxx * by - t.sxy * bx) * idet;
            // Oscillation between two positions: settle in the middle.
            if it > 0 && (dx + prev_delta.0).abs() < 0.01 && (dy + prev_delta.1).abs() < 0.01 {
                d = (d.0 + 0.5 * dx, d.1 + 0.5 * dy);
                break;
            }
            d = (d.0 + dx, d.1 + dy);
            prev_delta = (dx, dy);
            if dx * dx + dy * dy < eps2 {
                break;
            }
        }
        if level > 0 {
            d = (d.0 * 2.0, d.1 * 2.0);
        }
    }
    let (w0, h0) = next.size();
    if d.0 < 0.0 || d.1 < 0.0 || d.0 > (w0 - 1) as f32 || d.1 > (h0 - 1) as f32 {
        return (Point2::new(d.0, d.1), TrackStatus::OutOfBounds);
    }
    (Point2::new(d.0, d.1), TrackStatus::Tracked)
}

/// Tracks `pts` from `prev` to `next` one way. `guesses` (level-0 pixels in
/// `next`) override the starting points; otherwise they are `prior * p` with a
/// prior and `p` without one.
pub fn track_one_way(
    prev: &Pyramid,
    next: &Pyramid,
    pts: &[Point2<f32>],
    guesses: Option<&[Point2<f32>]>,
    prior: Option<&Matrix3<f64>>,
    params: &KltParams,
) -> Vec<(Point2<f32>, TrackStatus)> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features `track_all_avx2` is compiled for.
        return unsafe { track_all_avx2(prev, next, pts, guesses, prior, params) };
    }
    track_all::<false>(prev, next, pts, guesses, prior, params)
}

/// [`track_all`] compiled for AVX2 + FMA, with `SIMD` set: the iteration's
/// sampling and residual sums run fused in [`sample_residual_avx2`], the
/// template in [`template_core_avx2`] (explicit intrinsics: the
/// auto-vectorised lane-array loops spilled to the stack), and the remaining
/// window loops are inlined here and vectorised 8 floats wide.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn track_all_avx2(
    prev: &Pyramid,
    next: &Pyramid,
    pts: &[Point2<f32>],
    guesses: Option<&[Point2<f32>]>,
    prior: Option<&Matrix3<f64>>,
    params: &KltParams,
) -> Vec<(Point2<f32>, TrackStatus)> {
    track_all::<true>(prev, next, pts, guesses, prior, params)
}

#[inline(always)]
fn track_all<const SIMD: bool>(
    prev: &Pyramid,
    next: &Pyramid,
    pts: &[Point2<f32>],
    guesses: Option<&[Point2<f32>]>,
    prior: Option<&Matrix3<f64>>,
    params: &KltParams,
) -> Vec<(Point2<f32>, TrackStatus)> {
    let n = params.window.max(3) | 1;
    let levels = params
        .levels
        .clamp(1, prev.num_levels().min(next.num_levels()));
    let mut s = Scratch::new(n);
    // A plain loop, not an iterator closure: a closure is a function of its
    // own that does not inherit `track_all_avx2`'s target features, and the
    // window loops inlined into it would be compiled for SSE2 only.
    let mut out = Vec::with_capacity(pts.len());
    for (i, &p) in pts.iter().enumerate() {
        let shape = match prior {
            Some(h) => homography_jacobian(h, p),
            None => None,
        };
        let guess = match guesses.and_then(|g| g.get(i)) {
            Some(&g) => g,
            None => match prior {
                Some(h) => apply_h(h, p).unwrap_or(p),
                None => p,
            },
        };
        if !guess.x.is_finite() || !guess.y.is_finite() {
            out.push((guess, TrackStatus::OutOfBounds));
            continue;
        }
        out.push(track_feature::<SIMD>(
            prev, next, levels, p, guess, shape, params, &mut s,
        ));
    }
    out
}

/// Tracks `pts` from `prev` (image i) to `next` (image j), then back, and
/// keeps as `Tracked` the features whose round trip closes within
/// `params.fb_threshold`. `prior` is a floor homography from image i pixels to
/// image j pixels (see the module doc); the backward pass uses its inverse.
pub fn track(
    prev: &Pyramid,
    next: &Pyramid,
    pts: &[Point2<f32>],
    prior: Option<&Matrix3<f64>>,
    params: &KltParams,
) -> Vec<Track> {
    let fwd = track_one_way(prev, next, pts, None, prior, params);
    let ok_idx: Vec<usize> = (0..pts.len())
        .filter(|&i| fwd[i].1 == TrackStatus::Tracked)
        .collect();
    let back_from: Vec<Point2<f32>> = ok_idx.iter().map(|&i| fwd[i].0).collect();
    let inv = prior.and_then(|h| h.try_inverse());
    let back = track_one_way(next, prev, &back_from, None, inv.as_ref(), params);
    let mut out: Vec<Track> = pts
        .iter()
        .zip(&fwd)
        .map(|(&p, &(q, st))| Track {
            p_i: p,
            p_j: q,
            status: st,
            fb_error: f32::INFINITY,
        })
        .collect();
    for (k, &i) in ok_idx.iter().enumerate() {
        let (pb, st) = back[k];
        let t = &mut out[i];
        if st == TrackStatus::Tracked {
            t.fb_error = (pb - t.p_i).norm();
            if t.fb_error > params.fb_threshold {
                t.status = TrackStatus::ForwardBackward;
            }
        } else {
            t.status = TrackStatus::ForwardBackward;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::image::GrayImage;

    #[test]
    fn jacobian_of_affine_homography() {
        let h = Matrix3::new(1.1, 0.2, 5.0, -0.1, 0.9, 3.0, 0.0, 0.0, 1.0);
        let j = homography_jacobian(&h, Point2::new(10.0, 20.0)).expect("finite");
        assert!((j - Matrix2::new(1.1, 0.2, -0.1, 0.9)).norm() < 1e-12);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_path_matches_portable_path() {
        if !(std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma"))
        {
            println!("skipped: no AVX2/FMA on this CPU");
            return;
        }
        // Smooth random texture, and the same shifted by (3.3, -2.1) px.
        let tex = |x: f32, y: f32| {
            128.0
                + 50.0 * (0.21 * x + 0.05 * y).sin()
                + 40.0 * (0.17 * y - 0.03 * x).cos()
                + 20.0 * (0.37 * x * 0.9 + 0.29 * y).sin()
        };
        let a = GrayImage::from_fn(240, 180, |x, y| tex(x as f32, y as f32) as u8);
        let b = GrayImage::from_fn(240, 180, |x, y| tex(x as f32 - 3.3, y as f32 + 2.1) as u8);
        let (pa, pb) = (Pyramid::build(&a.view(), 3), Pyramid::build(&b.view(), 3));
        let pts: Vec<Point2<f32>> = (0..60)
            .map(|i| Point2::new(15.0 + (i % 10) as f32 * 21.0, 12.0 + (i / 10) as f32 * 27.0))
            .collect();
        let params = KltParams {
            levels: 3,
            bias_compensation: true,
            ..KltParams::default()
        };
        let h = Matrix3::new(1.02, 0.01, 3.0, -0.01, 0.99, -2.0, 0.0, 0.0, 1.0);
        for prior in [None, Some(&h)] {
            let portable = track_all::<false>(&pa, &pb, &pts, None, prior, &params);
            // SAFETY: AVX2 and FMA were detected above.
            let simd = unsafe { track_all_avx2(&pa, &pb, &pts, None, prior, &params) };
            let mut tracked = 0;
            for ((p, sp), (q, sq)) in portable.iter().zip(&simd) {
                assert_eq!(sp, sq);
                assert!((p - q).norm() < 1e-2, "{p:?} vs {q:?}");
                tracked += usize::from(*sp == TrackStatus::Tracked);
            }
            assert!(tracked > 40, "tracked {tracked}");
        }
    }

    #[test]
    fn translated_sampling_matches_clamped_path() {
        let img = GrayImage::from_fn(40, 30, |x, y| ((x * 7 + y * 13) % 251) as u8);
        let v = img.view();
        let mut a = vec![0.0; 25];
        let mut b = vec![0.0; 25];
        sample_translated(&v, 10.3, 7.6, 5, 5, 5, &mut a);
        sample_affine(&v, (12.3, 9.6), &[1.0, 0.0, 0.0, 1.0], 5, 5, &mut b);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-3);
        }
    }
}
