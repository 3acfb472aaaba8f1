//! Publishing a recorded dataset into the same services as the real drivers
//! (`replay-driver`), so the daemon runs unchanged on the paper's data or the
//! simulator's output.
//!
//! - [`dataset`]: the folder layout and loading a keyframe whole.
//! - [`mcap`]: a recording (`layoutctl record`) instead of a folder.
//! - [`lockstep`]: the ack protocol for deterministic runs (in `layoutd-ipc`,
//!   which the daemon shares).
//!
//! Keyframe N is published as a scan and a gray frame, both with
//! `sequence = N` (plus `lap * last N` when looping) and the same
//! CLOCK_MONOTONIC stamp. Stamps are spaced by the configured keyframe
//! interval: in real-time pacing they are the scheduled publish times
//! (interval / speed apart); in lockstep they are a virtual clock that starts
//! at the replay's start and advances by the interval per keyframe, so
//! time-based logic downstream sees the recorded spacing however fast the
//! consumer is. The robot of the paper's data stops at every keyframe, so a
//! scan is stamped as one instant (start = end, sample offsets 0).

pub mod dataset;
pub mod mcap;
pub use layoutd_ipc::lockstep;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use image::GrayImage;
use layoutd_config::OnMalformed;
use layoutd_ipc::transport::{FrameGeometry, FramePublisher, Ipc, IpcError, ScanPublisher};
use layoutd_ipc::{
    monotonic_now_ns, FrameHeader, LidarSample, ScanHeader, ScanMode, FOURCC_GREY,
    SAMPLE_FLAG_NO_RETURN, SAMPLE_FLAG_SYNC, SCHEMA_VERSION,
};
use thiserror::Error;

pub use dataset::{load_keyframe, Dataset, Keyframe, KeyframeFiles};
pub use lockstep::{ack_service_name, AckWait, AckWaiter, Acker, LockstepError, ReplayAck};

/// Replay failures.
#[derive(Debug, Error)]
pub enum ReplayError {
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
    /// Publishing failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The lockstep service failed.
    #[error(transparent)]
    Lockstep(#[from] LockstepError),
    /// No consumer in lockstep.
    #[error("lockstep: no consumer acknowledged keyframe {sequence} within {} s (is layoutd running with lockstep?)", timeout.as_secs_f64())]
    NoAck {
        /// Keyframe waited for.
        sequence: u64,
        /// Time waited.
        timeout: Duration,
    },
}

/// How to pace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// Real time scaled by `speed`.
    RealTime {
        /// Times real time, > 0.
        speed: f64,
    },
    /// Wait for the consumer's ack of each keyframe.
    Lockstep {
        /// Give up (error) when no ack comes for this long.
        timeout: Duration,
    },
}

/// What the replay does.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplaySettings {
    /// Dataset folder.
    pub dataset: PathBuf,
    /// Pacing.
    pub pacing: Pacing,
    /// Recorded time between keyframes.
    pub interval: Duration,
    /// Malformed files: skip the keyframe or stop.
    pub on_malformed: OnMalformed,
    /// Start over at the end.
    pub looping: bool,
    /// Scan and frame `device_id`.
    pub device_id: u32,
}

/// What a replay did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplaySummary {
    /// Keyframes published (scan + frame).
    pub published: u64,
    /// Keyframes skipped as malformed.
    pub skipped: u64,
}

/// Writes one scan into a loan of `publisher`.
pub fn publish_scan(
    publisher: &ScanPublisher,
    kf: &Keyframe,
    sequence: u64,
    stamp_ns: u64,
    device_id: u32,
) -> Result<usize, IpcError> {
    let mut loan = publisher.loan(kf.returns.len())?;
    *loan.header_mut() = ScanHeader {
        schema_version: SCHEMA_VERSION,
        device_id,
        sequence,
        stamp_start_ns: stamp_ns,
        stamp_end_ns: stamp_ns,
        sample_count: kf.returns.len() as u32,
        scan_mode: ScanMode::Replay as u32,
        lost_samples: 0,
        _reserved: 0,
    };
    loan.write_from_fn(|i| {
        let r = kf.returns[i];
        let mut flags = if i == 0 { SAMPLE_FLAG_SYNC } else { 0 };
        if r.range <= 0.0 {
            flags |= SAMPLE_FLAG_NO_RETURN;
        }
        LidarSample {
            angle_rad: r.angle as f32,
            range_m: r.range as f32,
            offset_ns: 0,
            quality: r.quality,
            flags,
            _reserved: 0,
        }
    })
    .send()
}

/// Writes one gray image into a loan of `publisher`.
pub fn publish_gray(
    publisher: &FramePublisher,
    image: &GrayImage,
    sequence: u64,
    stamp_ns: u64,
    device_id: u32,
) -> Result<usize, IpcError> {
    let (w, h) = image.dimensions();
    let n = w as usize * h as usize;
    let mut loan = publisher.loan(n)?;
    *loan.header_mut() = FrameHeader {
        schema_version: SCHEMA_VERSION,
        device_id,
        sequence,
        stamp_ns,
        width: w,
        height: h,
        stride: w,
        fourcc: FOURCC_GREY,
        dropped_frames: 0,
        payload_len: n as u64,
    };
    loan.write_from_slice(image.as_raw()).send()
}

