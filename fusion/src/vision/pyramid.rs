//! Gaussian image pyramid: each level is the previous one blurred by the
//! 5-tap binomial kernel [1 4 6 4 1]/16 (separable) and decimated by 2, so
//! that pixel (x, y) of level L sits at (2^L x, 2^L y) of level 0.

use super::image::{GrayImage, GrayView};

/// Replicated border kept around every level, pixels: tracking windows up to
/// 41x41 near the image edge read from it without per-pixel clamping.
pub const BORDER: usize = 24;

/// A grayscale pyramid; level 0 is a copy of the input image. Each level is
/// stored with a replicated border of [`BORDER`] pixels.
#[derive(Debug, Clone)]
pub struct Pyramid {
    padded: Vec<GrayImage>,
    sizes: Vec<(usize, usize)>,
}

/// Copies `src` into an image `BORDER` pixels larger on each side, replicating edges.
fn pad(src: &GrayView) -> GrayImage {
    let (w, h) = (src.width(), src.height());
    let mut out = GrayImage::new(w + 2 * BORDER, h + 2 * BORDER);
    for y in 0..h {
        interior_row_mut(&mut out, w, y).copy_from_slice(src.row(y));
    }
    fill_border(&mut out, w, h);
    out
}

/// Row `y` of the interior (`w` pixels) of a padded image.
#[inline]
fn interior_row_mut(p: &mut GrayImage, w: usize, y: usize) -> &mut [u8] {
    let pw = p.width();
    let s = (y + BORDER) * pw + BORDER;
    &mut p.as_mut_slice()[s..s + w]
}

/// Replicates the interior's edge pixels (w x h) into the border.
fn fill_border(p: &mut GrayImage, w: usize, h: usize) {
    let pw = p.width();
    let buf = p.as_mut_slice();
    for y in BORDER..BORDER + h {
        let o = &mut buf[y * pw..(y + 1) * pw];
        let (l, r) = (o[BORDER], o[BORDER + w - 1]);
        o[..BORDER].fill(l);
        o[BORDER + w..].fill(r);
    }
    let (top, rest) = buf.split_at_mut(BORDER * pw);
    let first = &rest[..pw];
    for row in top.chunks_exact_mut(pw) {
        row.copy_from_slice(first);
    }
    let last_start = (BORDER + h - 1) * pw;
    let (body, bottom) = buf.split_at_mut((BORDER + h) * pw);
    let last = &body[last_start..last_start + pw];
    for row in bottom.chunks_exact_mut(pw) {
        row.copy_from_slice(last);
    }
}

impl Pyramid {
    /// Builds `levels` levels (at least 1). Levels stop early when an image
    /// would become smaller than 8 pixels on a side.
    pub fn build(img: &GrayView, levels: usize) -> Self {
        let mut padded = Vec::with_capacity(levels.max(1));
        let mut sizes = Vec::with_capacity(levels.max(1));
        padded.push(pad(img));
        sizes.push((img.width(), img.height()));
        let mut scratch = DownScratch::default();
        while padded.len() < levels.max(1) {
            let &(w, h) = sizes.last().expect("at least one level");
            let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
            if dw < 8 || dh < 8 {
                break;
            }
            let prev = Self::interior(padded.last().expect("at least one level"), w, h);
            // Decimated straight into the next level's padded buffer.
            let mut next = GrayImage::new(dw + 2 * BORDER, dh + 2 * BORDER);
            let npw = next.width();
            pyr_down_into(
                &prev,
                &mut next.as_mut_slice()[BORDER * npw + BORDER..],
                npw,
                &mut scratch,
            );
            fill_border(&mut next, dw, dh);
            sizes.push((dw, dh));
            padded.push(next);
        }
        Self { padded, sizes }
    }
    fn interior(p: &GrayImage, w: usize, h: usize) -> GrayView<'_> {
        let pw = p.width();
        GrayView::new(&p.as_slice()[BORDER * pw + BORDER..], w, h, pw)
            .expect("padded level holds its interior")
    }

    /// Number of levels.
    #[inline]
    pub fn num_levels(&self) -> usize {
        self.padded.len()
    }

    /// Level `l` (0 = full resolution). Panics if `l >= num_levels()`.
    #[inline]
    pub fn level(&self, l: usize) -> GrayView<'_> {
        let (w, h) = self.sizes[l];
        Self::interior(&self.padded[l], w, h)
    }

    /// Level `l` including its replicated border: interior pixel (x, y) is at
    /// (x + BORDER, y + BORDER).
    #[inline]
    pub fn padded_level(&self, l: usize) -> GrayView<'_> {
        self.padded[l].view()
    }

    /// Width and height of level `l`.
    #[inline]
    pub fn level_size(&self, l: usize) -> (usize, usize) {
        self.sizes[l]
    }

    /// Width and height of level 0.
    pub fn size(&self) -> (usize, usize) {
        self.sizes[0]
    }
}

