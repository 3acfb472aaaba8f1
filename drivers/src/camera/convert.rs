//! Conversion kernels from a V4L2 buffer to the 8-bit gray frame that is
//! published: one pass from the device's memory-mapped buffer straight into
//! the loaned shared-memory slice, no intermediate buffer.
//!
//! Pure functions (no I/O), so they are tested and benched alone.

use std::mem::MaybeUninit;
use thiserror::Error;
use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;
use zune_jpeg::JpegDecoder;

/// Source pixel formats the camera driver converts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceFormat {
    /// 8-bit gray: rows are copied (the device's row stride may be padded).
    Grey,
    /// YUYV 4:2:2: the Y bytes (every other byte) are the gray image.
    Yuyv,
    /// Motion JPEG: decoded to its luma (the Y channel, no colour conversion).
    Mjpg,
}

impl SourceFormat {
    /// The V4L2 FourCC.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            SourceFormat::Grey => *b"GREY",
            SourceFormat::Yuyv => *b"YUYV",
            SourceFormat::Mjpg => *b"MJPG",
        }
    }

    /// Bytes per pixel in the device buffer (0: compressed).
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            SourceFormat::Grey => 1,
            SourceFormat::Yuyv => 2,
            SourceFormat::Mjpg => 0,
        }
    }
}

/// Why a buffer could not be converted.
#[derive(Debug, Error, PartialEq)]
pub enum ConvertError {
    /// The source holds fewer bytes than its geometry needs.
    #[error("source buffer has {got} bytes, {width}x{height} with stride {stride} needs {need}")]
    ShortSource {
        /// Bytes available.
        got: usize,
        /// Bytes needed.
        need: usize,
        /// Pixels.
        width: usize,
        /// Pixels.
        height: usize,
        /// Source bytes per row.
        stride: usize,
    },
    /// The stride is smaller than a row.
    #[error("stride {stride} is less than a row of {row} bytes")]
    BadStride {
        /// Given stride.
        stride: usize,
        /// Bytes in a row.
        row: usize,
    },
    /// The destination is not `width * height` bytes.
    #[error("destination has {got} bytes, want {want}")]
    BadDestination {
        /// Bytes available.
        got: usize,
        /// Bytes wanted.
        want: usize,
    },
    /// The JPEG did not decode.
    #[error("JPEG decoding failed: {0}")]
    Jpeg(String),
    /// The JPEG is not the negotiated size.
    #[error("JPEG is {got_w}x{got_h}, the stream is {width}x{height}")]
    JpegSize {
        /// Decoded width.
        got_w: usize,
        /// Decoded height.
        got_h: usize,
        /// Stream width.
        width: usize,
        /// Stream height.
        height: usize,
    },
}

fn check(
    src: &[u8],
    stride: usize,
    row: usize,
    width: usize,
    height: usize,
    dst: &[MaybeUninit<u8>],
) -> Result<(), ConvertError> {
    if stride < row {
        return Err(ConvertError::BadStride { stride, row });
    }
    let need = if height == 0 {
        0
    } else {
        stride * (height - 1) + row
    };
    if src.len() < need {
        return Err(ConvertError::ShortSource {
            got: src.len(),
            need,
            width,
            height,
            stride,
        });
    }
    if dst.len() != width * height {
        return Err(ConvertError::BadDestination {
            got: dst.len(),
            want: width * height,
        });
    }
    Ok(())
}

/// GREY: copies `height` rows of `width` bytes from rows `stride` apart.
pub fn grey_to_gray(
    src: &[u8],
    stride: usize,
    width: usize,
    height: usize,
    dst: &mut [MaybeUninit<u8>],
) -> Result<(), ConvertError> {
    check(src, stride, width, width, height, dst)?;
    if width == 0 {
        return Ok(());
    }
    for (y, out) in dst.chunks_exact_mut(width).enumerate() {
        let row = &src[y * stride..y * stride + width];
        // SAFETY: `MaybeUninit<u8>` has the layout of `u8`; we only write.
        let init: &[MaybeUninit<u8>] =
            unsafe { std::slice::from_raw_parts(row.as_ptr().cast(), row.len()) };
        out.copy_from_slice(init);
    }
    Ok(())
}

/// YUYV 4:2:2 -> gray: the Y samples are bytes 0 and 2 of every 4-byte group.
pub fn yuyv_to_gray(
    src: &[u8],
    stride: usize,
    width: usize,
    height: usize,
    dst: &mut [MaybeUninit<u8>],
) -> Result<(), ConvertError> {
    check(src, stride, 2 * width, width, height, dst)?;
    if width == 0 {
        return Ok(());
    }
    for (y, out) in dst.chunks_exact_mut(width).enumerate() {
        let row = &src[y * stride..y * stride + 2 * width];
        // Blocks of 16 pixels: a fixed trip count that the compiler turns
        // into mask-and-pack vector code.
        let mut o = out.chunks_exact_mut(16);
        let mut s = row.chunks_exact(32);
        for (ob, sb) in (&mut o).zip(&mut s) {
            for i in 0..16 {
                ob[i].write(sb[2 * i]);
            }
        }
        for (ob, sb) in o
            .into_remainder()
            .iter_mut()
            .zip(s.remainder().chunks_exact(2))
        {
            ob.write(sb[0]);
        }
    }
    Ok(())
}

