//! 8-bit gray images: a borrowed view (`GrayView`, any row stride, e.g. a
//! camera frame read in place from shared memory) and an owned image
//! (`GrayImage`, tightly packed) used for pyramid levels.

use thiserror::Error;

/// Why a raw buffer cannot be viewed as an image.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ImageError {
    /// Width or height is zero.
    #[error("image is empty ({width}x{height})")]
    Empty {
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
    },
    /// The row stride is smaller than the width.
    #[error("stride {stride} is smaller than width {width}")]
    Stride {
        /// Row stride, bytes.
        stride: usize,
        /// Width, pixels.
        width: usize,
    },
    /// The buffer is too short for the given geometry.
    #[error("buffer has {len} bytes, {needed} needed")]
    Buffer {
        /// Bytes available.
        len: usize,
        /// Bytes needed.
        needed: usize,
    },
}

fn check(len: usize, width: usize, height: usize, stride: usize) -> Result<(), ImageError> {
    if width == 0 || height == 0 {
        return Err(ImageError::Empty { width, height });
    }
    if stride < width {
        return Err(ImageError::Stride { stride, width });
    }
    let needed = stride * (height - 1) + width;
    if len < needed {
        return Err(ImageError::Buffer { len, needed });
    }
    Ok(())
}

/// A borrowed 8-bit gray image with an arbitrary row stride.
#[derive(Debug, Clone, Copy)]
pub struct GrayView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> GrayView<'a> {
    /// Views `data` as `height` rows of `width` pixels, rows `stride` bytes apart.
    pub fn new(
        data: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        check(data.len(), width, height, stride)?;
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    /// Width, pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row stride, bytes.
    #[inline]
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The underlying buffer (rows `stride` apart).
    #[inline]
    pub fn data(&self) -> &'a [u8] {
        self.data
    }

    /// Row `y` (exactly `width` pixels). Panics if `y >= height`.
    #[inline]
    pub fn row(&self, y: usize) -> &'a [u8] {
        let s = y * self.stride;
        &self.data[s..s + self.width]
    }

    /// Pixel (x, y). Panics out of bounds.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.stride + x]
    }

    /// A tightly packed copy.
    pub fn to_owned_image(&self) -> GrayImage {
        let mut data = Vec::with_capacity(self.width * self.height);
        for y in 0..self.height {
            data.extend_from_slice(self.row(y));
        }
        GrayImage {
            data,
            width: self.width,
            height: self.height,
        }
    }
}

/// An owned, tightly packed (stride = width) 8-bit gray image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GrayImage {
    data: Vec<u8>,
    width: usize,
    height: usize,
}

impl GrayImage {
    /// A black image. Panics if a dimension is zero (a programming error).
    pub fn new(width: usize, height: usize) -> Self {
        assert!(width > 0 && height > 0, "image dimensions must be positive");
        Self {
            data: vec![0; width * height],
            width,
            height,
        }
    }

    /// Takes ownership of a packed buffer of `width * height` bytes.
    pub fn from_vec(data: Vec<u8>, width: usize, height: usize) -> Result<Self, ImageError> {
        check(data.len(), width, height, width)?;
        if data.len() != width * height {
            return Err(ImageError::Buffer {
                len: data.len(),
                needed: width * height,
            });
        }
        Ok(Self {
            data,
            width,
            height,
        })
    }

    /// An image from a function of (x, y).
    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> u8) -> Self {
        let mut img = Self::new(width, height);
        for y in 0..height {
            for x in 0..width {
                img.data[y * width + x] = f(x, y);
            }
        }
        img
    }

    /// Width, pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }

    /// The packed pixels, row-major.
    #[inline]
    pub fn as_slice(&self) -> &[u8] {
        &self.data
    }

    /// The packed pixels, mutable.
    #[inline]
    pub fn as_mut_slice(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// A borrowed view.
    #[inline]
    pub fn view(&self) -> GrayView<'_> {
        GrayView {
            data: &self.data,
            width: self.width,
            height: self.height,
            stride: self.width,
        }
    }

    /// Pixel (x, y). Panics out of bounds.
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.width + x]
    }

    /// Sets pixel (x, y). Panics out of bounds.
    #[inline]
    pub fn set(&mut self, x: usize, y: usize, v: u8) {
        self.data[y * self.width + x] = v;
    }
}

/// Bilinear sample at (x, y) with border replication; used where a single
/// value is needed (tests, rendering). Hot loops use their own fixed-stride code.
pub fn sample_bilinear(img: &GrayView, x: f32, y: f32) -> f32 {
    let w = img.width() as isize;
    let h = img.height() as isize;
    let x0f = x.floor();
    let y0f = y.floor();
    let ax = x - x0f;
    let ay = y - y0f;
    let x0 = x0f as isize;
    let y0 = y0f as isize;
    let cx = |v: isize| v.clamp(0, w - 1) as usize;
    let cy = |v: isize| v.clamp(0, h - 1) as usize;
    let p00 = img.get(cx(x0), cy(y0)) as f32;
    let p10 = img.get(cx(x0 + 1), cy(y0)) as f32;
    let p01 = img.get(cx(x0), cy(y0 + 1)) as f32;
    let p11 = img.get(cx(x0 + 1), cy(y0 + 1)) as f32;
    (1.0 - ay) * ((1.0 - ax) * p00 + ax * p10) + ay * ((1.0 - ax) * p01 + ax * p11)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_checks_geometry() {
        let buf = vec![0u8; 10 * 4];
        assert!(GrayView::new(&buf, 10, 4, 10).is_ok());
        assert!(GrayView::new(&buf, 8, 4, 10).is_ok());
        assert!(matches!(
            GrayView::new(&buf, 11, 4, 10),
            Err(ImageError::Stride { .. })
        ));
        assert!(matches!(
            GrayView::new(&buf, 10, 5, 10),
            Err(ImageError::Buffer { .. })
        ));
        assert!(matches!(
            GrayView::new(&buf, 0, 4, 10),
            Err(ImageError::Empty { .. })
        ));
    }

    #[test]
    fn strided_rows() {
        let buf: Vec<u8> = (0..30).collect();
        let v = GrayView::new(&buf, 4, 3, 10).expect("valid");
        assert_eq!(v.row(1), &[10, 11, 12, 13]);
        let o = v.to_owned_image();
        assert_eq!(o.as_slice(), &[0, 1, 2, 3, 10, 11, 12, 13, 20, 21, 22, 23]);
    }

    #[test]
    fn bilinear_midpoint() {
        let img = GrayImage::from_vec(vec![0, 100, 50, 150], 2, 2).expect("valid");
        let v = sample_bilinear(&img.view(), 0.5, 0.5);
        assert!((v - 75.0).abs() < 1e-4);
        assert!((sample_bilinear(&img.view(), -3.0, 0.0) - 0.0).abs() < 1e-6);
    }
}
