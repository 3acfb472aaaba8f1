//! The frames the fake device serves: the test pattern or a directory of
//! files, converted once to the negotiated format and row stride.

use crate::abi::{fourcc_str, PIX_GREY, PIX_MJPG, PIX_YUYV};
use image::{ExtendedColorType, GrayImage, RgbImage};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Where the frames come from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// The generated test pattern (see the crate docs).
    Pattern,
    /// A directory of frame files.
    Dir(PathBuf),
}

/// Why frames could not be prepared (each names the file or directory).
#[derive(Debug, Error)]
pub enum FrameError {
    /// A file or directory could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The path.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// The directory has no frame files.
    #[error("{} holds no frame files ({})", dir.display(), EXTS.join(", "))]
    NoFrames {
        /// The directory.
        dir: PathBuf,
    },
    /// A raw frame file has the wrong length.
    #[error("{}: {got} bytes, a {width}x{height} frame has {want}", path.display())]
    RawLength {
        /// The file.
        path: PathBuf,
        /// Its length.
        got: usize,
        /// Device width.
        width: u32,
        /// Device height.
        height: u32,
        /// The length a frame has.
        want: usize,
    },
    /// An image file could not be decoded.
    #[error("{}: {source}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// Cause.
        #[source]
        source: image::ImageError,
    },
    /// An image has another size than the device.
    #[error("{}: {got_width}x{got_height}, the device is {width}x{height}", path.display())]
    Size {
        /// The file.
        path: PathBuf,
        /// Its width.
        got_width: u32,
        /// Its height.
        got_height: u32,
        /// Device width.
        width: u32,
        /// Device height.
        height: u32,
    },
    /// JPEG encoding failed.
    #[error("JPEG encoding failed: {0}")]
    Jpeg(#[source] image::ImageError),
    /// A pixel format the device does not serve.
    #[error("format {0} is not served")]
    Unserved(String),
}

/// Number of distinct pattern frames.
pub const PATTERN_FRAMES: usize = 8;
/// Row padding fill byte.
pub const PAD_BYTE: u8 = 0xA5;
/// JPEG quality of encoded MJPG frames.
pub const JPEG_QUALITY: u8 = 90;

/// The negotiated layout frames are produced in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// FourCC.
    pub fourcc: u32,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// Bytes per row (GREY, YUYV); 0 for MJPG.
    pub bytesperline: u32,
}

/// One decoded source image.
enum Picture {
    Gray(GrayImage),
    /// Raw YUYV, tightly packed.
    Yuyv(Vec<u8>),
    Rgb(RgbImage),
    /// A JPEG file as it is, plus its decoded pixels.
    Jpeg(Vec<u8>, image::DynamicImage),
}

/// Pattern luma: `Y(x, y, k) = (x + 2 y + 29 k) mod 256`.
pub fn pattern_luma(x: u32, y: u32, k: u32) -> u8 {
    ((x + 2 * y + 29 * k) % 256) as u8
}

/// Pattern chroma of the pixel pair starting at even `x`: (U, V).
pub fn pattern_chroma(x: u32, y: u32) -> (u8, u8) {
    (((y + 64) % 256) as u8, ((x + 128) % 256) as u8)
}

fn number_key(p: &Path) -> (u64, String) {
    let stem = p
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let digits: String = stem
        .chars()
        .rev()
        .skip_while(|c| !c.is_ascii_digit())
        .take_while(|c| c.is_ascii_digit())
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    (digits.parse().unwrap_or(u64::MAX), stem)
}

fn ext(p: &Path) -> String {
    p.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

const EXTS: [&str; 7] = ["grey", "gray", "y8", "yuyv", "jpg", "jpeg", "png"];

/// Frame files of a directory, in numeric order.
pub fn list_dir(dir: &Path) -> Result<Vec<PathBuf>, FrameError> {
    let rd = std::fs::read_dir(dir).map_err(|source| FrameError::Read {
        path: dir.into(),
        source,
    })?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| EXTS.contains(&ext(p).as_str()))
        .collect();
    files.sort_by_key(|p| number_key(p));
    if files.is_empty() {
        return Err(FrameError::NoFrames { dir: dir.into() });
    }
    Ok(files)
}

/// Size of the first image (PNG/JPEG) of a directory, when it has one.
pub fn first_image_size(dir: &Path) -> Option<(u32, u32)> {
    let files = list_dir(dir).ok()?;
    let first = files
        .iter()
        .find(|p| matches!(ext(p).as_str(), "jpg" | "jpeg" | "png"))?;
    image::image_dimensions(first).ok()
}

