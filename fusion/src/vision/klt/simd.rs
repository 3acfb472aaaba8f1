//! The AVX2 + FMA kernels of the tracker: the fused sampling and residual
//! sums of an iteration, the patch sampling and the template's gradients and
//! sums. Each is the vectorised form of a portable function in the parent
//! module ([`super::residual_sums`], [`super::template_core`]) and is only
//! called where the CPU has the features (`track_all_avx2`); each `unsafe`
//! block says why its loads stay in bounds.

use super::{Scratch, LANES};
use crate::vision::image::GrayView;

/// Most vectors per window row the AVX2 kernels keep in registers (window
/// rows up to 64 pixels); wider windows take the portable path.
#[cfg(target_arch = "x86_64")]
pub(super) const MAX_CHUNKS: usize = 8;

/// Bilinear sampling of the `n` x `stride` patch of `img` whose top-left
/// sample is at (x0, y0), fused with [`residual_sums`](super::residual_sums): one pass, 8 pixels a
/// step, no patch buffer. `None` when the patch is not entirely inside `img`
/// (the caller then takes the clamped path) or rows are wider than
/// [`MAX_CHUNKS`] vectors.
///
/// Bilinear interpolation is done as a horizontal lerp per source row and a
/// vertical lerp between consecutive rows; each source row's horizontal
/// lerp serves two window rows, so it is converted and interpolated once.
/// `sum (j - t) g` is computed as `sum j g - sum t g` with the template's
/// part `tg` precomputed, which saves reading the template per iteration.
/// The patch sum (for bias compensation) is only accumulated when `bias`.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn sample_residual_avx2(
    img: &GrayView,
    x0: f32,
    y0: f32,
    n: usize,
    stride: usize,
    tg: (f32, f32),
    gx: &[f32],
    gy: &[f32],
    mask: &[f32],
    bias: bool,
) -> Option<(f32, f32, f32)> {
    use std::arch::x86_64::*;
    let fx = x0.floor();
    let fy = y0.floor();
    let (ax, ay) = (x0 - fx, y0 - fy);
    let (ix, iy) = (fx as isize, fy as isize);
    let (w, h) = (img.width() as isize, img.height() as isize);
    let chunks = stride / LANES;
    if !(ix >= 0 && iy >= 0 && ix + stride as isize + 1 < w && iy + n as isize + 1 < h)
        || chunks > MAX_CHUNKS
    {
        return None;
    }
    debug_assert!(stride.is_multiple_of(LANES));
    let len = n * stride;
    assert!(gx.len() >= len && gy.len() >= len && mask.len() >= len);
    let (ix, iy) = (ix as usize, iy as usize);
    let axv = _mm256_set1_ps(ax);
    let ayv = _mm256_set1_ps(ay);
    let (mut sx, mut sy, mut sj) = (
        _mm256_setzero_ps(),
        _mm256_setzero_ps(),
        _mm256_setzero_ps(),
    );
    // SAFETY (all unaligned loads below): rows `iy ..= iy + n` exist
    // (iy + n + 1 < h) and hold at least `ix + stride + 1` bytes (checked
    // above), so each 8-byte load at `ix + k` and `ix + k + 1` with
    // k + 8 <= stride is in bounds; the float loads read
    // `r * stride + k .. + 8 <= len`, asserted above; `hp` has
    // `chunks <= MAX_CHUNKS` entries in use.
    unsafe {
        let ld = |p: *const u8| {
            _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_loadl_epi64(p as *const __m128i)))
        };
        // Horizontal lerp of 8 pixels of a source row.
        let hl = |p: *const u8| {
            let a = ld(p);
            _mm256_fmadd_ps(axv, _mm256_sub_ps(ld(p.add(1)), a), a)
        };
        let mut hp = [_mm256_setzero_ps(); MAX_CHUNKS];
        let r0 = img.row(iy)[ix..].as_ptr();
        for (c, v) in hp.iter_mut().enumerate().take(chunks) {
            *v = hl(r0.add(c * LANES));
        }
        for r in 0..n {
            let r1 = img.row(iy + r + 1)[ix..].as_ptr();
            for (c, v) in hp.iter_mut().enumerate().take(chunks) {
                let k = c * LANES;
                let hn = hl(r1.add(k));
                let j = _mm256_fmadd_ps(ayv, _mm256_sub_ps(hn, *v), *v);
                *v = hn;
                let o = r * stride + k;
                sx = _mm256_fmadd_ps(j, _mm256_loadu_ps(gx.as_ptr().add(o)), sx);
                sy = _mm256_fmadd_ps(j, _mm256_loadu_ps(gy.as_ptr().add(o)), sy);
                if bias {
                    sj = _mm256_fmadd_ps(j, _mm256_loadu_ps(mask.as_ptr().add(o)), sj);
                }
            }
        }
        let hsum = |v: __m256| {
            let mut a = [0.0f32; 8];
            _mm256_storeu_ps(a.as_mut_ptr(), v);
            a.iter().sum::<f32>()
        };
        Some((hsum(sx) - tg.0, hsum(sy) - tg.1, hsum(sj)))
    }
}

