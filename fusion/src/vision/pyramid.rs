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
    let pw = w + 2 * BORDER;
    let ph = h + 2 * BORDER;
    let mut out = GrayImage::new(pw, ph);
    let buf = out.as_mut_slice();
    for py in 0..ph {
        let sy = py.saturating_sub(BORDER).min(h - 1);
        let row = src.row(sy);
        let o = &mut buf[py * pw..(py + 1) * pw];
        o[..BORDER].fill(row[0]);
        o[BORDER..BORDER + w].copy_from_slice(row);
        o[BORDER + w..].fill(row[w - 1]);
    }
    out
}

impl Pyramid {
    /// Builds `levels` levels (at least 1). Levels stop early when an image
    /// would become smaller than 8 pixels on a side.
    pub fn build(img: &GrayView, levels: usize) -> Self {
        let mut padded = Vec::with_capacity(levels.max(1));
        let mut sizes = Vec::with_capacity(levels.max(1));
        padded.push(pad(img));
        sizes.push((img.width(), img.height()));
        while padded.len() < levels.max(1) {
            let &(w, h) = sizes.last().expect("at least one level");
            if w.div_ceil(2) < 8 || h.div_ceil(2) < 8 {
                break;
            }
            let prev = Self::interior(padded.last().expect("at least one level"), w, h);
            let next = pyr_down(&prev);
            sizes.push((next.width(), next.height()));
            padded.push(pad(&next.view()));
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
    let (w, h) = (src.width(), src.height());
    let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
    // Horizontal pass, decimated, for every source row: u16 holds 16 * 255.
    let mut hbuf = vec![0u16; dw * h];
    let refl = |i: isize, n: usize| -> usize {
        let n = n as isize;
        let r = if i < 0 {
            -i
        } else if i >= n {
            2 * n - 2 - i
        } else {
            i
        };
        r.clamp(0, n - 1) as usize
    };
    for y in 0..h {
        let row = src.row(y);
        let out = &mut hbuf[y * dw..(y + 1) * dw];
        // Interior: output x with 2x-2 >= 0 and 2x+2 < w.
        let lo = 1usize.min(dw);
        let hi = if w >= 3 { (w - 3) / 2 + 1 } else { 0 }.max(lo).min(dw);
        for (x, o) in out.iter_mut().enumerate().take(lo) {
            let c = 2 * x as isize;
            let v = |d: isize| row[refl(c + d, w)] as u16;
            *o = v(-2) + 4 * v(-1) + 6 * v(0) + 4 * v(1) + v(2);
        }
        for (x, o) in out.iter_mut().enumerate().take(hi).skip(lo) {
            let c = 2 * x;
            let s = &row[c - 2..c + 3];
            *o = s[0] as u16 + 4 * s[1] as u16 + 6 * s[2] as u16 + 4 * s[3] as u16 + s[4] as u16;
        }
        for (x, o) in out.iter_mut().enumerate().skip(hi) {
            let c = 2 * x as isize;
            let v = |d: isize| row[refl(c + d, w)] as u16;
            *o = v(-2) + 4 * v(-1) + 6 * v(0) + 4 * v(1) + v(2);
        }
    }
    let mut dst = GrayImage::new(dw, dh);
    let out = dst.as_mut_slice();
    for y in 0..dh {
        let c = 2 * y as isize;
        let r = |d: isize| {
            let yy = refl(c + d, h);
            &hbuf[yy * dw..(yy + 1) * dw]
        };
        let (r0, r1, r2, r3, r4) = (r(-2), r(-1), r(0), r(1), r(2));
        let o = &mut out[y * dw..(y + 1) * dw];
        for x in 0..dw {
            let s = r0[x] as u32
                + 4 * r1[x] as u32
                + 6 * r2[x] as u32
                + 4 * r3[x] as u32
                + r4[x] as u32;
            o[x] = ((s + 128) >> 8) as u8;
        }
    }
    dst
}

/// Sobel gradients (3x3, unnormalised: 8x the intensity slope) with border
/// replication, as i16 images of the view's size. Used by the corner and
/// line detectors.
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

    #[test]
    fn sobel_of_ramp() {
        let img = GrayImage::from_fn(16, 16, |x, y| (3 * x + y) as u8);
        let (gx, gy) = sobel(&img.view());
        assert_eq!(gx[5 * 16 + 5], 24);
        assert_eq!(gy[5 * 16 + 5], 8);
    }
}