/// MJPG -> gray: decodes the JPEG's luma into `dst` (`width * height` bytes).
/// UVC cameras often omit the Huffman tables (AVI1 MJPEG); the decoder fills
/// in the standard ones.
pub fn mjpg_to_gray(
    src: &[u8],
    width: usize,
    height: usize,
    dst: &mut [MaybeUninit<u8>],
) -> Result<(), ConvertError> {
    if dst.len() != width * height {
        return Err(ConvertError::BadDestination {
            got: dst.len(),
            want: width * height,
        });
    }
    let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::Luma);
    let mut decoder = JpegDecoder::new_with_options(src, options);
    decoder
        .decode_headers()
        .map_err(|e| ConvertError::Jpeg(format!("{e:?}")))?;
    let (w, h) = decoder
        .dimensions()
        .ok_or_else(|| ConvertError::Jpeg("no dimensions".into()))?;
    if (w, h) != (width, height) {
        return Err(ConvertError::JpegSize {
            got_w: w,
            got_h: h,
            width,
            height,
        });
    }
    // SAFETY: the decoder only writes to `out`; u8 has no invalid values,
    // and the destination is shared memory that the OS handed out zero-filled
    // (or that holds an earlier frame), so it is initialised memory from the
    // machine's point of view. On error the sample is dropped unsent.
    let out: &mut [u8] =
        unsafe { std::slice::from_raw_parts_mut(dst.as_mut_ptr().cast(), dst.len()) };
    decoder
        .decode_into(out)
        .map_err(|e| ConvertError::Jpeg(format!("{e:?}")))
}

/// Converts one buffer of `format` into `dst`. `bytesused` bounds the data
/// (V4L2 buffers are longer than their image, MJPG much longer).
pub fn to_gray(
    format: SourceFormat,
    src: &[u8],
    stride: usize,
    width: usize,
    height: usize,
    dst: &mut [MaybeUninit<u8>],
) -> Result<(), ConvertError> {
    match format {
        SourceFormat::Grey => grey_to_gray(src, stride, width, height, dst),
        SourceFormat::Yuyv => yuyv_to_gray(src, stride, width, height, dst),
        SourceFormat::Mjpg => mjpg_to_gray(src, width, height, dst),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn run(
        f: impl Fn(&[u8], usize, usize, usize, &mut [MaybeUninit<u8>]) -> Result<(), ConvertError>,
        src: &[u8],
        stride: usize,
        w: usize,
        h: usize,
    ) -> Result<Vec<u8>, ConvertError> {
        let mut dst = vec![MaybeUninit::new(0u8); w * h];
        f(src, stride, w, h, &mut dst)?;
        Ok(dst
            .into_iter()
            .map(|b| unsafe { b.assume_init() })
            .collect())
    }

    #[test]
    fn grey_copies_rows_and_skips_padding() {
        let (w, h, stride) = (5, 3, 8);
        let src: Vec<u8> = (0..(stride * h) as u8).collect();
        let out = run(grey_to_gray, &src, stride, w, h).expect("converts");
        assert_eq!(
            out,
            vec![0, 1, 2, 3, 4, 8, 9, 10, 11, 12, 16, 17, 18, 19, 20]
        );
    }

    #[test]
    fn yuyv_takes_luma_for_every_width() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for w in [2usize, 6, 16, 30, 34, 1920] {
            let h = 3;
            let stride = 2 * w + 6;
            let src: Vec<u8> = (0..stride * h).map(|_| rng.random()).collect();
            let out = run(yuyv_to_gray, &src, stride, w, h).expect("converts");
            for y in 0..h {
                for x in 0..w {
                    assert_eq!(out[y * w + x], src[y * stride + 2 * x], "w {w} x {x} y {y}");
                }
            }
        }
    }

    #[test]
    fn geometry_errors() {
        let src = vec![0u8; 10];
        assert!(matches!(
            run(grey_to_gray, &src, 4, 5, 2),
            Err(ConvertError::BadStride { .. })
        ));
        assert!(matches!(
            run(yuyv_to_gray, &src, 8, 4, 2),
            Err(ConvertError::ShortSource { .. })
        ));
        let mut dst = vec![MaybeUninit::new(0u8); 3];
        assert!(matches!(
            grey_to_gray(&src, 5, 5, 2, &mut dst),
            Err(ConvertError::BadDestination { .. })
        ));
    }

    #[test]
    fn mjpg_decodes_within_jpeg_error() {
        let (w, h) = (64u32, 48u32);
        let img = image::GrayImage::from_fn(w, h, |x, y| {
            image::Luma([((x * 3 + y * 2) % 200) as u8 + 20])
        });
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode(img.as_raw(), w, h, image::ExtendedColorType::L8)
            .expect("encodes");
        let mut dst = vec![MaybeUninit::new(0u8); (w * h) as usize];
        mjpg_to_gray(&jpeg, w as usize, h as usize, &mut dst).expect("decodes");
        let mean: f64 = dst
            .iter()
            .zip(img.as_raw())
            .map(|(a, &b)| (unsafe { a.assume_init() } as f64 - b as f64).abs())
            .sum::<f64>()
            / dst.len() as f64;
        assert!(mean < 2.0, "mean abs error {mean}");
        let mut small = vec![MaybeUninit::new(0u8); 16];
        assert!(matches!(
            mjpg_to_gray(&jpeg, 4, 4, &mut small),
            Err(ConvertError::JpegSize { .. })
        ));
        assert!(matches!(
            mjpg_to_gray(&jpeg[..100], w as usize, h as usize, &mut dst),
            Err(ConvertError::Jpeg(_))
        ));
    }
}