fn load(path: &Path, width: u32, height: u32) -> Result<Picture, FrameError> {
    let bytes = std::fs::read(path).map_err(|source| FrameError::Read {
        path: path.into(),
        source,
    })?;
    let (w, h) = (width as usize, height as usize);
    let want = |n: usize| -> Result<(), FrameError> {
        if bytes.len() == n {
            Ok(())
        } else {
            Err(FrameError::RawLength {
                path: path.into(),
                got: bytes.len(),
                width,
                height,
                want: n,
            })
        }
    };
    let e = ext(path);
    match e.as_str() {
        "grey" | "gray" | "y8" => {
            want(w * h)?;
            let got = bytes.len();
            GrayImage::from_raw(width, height, bytes)
                .map(Picture::Gray)
                .ok_or_else(|| FrameError::RawLength {
                    path: path.into(),
                    got,
                    width,
                    height,
                    want: w * h,
                })
        }
        "yuyv" => {
            want(w * h * 2)?;
            Ok(Picture::Yuyv(bytes))
        }
        _ => {
            let img = image::load_from_memory(&bytes).map_err(|source| FrameError::Decode {
                path: path.into(),
                source,
            })?;
            if (img.width(), img.height()) != (width, height) {
                return Err(FrameError::Size {
                    path: path.into(),
                    got_width: img.width(),
                    got_height: img.height(),
                    width,
                    height,
                });
            }
            if e == "png" {
                Ok(match img {
                    image::DynamicImage::ImageLuma8(g) => Picture::Gray(g),
                    other => Picture::Rgb(other.to_rgb8()),
                })
            } else {
                Ok(Picture::Jpeg(bytes, img))
            }
        }
    }
}

fn luma(p: &Picture, width: u32, height: u32) -> GrayImage {
    match p {
        Picture::Gray(g) => g.clone(),
        Picture::Yuyv(raw) => GrayImage::from_fn(width, height, |x, y| {
            image::Luma([raw[(y as usize * width as usize + x as usize) * 2]])
        }),
        Picture::Rgb(rgb) => image::DynamicImage::ImageRgb8(rgb.clone()).to_luma8(),
        Picture::Jpeg(_, img) => img.to_luma8(),
    }
}

fn clamp_u8(v: f32) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// Tightly packed YUYV of a picture.
fn yuyv(p: &Picture, width: u32, height: u32) -> Vec<u8> {
    if let Picture::Yuyv(raw) = p {
        return raw.clone();
    }
    let y = luma(p, width, height);
    let rgb = match p {
        Picture::Rgb(rgb) => Some(rgb.clone()),
        Picture::Jpeg(_, img) if img.color().has_color() => Some(img.to_rgb8()),
        _ => None,
    };
    let mut out = Vec::with_capacity(width as usize * height as usize * 2);
    for row in 0..height {
        for x in (0..width).step_by(2) {
            let (u, v) = match &rgb {
                None => (128, 128),
                Some(rgb) => {
                    // BT.601 chroma of the pair's mean colour.
                    let a = rgb.get_pixel(x, row).0;
                    let b = rgb.get_pixel((x + 1).min(width - 1), row).0;
                    let m = |i: usize| (a[i] as f32 + b[i] as f32) / 2.0;
                    let (r, g, bl) = (m(0), m(1), m(2));
                    let yy = 0.299 * r + 0.587 * g + 0.114 * bl;
                    (
                        clamp_u8(128.0 + 0.564 * (bl - yy)),
                        clamp_u8(128.0 + 0.713 * (r - yy)),
                    )
                }
            };
            out.extend_from_slice(&[
                y.get_pixel(x, row).0[0],
                u,
                y.get_pixel((x + 1).min(width - 1), row).0[0],
                v,
            ]);
        }
    }
    out
}

fn encode_jpeg(gray: &GrayImage) -> Result<Vec<u8>, FrameError> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, JPEG_QUALITY)
        .encode(
            gray.as_raw(),
            gray.width(),
            gray.height(),
            ExtendedColorType::L8,
        )
        .map_err(FrameError::Jpeg)?;
    Ok(out)
}