/// Blur with [1 4 6 4 1]/16 in x and y and keep every second pixel
/// (output (w+1)/2 x (h+1)/2; borders reflect without repeating the edge pixel).
pub fn pyr_down(src: &GrayView) -> GrayImage {
    let (dw, dh) = (src.width().div_ceil(2), src.height().div_ceil(2));
    let mut dst = GrayImage::new(dw, dh);
    pyr_down_into(src, dst.as_mut_slice(), dw, &mut DownScratch::default());
    dst
}

/// Row buffers of [`pyr_down_into`], reused across levels.
#[derive(Default)]
struct DownScratch {
    v: Vec<u16>,
    even: Vec<u16>,
    odd: Vec<u16>,
}

/// Reflection of index `i` into `0..n` without repeating the edge (101).
#[inline]
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let r = if i < 0 {
        -i
    } else if i >= n {
        2 * n - 2 - i
    } else {
        i
    };
    r.clamp(0, n - 1) as usize
}

/// [`pyr_down`] into `dst` (rows `dst_stride` apart, (w+1)/2 pixels each).
///
/// Vertical pass first, on the source rows of the kept output rows only,
/// which is element-wise over a row and vectorises; its row, with the
/// reflected edge columns, is split into even and odd columns, so that the
/// horizontal pass is element-wise over contiguous slices too. Integer
/// arithmetic: the result is the same as filtering rows first.
fn pyr_down_into(src: &GrayView, dst: &mut [u8], dst_stride: usize, s: &mut DownScratch) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has the feature the function is compiled for.
        unsafe { pyr_down_avx2(src, dst, dst_stride, s) };
        return;
    }
    pyr_down_impl(src, dst, dst_stride, s);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn pyr_down_avx2(src: &GrayView, dst: &mut [u8], dst_stride: usize, s: &mut DownScratch) {
    pyr_down_impl(src, dst, dst_stride, s);
}

#[inline(always)]
fn pyr_down_impl(src: &GrayView, dst: &mut [u8], dst_stride: usize, s: &mut DownScratch) {
    let (w, h) = (src.width(), src.height());
    let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
    s.v.clear();
    s.v.resize(w, 0);
    // Column k of the reflected row (k = c + 2 for source column c) goes to
    // even[k / 2] or odd[k / 2]: output x needs k = 2x .. 2x + 4.
    s.even.clear();
    s.even.resize(dw + 2, 0);
    s.odd.clear();
    s.odd.resize(dw + 2, 0);
    for y in 0..dh {
        let c = 2 * y as isize;
        let (r0, r1, r2, r3, r4) = (
            src.row(reflect(c - 2, h)),
            src.row(reflect(c - 1, h)),
            src.row(reflect(c, h)),
            src.row(reflect(c + 1, h)),
            src.row(reflect(c + 2, h)),
        );
        // 16 * 255 fits u16.
        let v = &mut s.v[..w];
        for (((((v, &a), &b), &c), &d), &e) in v.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3).zip(r4)
        {
            *v = a as u16 + 4 * b as u16 + 6 * c as u16 + 4 * d as u16 + e as u16;
        }
        let v = &s.v[..w];
        // The reflected row is vp[k] = v[reflect(k - 2)], k = 0 .. 2 dw + 4;
        // even[i] = vp[2i], odd[i] = vp[2i + 1].
        let vp = |k: usize| v[reflect(k as isize - 2, w)];
        s.even[0] = vp(0);
        s.odd[0] = vp(1);
        // Interior: even[j + 1] = v[2j], odd[j + 1] = v[2j + 1].
        let pairs = w / 2;
        for ((e, o), pr) in s.even[1..=pairs]
            .iter_mut()
            .zip(&mut s.odd[1..=pairs])
            .zip(v.chunks_exact(2))
        {
            *e = pr[0];
            *o = pr[1];
        }
        for k in 2 + 2 * pairs..2 * dw + 4 {
            if k % 2 == 0 {
                s.even[k / 2] = vp(k);
            } else {
                s.odd[k / 2] = vp(k);
            }
        }
        let o = &mut dst[y * dst_stride..y * dst_stride + dw];
        let (e0, o0, e1, o1, e2) = (
            &s.even[..dw],
            &s.odd[..dw],
            &s.even[1..dw + 1],
            &s.odd[1..dw + 1],
            &s.even[2..dw + 2],
        );
        for x in 0..dw {
            // At most 256 * 255 + 128: fits u16.
            let t = e0[x] + 4 * o0[x] + 6 * e1[x] + 4 * o1[x] + e2[x] + 128;
            o[x] = (t >> 8) as u8;
        }
    }
}

