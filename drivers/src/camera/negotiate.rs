//! Opening the device and agreeing on format, size and rate with it.

use std::io;

use v4l::capability::Flags;
use v4l::framesize::FrameSizeEnum;
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

use super::{discover, fourcc_text, CameraError, CaptureSettings, SourceFormat};

/// An open device streaming-ready in the negotiated mode.
pub struct Negotiated {
    /// The device.
    pub device: Device,
    /// Format in use.
    pub format: SourceFormat,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// Bytes per row of the device buffer (GREY, YUYV).
    pub stride: u32,
    /// Frame period the device settled on, ns.
    pub period_ns: u64,
    /// Card name, for logs.
    pub card: String,
}

fn io_err<'a>(
    s: &'a CaptureSettings,
    what: &'static str,
) -> impl FnOnce(io::Error) -> CameraError + 'a {
    move |source| match source.raw_os_error() {
        Some(libc::ENODEV) => CameraError::Gone {
            path: s.path.clone(),
            source,
        },
        _ => CameraError::Io {
            path: s.path.clone(),
            what,
            source,
        },
    }
}

/// Opens `s.path` and negotiates `s`'s format, size and rate.
pub fn open_and_negotiate(s: &CaptureSettings) -> Result<Negotiated, CameraError> {
    let device = Device::with_path(&s.path).map_err(|source| match source.raw_os_error() {
        Some(libc::ENOENT) | Some(libc::ENODEV) | Some(libc::ENXIO) => CameraError::Missing {
            path: s.path.clone(),
            available: discover::describe_video_devices(),
        },
        Some(libc::EACCES) | Some(libc::EPERM) => CameraError::Open {
            path: s.path.clone(),
            source,
            hint: " (is the user in the video group?)",
        },
        _ => CameraError::Open {
            path: s.path.clone(),
            source,
            hint: "",
        },
    })?;
    let caps = device.query_caps().map_err(io_err(s, "VIDIOC_QUERYCAP"))?;
    let mut missing = Vec::new();
    if !caps.capabilities.contains(Flags::VIDEO_CAPTURE) {
        missing.push("VIDEO_CAPTURE");
    }
    if !caps.capabilities.contains(Flags::STREAMING) {
        missing.push("STREAMING");
    }
    if !missing.is_empty() {
        return Err(CameraError::Capabilities {
            path: s.path.clone(),
            card: caps.card,
            driver: caps.driver,
            missing: missing.join(" and "),
        });
    }
    let want = FourCC::new(&s.format.fourcc());
    let offered: Vec<FourCC> = device
        .enum_formats()
        .map_err(io_err(s, "VIDIOC_ENUM_FMT"))?
        .into_iter()
        .map(|d| d.fourcc)
        .collect();
    let offered_text = offered
        .iter()
        .map(|f| fourcc_text(f.repr))
        .collect::<Vec<_>>()
        .join(", ");
    let requested = fourcc_text(s.format.fourcc());
    if !offered.contains(&want) {
        return Err(CameraError::FormatNotOffered {
            path: s.path.clone(),
            requested,
            offered: offered_text,
        });
    }
    let got = match device.set_format(&Format::new(s.width, s.height, want)) {
        Ok(f) => f,
        Err(e) if e.raw_os_error() == Some(libc::EINVAL) => {
            return Err(CameraError::FormatRefused {
                path: s.path.clone(),
                requested,
                outcome: format!("failed: {e}"),
                offered: offered_text,
            })
        }
        Err(e) => return Err(io_err(s, "VIDIOC_S_FMT")(e)),
    };
    if got.fourcc != want {
        return Err(CameraError::FormatRefused {
            path: s.path.clone(),
            requested,
            outcome: format!("returned {}", fourcc_text(got.fourcc.repr)),
            offered: offered_text,
        });
    }
    if (got.width, got.height) != (s.width, s.height) {
        let sizes = device
            .enum_framesizes(want)
            .map(|v| {
                v.iter()
                    .map(|f| match &f.size {
                        FrameSizeEnum::Discrete(d) => format!("{}x{}", d.width, d.height),
                        FrameSizeEnum::Stepwise(st) => format!(
                            "{}x{}..{}x{}",
                            st.min_width, st.min_height, st.max_width, st.max_height
                        ),
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_else(|e| format!("unknown ({e})"));
        return Err(CameraError::SizeRefused {
            path: s.path.clone(),
            requested,
            want: (s.width, s.height),
            got: (got.width, got.height),
            sizes,
        });
    }
    let bpp = s.format.bytes_per_pixel() as u32;
    let stride = if bpp == 0 {
        0
    } else {
        got.stride.max(s.width * bpp)
    };
    let params = device
        .set_params(&v4l::video::capture::Parameters::with_fps(s.fps))
        .map_err(io_err(s, "VIDIOC_S_PARM"))?;
    let interval = params.interval;
    let period_ns = if interval.numerator > 0 && interval.denominator > 0 {
        1_000_000_000u64 * u64::from(interval.numerator) / u64::from(interval.denominator)
    } else {
        1_000_000_000 / u64::from(s.fps.max(1))
    };
    let got_fps = 1e9 / period_ns as f64;
    if (got_fps - f64::from(s.fps)).abs() > 0.5 {
        tracing::warn!(
            device = %s.path.display(),
            asked = s.fps,
            got = got_fps,
            "the device chose another frame rate"
        );
    }
    tracing::info!(
        device = %s.path.display(),
        card = %caps.card,
        driver = %caps.driver,
        format = %requested,
        width = s.width,
        height = s.height,
        stride,
        fps = got_fps,
        "camera negotiated"
    );
    Ok(Negotiated {
        device,
        format: s.format,
        width: s.width,
        height: s.height,
        stride,
        period_ns,
        card: caps.card,
    })
}
