//! The capture loop: MMAP streaming, one conversion pass into a loaned
//! shared-memory slice per frame, drop accounting, reopen on unplug or stall.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use layoutd_ipc::transport::{FramePublisher, IpcError};
use layoutd_ipc::{FrameHeader, FOURCC_GREY, SCHEMA_VERSION};
use v4l::buffer::{Flags as BufFlags, Type};
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::CaptureStream;

use super::convert::{to_gray, ConvertError, SourceFormat};
use super::negotiate::{open_and_negotiate, Negotiated};
use super::{CameraError, CaptureSettings};

/// What the capture path knows about one dequeued buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameMeta {
    /// V4L2 sequence.
    pub sequence: u32,
    /// CLOCK_MONOTONIC ns of the capture.
    pub stamp_ns: u64,
}

/// Counts frames lost: V4L2 sequence gaps inside a streaming session, and
/// across a reopen the frame periods that passed between the last frame
/// before and the first after (the sequence restarts at 0 on a new session,
/// so only the timestamps can tell).
#[derive(Debug, Clone, Default)]
pub struct DropCounter {
    /// Frames lost so far.
    pub dropped: u64,
    last_seq: Option<u32>,
    last_stamp: Option<u64>,
}

impl DropCounter {
    /// A new streaming session starts (after open or reopen).
    pub fn new_session(&mut self) {
        self.last_seq = None;
    }

    /// Accounts one frame; returns the frames lost just before it.
    pub fn frame(&mut self, meta: FrameMeta, period_ns: u64) -> u64 {
        let lost = match (self.last_seq, self.last_stamp) {
            (Some(last), _) => u64::from(meta.sequence.wrapping_sub(last).wrapping_sub(1))
                .min(u64::from(u32::MAX / 2)),
            (None, Some(stamp)) if period_ns > 0 && meta.stamp_ns > stamp => {
                let periods = (meta.stamp_ns - stamp + period_ns / 2) / period_ns;
                periods.saturating_sub(1)
            }
            _ => 0,
        };
        self.last_seq = Some(meta.sequence);
        self.last_stamp = Some(meta.stamp_ns);
        self.dropped += lost;
        lost
    }
}

/// Converts `src` (one V4L2 buffer's image bytes) into a loaned slice of
/// `publisher` and sends it: the only pass over the pixels. A buffer that
/// does not convert (a corrupt JPEG) is not sent.
pub fn publish_frame(
    publisher: &FramePublisher,
    format: SourceFormat,
    src: &[u8],
    stride: usize,
    width: u32,
    height: u32,
    header: FrameHeader,
) -> Result<Result<usize, ConvertError>, IpcError> {
    let (w, h) = (width as usize, height as usize);
    let mut loan = publisher.loan(w * h)?;
    *loan.header_mut() = FrameHeader {
        schema_version: SCHEMA_VERSION,
        width,
        height,
        stride: width,
        fourcc: FOURCC_GREY,
        payload_len: (w * h) as u64,
        ..header
    };
    if let Err(e) = to_gray(format, src, stride, w, h, loan.payload_mut()) {
        return Ok(Err(e));
    }
    // SAFETY: to_gray succeeded, so it wrote all w * h bytes.
    let sample = unsafe { loan.assume_init() };
    sample.send().map(Ok)
}

fn timestamp_ns(ts: v4l::Timestamp) -> u64 {
    (ts.sec.max(0) as u64) * 1_000_000_000 + (ts.usec.max(0) as u64) * 1000
}

/// The camera driver: opens, streams, publishes, reopens.
pub struct CameraDriver {
    settings: CaptureSettings,
    publisher: FramePublisher,
    stop: Arc<AtomicBool>,
    drops: DropCounter,
    published: u64,
    corrupt: u64,
}

impl CameraDriver {
    /// A driver publishing on `publisher` (sized for `settings`' gray frames)
    /// until `stop` is set.
    pub fn new(
        settings: CaptureSettings,
        publisher: FramePublisher,
        stop: Arc<AtomicBool>,
    ) -> Self {
        Self {
            settings,
            publisher,
            stop,
            drops: DropCounter::default(),
            published: 0,
            corrupt: 0,
        }
    }

    /// Frames published so far.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// Frames lost so far.
    pub fn dropped(&self) -> u64 {
        self.drops.dropped
    }

    fn sleep(&self, d: Duration) {
        let end = Instant::now() + d;
        while !self.stop.load(Ordering::Relaxed) {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            std::thread::sleep(left.min(Duration::from_millis(50)));
        }
    }

