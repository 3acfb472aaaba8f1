//! `[camera]`: the V4L2 camera driver (`camera-driver`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::common::{secs, Backoff};
use crate::check::{quote, Checker};
use crate::error::ErrorKind;
use crate::strenum::string_enum;

/// Where bare device names are looked up.
pub const V4L_BY_ID_DIR: &str = "/dev/v4l/by-id";

/// Largest frame slice accepted, bytes (iceoryx2 preallocates several).
pub const MAX_FRAME_BYTES_LIMIT: u64 = 256 * 1024 * 1024;

string_enum! {
    /// Pixel format negotiated with the device (a V4L2 FourCC).
    pub enum PixelFormat {
        /// 8-bit gray.
        Grey => "GREY",
        /// YUYV 4:2:2, two bytes per pixel; needs an even width.
        Yuyv => "YUYV",
        /// Motion JPEG, decoded by the driver.
        Mjpg => "MJPG",
    }
}

impl PixelFormat {
    /// The FourCC's four ASCII bytes.
    pub const fn fourcc(self) -> [u8; 4] {
        match self {
            PixelFormat::Grey => *b"GREY",
            PixelFormat::Yuyv => *b"YUYV",
            PixelFormat::Mjpg => *b"MJPG",
        }
    }

    /// The FourCC as V4L2 writes it: little-endian u32 of the four bytes
    /// (equal to `layoutd_ipc::fourcc(&self.fourcc())`).
    pub const fn fourcc_code(self) -> u32 {
        u32::from_le_bytes(self.fourcc())
    }
}

/// `[camera]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// An absolute device path (`/dev/video0`), or a bare name that is looked
    /// up in `/dev/v4l/by-id/` (stable across plug order).
    pub device: PathBuf,
    /// Format asked of the device.
    pub pixel_format: PixelFormat,
    /// Frame width, pixels, 16..=8192 (even for YUYV).
    pub width: u32,
    /// Frame height, pixels, 16..=8192.
    pub height: u32,
    /// Frames per second asked of the device, 1..=240.
    pub fps: u32,
    /// MMAP streaming buffers, 2..=32.
    pub buffer_count: u32,
    /// Written into every frame header, to tell cameras apart.
    pub device_id: u32,
    /// No frame for this long while streaming means a stall: reopen, s.
    pub frame_timeout_s: f64,
    /// Capacity of one published frame slice, bytes: at least
    /// `width * height` (the 8-bit gray frame the driver publishes).
    /// iceoryx2 preallocates several of these, so keep it near the need.
    pub max_frame_bytes: u64,
    /// Delay between reopen attempts after the device vanished.
    pub reopen: Backoff,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            device: PathBuf::from("/dev/video0"),
            pixel_format: PixelFormat::Mjpg,
            width: 1920,
            height: 1080,
            fps: 30,
            buffer_count: 4,
            device_id: 0,
            frame_timeout_s: 1.0,
            max_frame_bytes: 4 * 1024 * 1024,
            reopen: Backoff {
                initial_s: 0.2,
                max_s: 2.0,
            },
        }
    }
}

impl CameraConfig {
    /// The device to open: [`Self::device`] if absolute, else
    /// `/dev/v4l/by-id/<device>`.
    pub fn device_path(&self) -> PathBuf {
        if self.device.is_absolute() {
            self.device.clone()
        } else {
            Path::new(V4L_BY_ID_DIR).join(&self.device)
        }
    }

    /// [`Self::frame_timeout_s`] as a duration.
    pub fn frame_timeout(&self) -> Duration {
        secs(self.frame_timeout_s)
    }

    /// Bytes of one 8-bit gray frame at the configured size.
    pub fn gray_frame_bytes(&self) -> u64 {
        u64::from(self.width) * u64::from(self.height)
    }

    pub(crate) fn check(&self, c: &mut Checker<'_>) {
        c.path("device", &self.device, false);
        let bare = self.device.components().count() == 1;
        if !self.device.as_os_str().is_empty() && !self.device.is_absolute() && !bare {
            c.fail(
                "device",
                Some(quote(&self.device.to_string_lossy())),
                ErrorKind::InvalidValue,
                format!(
                    "must be an absolute path (\"/dev/video0\") or a bare name in {V4L_BY_ID_DIR}/"
                ),
            );
        }
        c.int_in("width", self.width, 16, 8192, "pixels");
        c.int_in("height", self.height, 16, 8192, "pixels");
        if self.pixel_format == PixelFormat::Yuyv && !self.width.is_multiple_of(2) {
            c.fail(
                "width",
                Some(self.width.to_string()),
                ErrorKind::Inconsistent,
                "must be even for YUYV (two pixels share one U and V sample)",
            );
        }
        c.int_in("fps", self.fps, 1, 240, "frames/s");
        c.int_in("buffer_count", self.buffer_count, 2, 32, "buffers");
        c.f64_in("frame_timeout_s", self.frame_timeout_s, 0.05, 10.0, "s");
        let need = self.gray_frame_bytes();
        if self.max_frame_bytes > MAX_FRAME_BYTES_LIMIT {
            c.fail(
                "max_frame_bytes",
                Some(self.max_frame_bytes.to_string()),
                ErrorKind::OutOfRange,
                format!("must be at most {MAX_FRAME_BYTES_LIMIT} bytes"),
            );
        } else if self.max_frame_bytes < need {
            c.fail(
                "max_frame_bytes",
                Some(self.max_frame_bytes.to_string()),
                ErrorKind::Inconsistent,
                format!(
                    "must be at least width * height = {} * {} = {need} bytes (one 8-bit gray frame)",
                    self.width, self.height
                ),
            );
        }
        self.reopen.check(&mut c.table("reopen"));
    }
}
