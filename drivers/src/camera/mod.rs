//! V4L2 capture into shared memory (`camera-driver`).
//!
//! - [`negotiate`]: open the device (path or `/dev/v4l/by-id` name), check
//!   its capabilities, set format, size and rate, refuse clearly what the
//!   device will not do.
//! - [`capture`]: MMAP streaming with several buffers (the `v4l` crate's
//!   stream), each frame converted in one pass from the mapped V4L2 buffer
//!   into a loaned iceoryx2 slice ([`convert`]) and published with the V4L2
//!   sequence and monotonic timestamp; sequence gaps and frames lost while
//!   the device was away are counted; an unplugged or stalled device is
//!   reopened with backoff.
//! - [`discover`]: the video devices that exist, for the "not found" message.

pub mod capture;
pub mod convert;
pub mod discover;
pub mod negotiate;

use std::path::PathBuf;
use std::time::Duration;

use thiserror::Error;

pub use capture::{publish_frame, CameraDriver, DropCounter, FrameMeta};
pub use convert::{ConvertError, SourceFormat};
pub use layoutd_config::V4L_BY_ID_DIR;
pub use negotiate::{open_and_negotiate, Negotiated};

/// What the driver asks of the device (from `[camera]` and the command line).
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureSettings {
    /// Absolute device path (a by-id name already resolved).
    pub path: PathBuf,
    /// Format asked of the device.
    pub format: SourceFormat,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// Frames per second asked.
    pub fps: u32,
    /// MMAP buffers.
    pub buffers: u32,
    /// Written into every header.
    pub device_id: u32,
    /// No frame for this long while streaming: a stall, reopen.
    pub frame_timeout: Duration,
    /// First reopen delay.
    pub reopen_initial: Duration,
    /// Largest reopen delay.
    pub reopen_max: Duration,
}

impl CaptureSettings {
    /// Settings from a validated `[camera]` section.
    pub fn from_config(c: &layoutd_config::CameraConfig) -> Self {
        CaptureSettings {
            path: c.device_path(),
            format: match c.pixel_format {
                layoutd_config::PixelFormat::Grey => SourceFormat::Grey,
                layoutd_config::PixelFormat::Yuyv => SourceFormat::Yuyv,
                layoutd_config::PixelFormat::Mjpg => SourceFormat::Mjpg,
            },
            width: c.width,
            height: c.height,
            fps: c.fps,
            buffers: c.buffer_count,
            device_id: c.device_id,
            frame_timeout: c.frame_timeout(),
            reopen_initial: c.reopen.initial(),
            reopen_max: c.reopen.max(),
        }
    }

    /// Reopen delay after `attempt` failures: doubling from the initial
    /// delay up to the maximum.
    pub fn reopen_delay(&self, attempt: u32) -> Duration {
        let d = self.reopen_initial.saturating_mul(1u32 << attempt.min(16));
        d.min(self.reopen_max)
    }
}

/// FourCC as text.
pub fn fourcc_text(code: [u8; 4]) -> String {
    code.iter()
        .map(|&b| if b.is_ascii_graphic() { b as char } else { '?' })
        .collect()
}

/// Camera driver failures.
#[derive(Debug, Error)]
pub enum CameraError {
    /// The device node does not exist (at start, or not yet back).
    #[error("{}: no such video device; video devices here: {available}", path.display())]
    Missing {
        /// Configured path.
        path: PathBuf,
        /// What exists ([`discover::describe_video_devices`]).
        available: String,
    },
    /// Opening failed for another reason (permissions, busy).
    #[error("cannot open {}: {source}{hint}", path.display())]
    Open {
        /// Path.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
        /// Extra advice.
        hint: &'static str,
    },
    /// The device lacks a capability the driver needs.
    #[error("{} ({card}, driver {driver}) lacks {missing}: it cannot be streamed as a capture device", path.display())]
    Capabilities {
        /// Path.
        path: PathBuf,
        /// Card name.
        card: String,
        /// Kernel driver name.
        driver: String,
        /// Missing capability names.
        missing: String,
    },
    /// The device does not list the requested format.
    #[error("{} does not offer pixel format {requested}; it offers {offered}", path.display())]
    FormatNotOffered {
        /// Path.
        path: PathBuf,
        /// Requested FourCC.
        requested: String,
        /// Enumerated FourCCs.
        offered: String,
    },
    /// The device lists the format but will not set it.
    #[error("{} refused pixel format {requested} (S_FMT {outcome}); it lists {offered}", path.display())]
    FormatRefused {
        /// Path.
        path: PathBuf,
        /// Requested FourCC.
        requested: String,
        /// What S_FMT did ("returned YUYV" or the errno).
        outcome: String,
        /// Enumerated FourCCs.
        offered: String,
    },
    /// The device will not deliver the configured size.
    #[error("{} cannot capture {requested} {}x{}: S_FMT gave {}x{}; sizes it lists: {sizes}", path.display(), want.0, want.1, got.0, got.1)]
    SizeRefused {
        /// Path.
        path: PathBuf,
        /// Format.
        requested: String,
        /// Configured size.
        want: (u32, u32),
        /// Size the device chose.
        got: (u32, u32),
        /// Enumerated sizes.
        sizes: String,
    },
    /// An ioctl failed.
    #[error("{}: {what} failed: {source}", path.display())]
    Io {
        /// Path.
        path: PathBuf,
        /// The operation.
        what: &'static str,
        /// OS error.
        source: std::io::Error,
    },
    /// The device vanished while streaming (ENODEV: unplugged).
    #[error("{} is gone ({source})", path.display())]
    Gone {
        /// Path.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// No frame within the timeout.
    #[error("{}: no frame for {:.2} s (stalled)", path.display(), timeout.as_secs_f64())]
    Stall {
        /// Path.
        path: PathBuf,
        /// The timeout that passed.
        timeout: Duration,
    },
    /// Publishing failed.
    #[error(transparent)]
    Ipc(#[from] layoutd_ipc::transport::IpcError),
}

impl CameraError {
    /// Errors that retrying cannot fix (the device is there but will not do
    /// what the config asks): the driver exits with them.
    pub fn is_fatal(&self) -> bool {
        matches!(
            self,
            CameraError::Capabilities { .. }
                | CameraError::FormatNotOffered { .. }
                | CameraError::FormatRefused { .. }
                | CameraError::SizeRefused { .. }
                | CameraError::Ipc(_)
        )
    }
}