    /// Runs until stopped (`Ok`) or a fatal error (the device will not do
    /// what is asked). A missing, unplugged or stalled device is retried
    /// with backoff forever.
    pub fn run(&mut self) -> Result<(), CameraError> {
        let mut attempt = 0u32;
        let mut last_listing = String::new();
        while !self.stop.load(Ordering::Relaxed) {
            match open_and_negotiate(&self.settings) {
                Ok(n) => {
                    if attempt > 0 {
                        tracing::info!(device = %self.settings.path.display(), attempts = attempt, "device is back");
                    }
                    attempt = 0;
                    match self.stream(n) {
                        Ok(()) => return Ok(()),
                        Err(e) if e.is_fatal() => return Err(e),
                        Err(e) => tracing::warn!(
                            error = %e,
                            published = self.published,
                            dropped = self.drops.dropped,
                            "capture interrupted; reopening"
                        ),
                    }
                }
                Err(e) if e.is_fatal() => return Err(e),
                Err(e) => {
                    let delay = self.settings.reopen_delay(attempt);
                    match &e {
                        CameraError::Missing { available, .. } if *available != last_listing => {
                            tracing::error!(error = %e, retry_s = delay.as_secs_f64(), "camera not found; waiting for it");
                            last_listing = available.clone();
                        }
                        CameraError::Missing { .. } => {
                            tracing::debug!(error = %e, retry_s = delay.as_secs_f64(), "camera still missing")
                        }
                        _ => {
                            tracing::warn!(error = %e, retry_s = delay.as_secs_f64(), "cannot open the camera; retrying")
                        }
                    }
                    self.sleep(delay);
                    attempt = attempt.saturating_add(1);
                }
            }
        }
        Ok(())
    }

    fn stream(&mut self, n: Negotiated) -> Result<(), CameraError> {
        let path = self.settings.path.clone();
        let mut stream =
            MmapStream::with_buffers(&n.device, Type::VideoCapture, self.settings.buffers)
                .map_err(|source| gone_or_io(&path, "VIDIOC_REQBUFS/mmap", source))?;
        // The first frame of a fresh stream may take a while (exposure).
        let first_timeout = self.settings.frame_timeout * 3;
        stream.set_timeout(first_timeout);
        self.drops.new_session();
        let result = self.stream_frames(&mut stream, &n, first_timeout);
        // v4l's stream panics in Drop on an unexpected STREAMOFF/REQBUFS error
        // (it tolerates only ENODEV); a dying USB device can give EIO.
        if std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| drop(stream))).is_err() {
            tracing::warn!(device = %path.display(), "releasing the V4L2 buffers failed");
        }
        result
    }

    fn stream_frames(
        &mut self,
        stream: &mut MmapStream<'_>,
        n: &Negotiated,
        first_timeout: Duration,
    ) -> Result<(), CameraError> {
        let path = self.settings.path.clone();
        let mut timeout = first_timeout;
        let mut last_report = Instant::now();
        while !self.stop.load(Ordering::Relaxed) {
            let (buf, meta) = match CaptureStream::next(stream) {
                Ok(x) => x,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                    return Err(CameraError::Stall { path, timeout });
                }
                Err(e) => return Err(gone_or_io(&path, "VIDIOC_QBUF/DQBUF", e)),
            };
            let stamp_ns = if meta.flags.contains(BufFlags::TIMESTAMP_MONOTONIC) {
                timestamp_ns(meta.timestamp)
            } else {
                layoutd_ipc::monotonic_now_ns()
            };
            let fm = FrameMeta {
                sequence: meta.sequence,
                stamp_ns,
            };
            let lost = self.drops.frame(fm, n.period_ns);
            if lost > 0 {
                tracing::debug!(lost, sequence = fm.sequence, "frames lost");
            }
            let used = match meta.bytesused as usize {
                0 => buf.len(),
                u => u.min(buf.len()),
            };
            let header = FrameHeader {
                device_id: self.settings.device_id,
                sequence: u64::from(fm.sequence),
                stamp_ns,
                dropped_frames: self.drops.dropped,
                ..Default::default()
            };
            match publish_frame(
                &self.publisher,
                n.format,
                &buf[..used],
                n.stride as usize,
                n.width,
                n.height,
                header,
            )? {
                Ok(_) => self.published += 1,
                Err(e) => {
                    self.corrupt += 1;
                    self.drops.dropped += 1;
                    tracing::warn!(error = %e, sequence = fm.sequence, corrupt = self.corrupt, "frame not published");
                }
            }
            if timeout != self.settings.frame_timeout {
                timeout = self.settings.frame_timeout;
                stream.set_timeout(timeout);
            }
            if last_report.elapsed() >= Duration::from_secs(10) {
                last_report = Instant::now();
                tracing::info!(
                    published = self.published,
                    dropped = self.drops.dropped,
                    corrupt = self.corrupt,
                    "camera"
                );
            }
        }
        Ok(())
    }
}

fn gone_or_io(path: &std::path::Path, what: &'static str, source: std::io::Error) -> CameraError {
    match source.raw_os_error() {
        Some(libc::ENODEV) | Some(libc::ENXIO) | Some(libc::EIO) => CameraError::Gone {
            path: path.to_path_buf(),
            source,
        },
        _ => CameraError::Io {
            path: path.to_path_buf(),
            what,
            source,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drops_from_sequence_gaps_and_reopen_gaps() {
        let p = 33_333_333;
        let mut d = DropCounter::default();
        let m = |sequence, k: u64| FrameMeta {
            sequence,
            stamp_ns: 1_000_000_000 + k * p,
        };
        assert_eq!(d.frame(m(0, 0), p), 0);
        assert_eq!(d.frame(m(1, 1), p), 0);
        assert_eq!(d.frame(m(4, 4), p), 2);
        d.new_session();
        // Sequence restarts; 10 periods later: 9 lost (timestamps truncated to us).
        assert_eq!(
            d.frame(
                FrameMeta {
                    sequence: 0,
                    stamp_ns: m(0, 14).stamp_ns - 700
                },
                p
            ),
            9
        );
        assert_eq!(d.frame(m(1, 15), p), 0);
        assert_eq!(d.dropped, 11);
    }
}