/// Bilinear sampling of a `rows` x `cols` patch of `img` (top-left sample at
/// (x0, y0)) into `out`, rows `cols` apart, with the row reuse of
/// [`sample_residual_avx2`]. `false` (nothing written) when the patch is not
/// entirely inside `img`, `cols` is not whole vectors or is wider than
/// [`MAX_CHUNKS`] vectors.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn sample_patch_avx2(
    img: &GrayView,
    x0: f32,
    y0: f32,
    rows: usize,
    cols: usize,
    out: &mut [f32],
) -> bool {
    use std::arch::x86_64::*;
    let fx = x0.floor();
    let fy = y0.floor();
    let (ax, ay) = (x0 - fx, y0 - fy);
    let (ix, iy) = (fx as isize, fy as isize);
    let (w, h) = (img.width() as isize, img.height() as isize);
    let chunks = cols / LANES;
    let inside = ix >= 0 && iy >= 0 && ix + cols as isize + 1 < w && iy + rows as isize + 1 < h;
    if !inside || !cols.is_multiple_of(LANES) || chunks > MAX_CHUNKS {
        return false;
    }
    assert!(out.len() >= rows * cols);
    let (ix, iy) = (ix as usize, iy as usize);
    let axv = _mm256_set1_ps(ax);
    let ayv = _mm256_set1_ps(ay);
    // SAFETY: as in `sample_residual_avx2`: rows `iy ..= iy + rows` hold
    // `ix + cols + 1` bytes (checked above), the stores end at
    // `rows * cols <= out.len()` (asserted).
    unsafe {
        let ld = |p: *const u8| {
            _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_loadl_epi64(p as *const __m128i)))
        };
        let hl = |p: *const u8| {
            let a = ld(p);
            _mm256_fmadd_ps(axv, _mm256_sub_ps(ld(p.add(1)), a), a)
        };
        let mut hp = [_mm256_setzero_ps(); MAX_CHUNKS];
        let r0 = img.row(iy)[ix..].as_ptr();
        for (c, v) in hp.iter_mut().enumerate().take(chunks) {
            *v = hl(r0.add(c * LANES));
        }
        let o = out.as_mut_ptr();
        for r in 0..rows {
            let r1 = img.row(iy + r + 1)[ix..].as_ptr();
            for (c, v) in hp.iter_mut().enumerate().take(chunks) {
                let k = c * LANES;
                let hn = hl(r1.add(k));
                _mm256_storeu_ps(
                    o.add(r * cols + k),
                    _mm256_fmadd_ps(ayv, _mm256_sub_ps(hn, *v), *v),
                );
                *v = hn;
            }
        }
    }
    true
}