/// Sobel gradients (3x3, unnormalised: 8x the intensity slope) with border
/// replication, as i16 images of the view's size: whole-image gradients for
/// callers that need them (the corner detector computes the same values row
/// by row, streamed).
pub fn sobel(img: &GrayView) -> (Vec<i16>, Vec<i16>) {
    let (w, h) = (img.width(), img.height());
    let mut gx = vec![0i16; w * h];
    let mut gy = vec![0i16; w * h];
    if w < 3 || h < 3 {
        return (gx, gy);
    }
    for y in 0..h {
        let rm = img.row(y.saturating_sub(1));
        let r0 = img.row(y);
        let rp = img.row((y + 1).min(h - 1));
        let ox = &mut gx[y * w..(y + 1) * w];
        let oy = &mut gy[y * w..(y + 1) * w];
        for x in 1..w - 1 {
            let a = |r: &[u8], i: usize| r[i] as i16;
            ox[x] = (a(rm, x + 1) - a(rm, x - 1))
                + 2 * (a(r0, x + 1) - a(r0, x - 1))
                + (a(rp, x + 1) - a(rp, x - 1));
            oy[x] = (a(rp, x - 1) - a(rm, x - 1))
                + 2 * (a(rp, x) - a(rm, x))
                + (a(rp, x + 1) - a(rm, x + 1));
        }
        ox[0] = ox[1];
        oy[0] = oy[1];
        ox[w - 1] = ox[w - 2];
        oy[w - 1] = oy[w - 2];
    }
    (gx, gy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_image_stays_constant() {
        let img = GrayImage::from_fn(67, 33, |_, _| 77);
        let p = Pyramid::build(&img.view(), 5);
        // 67x33 -> 34x17 -> 17x9; a fourth level would be 9x5 (too small).
        assert_eq!(p.num_levels(), 3);
        assert_eq!(p.size(), (67, 33));
        assert_eq!((p.level(1).width(), p.level(1).height()), (34, 17));
        assert_eq!((p.level(2).width(), p.level(2).height()), (17, 9));
        for l in 0..3 {
            let v = p.level(l);
            assert!((0..v.height()).all(|y| v.row(y).iter().all(|&x| x == 77)));
        }
        let pl = p.padded_level(1);
        assert_eq!(pl.width(), 34 + 2 * BORDER);
    }

    #[test]
    fn ramp_is_preserved_at_half_scale() {
        // A linear ramp is reproduced exactly by a symmetric kernel away from borders.
        let img = GrayImage::from_fn(64, 32, |x, _| (2 * x) as u8);
        let d = pyr_down(&img.view());
        for x in 2..29 {
            assert_eq!(d.get(x, 8) as usize, 4 * x);
        }
    }

    /// The separable, reflected [1 4 6 4 1] / 16 filter written directly.
    fn pyr_down_reference(src: &GrayImage) -> GrayImage {
        let (w, h) = (src.width(), src.height());
        let k = [1u32, 4, 6, 4, 1];
        GrayImage::from_fn(w.div_ceil(2), h.div_ceil(2), |x, y| {
            let mut s = 0u32;
            for (j, kj) in k.iter().enumerate() {
                for (i, ki) in k.iter().enumerate() {
                    let xx = reflect(2 * x as isize + i as isize - 2, w);
                    let yy = reflect(2 * y as isize + j as isize - 2, h);
                    s += kj * ki * src.get(xx, yy) as u32;
                }
            }
            ((s + 128) >> 8) as u8
        })
    }

    #[test]
    fn pyr_down_matches_the_direct_filter() {
        let mut s = 7u32;
        for (w, h) in [(1, 1), (2, 3), (5, 4), (16, 9), (37, 21), (64, 33)] {
            let img = GrayImage::from_fn(w, h, |_, _| {
                s = s.wrapping_mul(1664525).wrapping_add(1013904223);
                (s >> 24) as u8
            });
            assert_eq!(pyr_down(&img.view()), pyr_down_reference(&img), "{w}x{h}");
        }
    }

    #[test]
    fn sobel_of_ramp() {
        let img = GrayImage::from_fn(16, 16, |x, y| (3 * x + y) as u8);
        let (gx, gy) = sobel(&img.view());
        assert_eq!(gx[5 * 16 + 5], 24);
        assert_eq!(gy[5 * 16 + 5], 8);
    }
}