fn pad_rows(tight: &[u8], row_bytes: usize, bytesperline: usize, height: usize) -> Vec<u8> {
    if row_bytes == bytesperline {
        return tight.to_vec();
    }
    let mut out = vec![PAD_BYTE; bytesperline * height];
    for (dst, src) in out
        .chunks_exact_mut(bytesperline)
        .zip(tight.chunks_exact(row_bytes))
    {
        dst[..row_bytes].copy_from_slice(src);
    }
    out
}

fn render(p: &Picture, l: Layout) -> Result<Vec<u8>, FrameError> {
    let (w, h) = (l.width as usize, l.height as usize);
    match l.fourcc {
        PIX_GREY => Ok(pad_rows(
            luma(p, l.width, l.height).as_raw(),
            w,
            l.bytesperline as usize,
            h,
        )),
        PIX_YUYV => Ok(pad_rows(
            &yuyv(p, l.width, l.height),
            w * 2,
            l.bytesperline as usize,
            h,
        )),
        PIX_MJPG => match p {
            Picture::Jpeg(bytes, _) => Ok(bytes.clone()),
            other => encode_jpeg(&luma(other, l.width, l.height)),
        },
        other => Err(FrameError::Unserved(fourcc_str(other))),
    }
}

/// The pattern's source picture `k`.
fn pattern_picture(k: u32, width: u32, height: u32) -> Picture {
    let mut raw = Vec::with_capacity(width as usize * height as usize * 2);
    for y in 0..height {
        for x in (0..width).step_by(2) {
            let (u, v) = pattern_chroma(x, y);
            raw.extend_from_slice(&[pattern_luma(x, y, k), u, pattern_luma(x + 1, y, k), v]);
        }
    }
    Picture::Yuyv(raw)
}

/// Renders every frame of `source` in layout `l`.
pub fn build(source: &Source, l: Layout) -> Result<Vec<Vec<u8>>, FrameError> {
    match source {
        Source::Pattern => (0..PATTERN_FRAMES as u32)
            .map(|k| {
                let p = pattern_picture(k, l.width, l.height);
                match l.fourcc {
                    // The pattern's MJPG is its luma, encoded.
                    PIX_MJPG => encode_jpeg(&luma(&p, l.width, l.height)),
                    _ => render(&p, l),
                }
            })
            .collect(),
        Source::Dir(dir) => list_dir(dir)?
            .iter()
            .map(|f| load(f, l.width, l.height).and_then(|p| render(&p, l)))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numeric_order() {
        let mut v: Vec<PathBuf> = ["undist10.jpg", "undist2.jpg", "undist1.jpg"]
            .iter()
            .map(PathBuf::from)
            .collect();
        v.sort_by_key(|p| number_key(p));
        assert_eq!(v[0], PathBuf::from("undist1.jpg"));
        assert_eq!(v[2], PathBuf::from("undist10.jpg"));
    }

    #[test]
    fn pattern_in_every_format() {
        let grey = Layout {
            fourcc: PIX_GREY,
            width: 6,
            height: 2,
            bytesperline: 8,
        };
        let f = build(&Source::Pattern, grey).expect("grey");
        assert_eq!(f.len(), PATTERN_FRAMES);
        assert_eq!(f[1].len(), 16);
        assert_eq!(f[1][8 + 3], pattern_luma(3, 1, 1));
        assert_eq!(f[1][6], PAD_BYTE);
        let yuyv = Layout {
            fourcc: PIX_YUYV,
            width: 4,
            height: 1,
            bytesperline: 8,
        };
        let f = build(&Source::Pattern, yuyv).expect("yuyv");
        assert_eq!(f[2][2], pattern_luma(1, 0, 2));
        assert_eq!(f[2][1], pattern_chroma(0, 0).0);
        let mjpg = Layout {
            fourcc: PIX_MJPG,
            width: 64,
            height: 32,
            bytesperline: 0,
        };
        let f = build(&Source::Pattern, mjpg).expect("mjpg");
        assert_eq!(&f[0][..2], &[0xFF, 0xD8]);
        let back = image::load_from_memory(&f[3]).expect("decodes").to_luma8();
        let err: u32 = back
            .enumerate_pixels()
            .map(|(x, y, p)| (p.0[0] as i32 - pattern_luma(x, y, 3) as i32).unsigned_abs())
            .max()
            .unwrap_or(0);
        // The pattern wraps from 255 to 0, a hard edge: JPEG rings there.
        assert!(err < 128, "max error {err}");
    }
}