/// [`template_core`](super::template_core) with AVX2: gradients, `A^-T` mapping, padding mask and
/// the six sums in one pass, 8 pixels a step.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn template_core_avx2(s: &mut Scratch, ait: Option<&[f32; 4]>) -> [f32; 8] {
    use std::arch::x86_64::*;
    let (n, st) = (s.n, s.stride);
    let m = s.pstride;
    assert!(m >= st + 2 && s.patch.len() >= (n + 2) * m && s.t.len() >= n * st);
    assert!(s.gx.len() >= n * st && s.gy.len() >= n * st && s.mask.len() >= n * st);
    debug_assert!(st.is_multiple_of(LANES));
    let mut acc = [_mm256_setzero_ps(); 8];
    // SAFETY: for r < n and k + 8 <= st, the patch reads at rows r..r+2,
    // columns k..k+10 are below (n + 2) * m (m = st + 2), and the window
    // buffers' offsets r * st + k + 8 <= n * st, all asserted above.
    unsafe {
        let p = s.patch.as_ptr();
        let c3 = _mm256_set1_ps(3.0 / 32.0);
        let c10 = _mm256_set1_ps(10.0 / 32.0);
        let a = ait.map(|a| a.map(|v| _mm256_set1_ps(v)));
        for r in 0..n {
            let (pm, p0, pp) = (p.add(r * m), p.add((r + 1) * m), p.add((r + 2) * m));
            let mut k = 0;
            while k < st {
                let ld = |q: *const f32, o: usize| _mm256_loadu_ps(q.add(k + o));
                let o = r * st + k;
                let mk = _mm256_loadu_ps(s.mask.as_ptr().add(o));
                // Scharr: [3 10 3]/32 smoothing times a central difference.
                let gx = _mm256_fmadd_ps(
                    c3,
                    _mm256_add_ps(
                        _mm256_sub_ps(ld(pm, 2), ld(pm, 0)),
                        _mm256_sub_ps(ld(pp, 2), ld(pp, 0)),
                    ),
                    _mm256_mul_ps(c10, _mm256_sub_ps(ld(p0, 2), ld(p0, 0))),
                );
                let gy = _mm256_fmadd_ps(
                    c3,
                    _mm256_add_ps(
                        _mm256_sub_ps(ld(pp, 0), ld(pm, 0)),
                        _mm256_sub_ps(ld(pp, 2), ld(pm, 2)),
                    ),
                    _mm256_mul_ps(c10, _mm256_sub_ps(ld(pp, 1), ld(pm, 1))),
                );
                let (gx, gy) = match &a {
                    None => (gx, gy),
                    Some(a) => (
                        _mm256_fmadd_ps(a[0], gx, _mm256_mul_ps(a[1], gy)),
                        _mm256_fmadd_ps(a[2], gx, _mm256_mul_ps(a[3], gy)),
                    ),
                };
                let gx = _mm256_mul_ps(gx, mk);
                let gy = _mm256_mul_ps(gy, mk);
                let t = _mm256_mul_ps(ld(p0, 1), mk);
                _mm256_storeu_ps(s.gx.as_mut_ptr().add(o), gx);
                _mm256_storeu_ps(s.gy.as_mut_ptr().add(o), gy);
                _mm256_storeu_ps(s.t.as_mut_ptr().add(o), t);
                acc[0] = _mm256_fmadd_ps(gx, gx, acc[0]);
                acc[1] = _mm256_fmadd_ps(gx, gy, acc[1]);
                acc[2] = _mm256_fmadd_ps(gy, gy, acc[2]);
                acc[3] = _mm256_add_ps(gx, acc[3]);
                acc[4] = _mm256_add_ps(gy, acc[4]);
                acc[5] = _mm256_add_ps(t, acc[5]);
                acc[6] = _mm256_fmadd_ps(t, gx, acc[6]);
                acc[7] = _mm256_fmadd_ps(t, gy, acc[7]);
                k += LANES;
            }
        }
        acc.map(|v| {
            let mut l = [0.0f32; 8];
            _mm256_storeu_ps(l.as_mut_ptr(), v);
            l.iter().sum::<f32>()
        })
    }
}