/// Replays a dataset.
pub struct Replayer<'i> {
    ipc: &'i Ipc,
    settings: ReplaySettings,
    stop: Arc<AtomicBool>,
}

impl<'i> Replayer<'i> {
    /// A replayer publishing through `ipc` until done or `stop` is set.
    pub fn new(ipc: &'i Ipc, settings: ReplaySettings, stop: Arc<AtomicBool>) -> Self {
        Self {
            ipc,
            settings,
            stop,
        }
    }

    fn sleep_until(&self, t: Instant) {
        while !self.stop.load(Ordering::Relaxed) {
            let left = t.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return;
            }
            std::thread::sleep(left.min(Duration::from_millis(50)));
        }
    }

    /// Runs the replay.
    pub fn run(&self) -> Result<ReplaySummary, ReplayError> {
        let s = &self.settings;
        if s.dataset
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
            && s.dataset.is_file()
        {
            return self.run_recording();
        }
        let ds = Dataset::open(&s.dataset)?;
        let last_index = ds.keyframes.last().map_or(0, |k| k.index);
        tracing::info!(
            dataset = %ds.dir.display(),
            keyframes = ds.keyframes.len(),
            poses = ?ds.poses,
            pacing = ?s.pacing,
            "replay starting"
        );
        let scans = self.ipc.scan_publisher()?;
        let mut frames: Option<(FramePublisher, (u32, u32))> = None;
        let mut acks = match s.pacing {
            Pacing::Lockstep { timeout } => {
                let w = AckWaiter::open(self.ipc)?;
                tracing::info!(service = %ack_service_name(self.ipc.root()), "lockstep: waiting for a consumer");
                while !w.wait_for_consumer(Duration::from_secs(5)) {
                    if self.stop.load(Ordering::Relaxed) {
                        return Ok(ReplaySummary::default());
                    }
                    tracing::warn!(
                        timeout_s = timeout.as_secs_f64(),
                        "lockstep: still no consumer on the ack service"
                    );
                }
                Some(w)
            }
            Pacing::RealTime { .. } => None,
        };
        let start_ns = monotonic_now_ns();
        let start = Instant::now();
        let mut summary = ReplaySummary::default();
        let mut k: u64 = 0;
        let mut lap: u64 = 0;
        loop {
            for files in &ds.keyframes {
                if self.stop.load(Ordering::Relaxed) {
                    return Ok(summary);
                }
                let kf = match load_keyframe(files).and_then(|kf| match &frames {
                    Some((_, size)) if kf.image.dimensions() != *size => {
                        Err(ReplayError::Malformed {
                            path: files.image.clone().unwrap_or_default(),
                            line: None,
                            message: format!(
                                "{}x{} image, the replay's frames are {}x{}",
                                kf.image.width(),
                                kf.image.height(),
                                size.0,
                                size.1
                            ),
                        })
                    }
                    _ => Ok(kf),
                }) {
                    Ok(kf) => kf,
                    Err(e) => match s.on_malformed {
                        OnMalformed::Skip => {
                            tracing::error!(error = %e, keyframe = files.index, "malformed keyframe skipped");
                            summary.skipped += 1;
                            continue;
                        }
                        OnMalformed::Stop => return Err(e),
                    },
                };
                if frames.is_none() {
                    let (w, h) = kf.image.dimensions();
                    let p = self.ipc.frame_publisher(FrameGeometry {
                        width: w,
                        height: h,
                        bytes_per_pixel: 1,
                    })?;
                    frames = Some((p, (w, h)));
                }
                let sequence = lap * last_index + kf.index;
                let interval_ns = s.interval.as_nanos() as u64;
                let stamp = match s.pacing {
                    Pacing::RealTime { speed } => {
                        let due =
                            Duration::from_secs_f64(s.interval.as_secs_f64() * k as f64 / speed);
                        self.sleep_until(start + due);
                        if self.stop.load(Ordering::Relaxed) {
                            return Ok(summary);
                        }
                        start_ns + due.as_nanos() as u64
                    }
                    Pacing::Lockstep { .. } => start_ns + k * interval_ns,
                };
                publish_scan(&scans, &kf, sequence, stamp, s.device_id)?;
                if let Some((fp, _)) = &frames {
                    publish_gray(fp, &kf.image, sequence, stamp, s.device_id)?;
                }
                summary.published += 1;
                k += 1;
                if let (Some(w), Pacing::Lockstep { timeout }) = (acks.as_mut(), s.pacing) {
                    let deadline = Instant::now() + timeout;
                    while w.wait_for(sequence, Duration::from_millis(200))? == AckWait::TimedOut {
                        if self.stop.load(Ordering::Relaxed) {
                            return Ok(summary);
                        }
                        if Instant::now() >= deadline {
                            return Err(ReplayError::NoAck { sequence, timeout });
                        }
                    }
                }
                if summary.published % 50 == 0 {
                    tracing::info!(
                        published = summary.published,
                        skipped = summary.skipped,
                        "replay"
                    );
                }
            }
            if !s.looping {
                break;
            }
            lap += 1;
        }
        tracing::info!(
            published = summary.published,
            skipped = summary.skipped,
            "replay done"
        );
        Ok(summary)
    }
}
