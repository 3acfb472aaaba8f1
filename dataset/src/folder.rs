//! A dataset folder in the paper's layout (the simulator writes it with
//! [`write_gray_image`] and the formatters of [`crate::text`]):
//! `lidar/N.txt`, `images/undistN.jpg` (or `.png`), `pose.txt`, optional
//! ground truth (`floorPlan.txt`, `segmentGT/`, not used here). N = 1, 2, ...
//! in numeric order, not lexical.

use std::path::{Path, PathBuf};

use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, GrayImage, ImageEncoder};
use thiserror::Error;

use crate::text::{parse_poses, parse_scan};
use crate::Return;

/// A dataset folder that cannot be read, located by folder, or by file and
/// line.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// The folder is not a dataset.
    #[error("{}: not a dataset: {reason}", dir.display())]
    Dataset {
        /// Folder.
        dir: PathBuf,
        /// Why.
        reason: String,
    },
    /// A file of the dataset is malformed.
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Malformed {
        /// File.
        path: PathBuf,
        /// 1-based line, for text files.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
}

/// Writing a dataset file failed, located by file.
#[derive(Debug, Error)]
pub enum WriteError {
    /// Creating or writing the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Encoding an image failed.
    #[error("{}: {source}", path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: image::ImageError,
    },
}

/// The files of one keyframe.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeFiles {
    /// N.
    pub index: u64,
    /// `lidar/N.txt`.
    pub scan: PathBuf,
    /// `images/...N.jpg|png`, when there is one.
    pub image: Option<PathBuf>,
}

/// A loaded keyframe: the whole scan and the whole image, or nothing.
#[derive(Debug, Clone)]
pub struct Keyframe {
    /// N.
    pub index: u64,
    /// Returns in file order; angle rad CCW in [0, 2 pi), range m.
    pub returns: Vec<Return>,
    /// The image as 8-bit gray (`image`'s `to_luma8`, as the offline runner reads it).
    pub image: GrayImage,
}

/// A dataset folder.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The folder.
    pub dir: PathBuf,
    /// Keyframes in numeric order.
    pub keyframes: Vec<KeyframeFiles>,
    /// Rows of `pose.txt` (None: no such file).
    pub poses: Option<usize>,
}

/// The trailing number of a file stem: `undist12` -> 12, `7` -> 7.
pub fn trailing_number(stem: &str) -> Option<u64> {
    let digits: String = stem
        .chars()
        .rev()
        .take_while(char::is_ascii_digit)
        .collect();
    let digits: String = digits.chars().rev().collect();
    digits.parse().ok()
}

fn numbered(dir: &Path, exts: &[&str]) -> Result<Vec<(u64, PathBuf)>, std::io::Error> {
    let mut v: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase())
                .is_some_and(|e| exts.contains(&e.as_str()))
        })
        .filter_map(|p| {
            let n = trailing_number(&p.file_stem()?.to_string_lossy())?;
            Some((n, p))
        })
        .collect();
    v.sort();
    Ok(v)
}

impl Dataset {
    /// Lists the keyframes of `dir`.
    pub fn open(dir: &Path) -> Result<Dataset, DatasetError> {
        let bad = |reason: String| DatasetError::Dataset {
            dir: dir.to_path_buf(),
            reason,
        };
        let lidar = dir.join("lidar");
        let scans = numbered(&lidar, &["txt"]).map_err(|e| {
            bad(format!(
                "cannot list {}: {e} (expected lidar/N.txt)",
                lidar.display()
            ))
        })?;
        if scans.is_empty() {
            return Err(bad(format!("{} holds no N.txt scans", lidar.display())));
        }
        let images_dir = dir.join("images");
        let images = numbered(&images_dir, &["jpg", "jpeg", "png"]).unwrap_or_default();
        let keyframes = scans
            .into_iter()
            .map(|(index, scan)| {
                let image = images
                    .iter()
                    .find(|(n, _)| *n == index)
                    .map(|(_, p)| p.clone());
                KeyframeFiles { index, scan, image }
            })
            .collect::<Vec<_>>();
        let pose_path = dir.join("pose.txt");
        let poses = match std::fs::read_to_string(&pose_path) {
            Ok(text) => Some(
                parse_poses(&pose_path.display().to_string(), &text)
                    .map_err(|e| DatasetError::Malformed {
                        path: pose_path.clone(),
                        line: Some(e.line),
                        message: e.message,
                    })?
                    .len(),
            ),
            Err(_) => None,
        };
        if let Some(p) = poses {
            if p != keyframes.len() {
                tracing::warn!(
                    poses = p,
                    scans = keyframes.len(),
                    "pose.txt and lidar/ disagree in count"
                );
            }
        }
        Ok(Dataset {
            dir: dir.to_path_buf(),
            keyframes,
            poses,
        })
    }
}

/// Loads one keyframe whole: a malformed scan or image is an error naming
/// the file (and the line for a scan); nothing half-parsed comes out.
pub fn load_keyframe(files: &KeyframeFiles) -> Result<Keyframe, DatasetError> {
    let text = std::fs::read_to_string(&files.scan).map_err(|e| DatasetError::Malformed {
        path: files.scan.clone(),
        line: None,
        message: format!("cannot read: {e}"),
    })?;
    let returns = parse_scan(&files.scan.display().to_string(), &text).map_err(|e| {
        DatasetError::Malformed {
            path: files.scan.clone(),
            line: Some(e.line),
            message: e.message,
        }
    })?;
    let Some(image_path) = &files.image else {
        return Err(DatasetError::Malformed {
            path: files.scan.clone(),
            line: None,
            message: format!("no image for keyframe {} in images/", files.index),
        });
    };
    let image = image::open(image_path)
        .map_err(|e| DatasetError::Malformed {
            path: image_path.clone(),
            line: None,
            message: e.to_string(),
        })?
        .to_luma8();
    Ok(Keyframe {
        index: files.index,
        returns,
        image,
    })
}

/// How [`write_gray_image`] encodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageEncoding {
    /// PNG, fast compression (lossless: labels, simulated images).
    Png,
    /// JPEG at a quality 1..=100 (the paper's images are JPEG).
    Jpeg {
        /// Encoder quality.
        quality: u8,
    },
}

/// Writes an 8-bit gray image of `w` x `h` pixels (`data` row-major, no
/// padding) to `path` (`images/undistN.*`, `segmentGT/gtN.png`).
pub fn write_gray_image(
    path: &Path,
    w: u32,
    h: u32,
    data: &[u8],
    encoding: ImageEncoding,
) -> Result<(), WriteError> {
    let file = std::fs::File::create(path).map_err(|source| WriteError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let out = std::io::BufWriter::new(file);
    let res =
        match encoding {
            ImageEncoding::Png => {
                PngEncoder::new_with_quality(out, CompressionType::Fast, FilterType::Adaptive)
                    .write_image(data, w, h, ExtendedColorType::L8)
            }
            ImageEncoding::Jpeg { quality } => JpegEncoder::new_with_quality(out, quality)
                .write_image(data, w, h, ExtendedColorType::L8),
        };
    res.map_err(|source| WriteError::Encode {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers() {
        assert_eq!(trailing_number("undist12"), Some(12));
        assert_eq!(trailing_number("7"), Some(7));
        assert_eq!(trailing_number("gt"), None);
    }
}
