//! Replaying a recording (`layoutctl record`, an `.mcap` file): the
//! recorded scans and frames, byte for byte, at their recorded timing.
//!
//! The raw channels (`/layoutd/scan`, `/layoutd/frame`) are published in
//! stamp order ([`layoutd_record::SensorStream`]) with their recorded
//! headers and payloads; only the stamps are moved onto this machine's
//! clock, by one shift per message that keeps every recorded interval
//! (`--speed X` divides them; the samples' offsets inside a revolution are
//! kept as recorded). Sequence numbers are the recorded ones (plus a lap's
//! span when looping), so `lockstep` acks name the recorded scans.
//!
//! Lockstep: a scan is published once the consumer acked the previous one,
//! and the frames recorded between two scans go out before that wait, as
//! the drivers published them; the daemon pairs a keyframe scan with the
//! frame nearest in time, so it sees what it saw live.

use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use layoutd_ipc::transport::{FrameGeometry, FramePublisher, ScanPublisher};
use layoutd_ipc::{
    monotonic_now_ns, FrameHeader, LidarSample, ScanHeader, FOURCC_RGB3, FOURCC_YUYV,
};
use layoutd_record::{End, Message, RecordingReader, SensorStream};

use super::{ack_service_name, AckWait, AckWaiter, Pacing, ReplayError, ReplaySummary, Replayer};

fn recording_error(path: &Path, e: impl std::fmt::Display) -> ReplayError {
    ReplayError::Dataset {
        dir: path.to_path_buf(),
        reason: format!("recording: {e}"),
    }
}

fn shifted(stamp: u64, shift: i128) -> u64 {
    (i128::from(stamp) + shift).clamp(0, i128::from(u64::MAX)) as u64
}

/// Publishes one recorded scan with its stamps moved by `shift`.
pub fn publish_recorded_scan(
    publisher: &ScanPublisher,
    header: &ScanHeader,
    samples: &[LidarSample],
    sequence: u64,
    shift: i128,
) -> Result<usize, layoutd_ipc::transport::IpcError> {
    let mut loan = publisher.loan(samples.len())?;
    *loan.header_mut() = ScanHeader {
        sequence,
        stamp_start_ns: shifted(header.stamp_start_ns, shift),
        stamp_end_ns: shifted(header.stamp_end_ns, shift),
        sample_count: samples.len() as u32,
        ..*header
    };
    loan.write_from_fn(|i| samples[i]).send()
}

/// Publishes one recorded frame with its stamp moved by `shift`.
pub fn publish_recorded_frame(
    publisher: &FramePublisher,
    header: &FrameHeader,
    pixels: &[u8],
    sequence: u64,
    shift: i128,
) -> Result<usize, layoutd_ipc::transport::IpcError> {
    let loan = publisher.loan(pixels.len())?;
    let mut loan = loan;
    *loan.header_mut() = FrameHeader {
        sequence,
        stamp_ns: shifted(header.stamp_ns, shift),
        payload_len: pixels.len() as u64,
        ..*header
    };
    loan.write_from_slice(pixels).send()
}

fn geometry(h: &FrameHeader, len: usize) -> FrameGeometry {
    let bpp = match h.fourcc {
        FOURCC_YUYV => 2,
        FOURCC_RGB3 => 3,
        _ => 1,
    };
    // Room for the payload as recorded (a stride wider than the row).
    let rows = h.height.max(1);
    let width = (len as u64).div_ceil(u64::from(rows) * u64::from(bpp)) as u32;
    FrameGeometry {
        width: width.max(h.width),
        height: rows,
        bytes_per_pixel: bpp,
    }
}

impl Replayer<'_> {
    /// Replays a recording (see the module doc).
    pub(super) fn run_recording(&self) -> Result<ReplaySummary, ReplayError> {
        let s = &self.settings;
        let path = s.dataset.as_path();
        let scans = self.ipc.scan_publisher()?;
        let mut frames: Option<(FramePublisher, FrameGeometry)> = None;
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
        let mut summary = ReplaySummary::default();
        let start_ns = monotonic_now_ns();
        let start = Instant::now();
        let mut lap_base_ns: u64 = 0;
        let mut lap: u64 = 0;
        let mut span = (0u64, 0u64); // sequence span of a lap (scans, frames)
                                     // The scan whose ack the next scan waits for.
        let mut unacked: Option<u64> = None;
        let wait_ack = |acks: &mut Option<AckWaiter>, seq: u64| -> Result<bool, ReplayError> {
            if let (Some(w), Pacing::Lockstep { timeout }) = (acks.as_mut(), s.pacing) {
                let deadline = Instant::now() + timeout;
                while w.wait_for(seq, Duration::from_millis(200))? == AckWait::TimedOut {
                    if self.stop.load(Ordering::Relaxed) {
                        return Ok(false);
                    }
                    if Instant::now() >= deadline {
                        return Err(ReplayError::NoAck {
                            sequence: seq,
                            timeout,
                        });
                    }
                }
            }
            Ok(true)
        };
        loop {
            let reader = RecordingReader::open(path).map_err(|e| recording_error(path, e))?;
            let mut stream = SensorStream::new(reader);
            let mut t0: Option<u64> = None;
            let mut last_rel = 0u64;
            let (mut max_scan_seq, mut max_frame_seq) = (0u64, 0u64);
            tracing::info!(recording = %path.display(), pacing = ?s.pacing, lap, "replay starting");
            while let Some(rec) = stream.next_sensor().map_err(|e| recording_error(path, e))? {
                if self.stop.load(Ordering::Relaxed) {
                    return Ok(summary);
                }
                let stamp = rec.message.stamp_ns();
                let first = *t0.get_or_insert(stamp);
                let rel = stamp.saturating_sub(first);
                last_rel = last_rel.max(rel);
                let new_stamp = match s.pacing {
                    Pacing::RealTime { speed } => {
                        let due = Duration::from_secs_f64((lap_base_ns + rel) as f64 / 1e9 / speed);
                        self.sleep_until(start + due);
                        if self.stop.load(Ordering::Relaxed) {
                            return Ok(summary);
                        }
                        start_ns + due.as_nanos() as u64
                    }
                    Pacing::Lockstep { .. } => start_ns + lap_base_ns + rel,
                };
                let shift = i128::from(new_stamp) - i128::from(stamp);
                match &rec.message {
                    Message::Scan { header, samples } => {
                        if let Some(prev) = unacked.take() {
                            if !wait_ack(&mut acks, prev)? {
                                return Ok(summary);
                            }
                        }
                        let seq = header.sequence + lap * span.0;
                        max_scan_seq = max_scan_seq.max(header.sequence);
                        publish_recorded_scan(&scans, header, samples, seq, shift)?;
                        summary.published += 1;
                        unacked = Some(seq);
                    }
                    Message::Frame { header, pixels } => {
                        let g = geometry(header, pixels.len());
                        let fits = frames
                            .as_ref()
                            .is_some_and(|(_, have)| have.frame_bytes() >= pixels.len());
                        if !fits {
                            if frames.is_some() {
                                tracing::warn!(
                                    width = header.width,
                                    height = header.height,
                                    "a larger frame: the frame service is created anew"
                                );
                            }
                            frames = Some((self.ipc.frame_publisher(g)?, g));
                        }
                        let seq = header.sequence + lap * span.1;
                        max_frame_seq = max_frame_seq.max(header.sequence);
                        if let Some((fp, _)) = &frames {
                            publish_recorded_frame(fp, header, pixels, seq, shift)?;
                        }
                    }
                    _ => {}
                }
                if summary.published > 0 && summary.published % 200 == 0 {
                    tracing::info!(published = summary.published, "replay");
                }
            }
            if let End::Truncated {
                at_byte,
                file_len,
                reason,
            } = stream.reader().end()
            {
                tracing::warn!(
                    "{}: cut after byte {at_byte} of {file_len} ({reason}): replayed what was complete",
                    path.display()
                );
            }
            if !s.looping || t0.is_none() {
                break;
            }
            lap += 1;
            span = (max_scan_seq + 1, max_frame_seq + 1);
            // The next lap one recorded second after this one's end.
            lap_base_ns += last_rel + 1_000_000_000;
        }
        if let Some(prev) = unacked.take() {
            wait_ack(&mut acks, prev)?;
        }
        tracing::info!(published = summary.published, "replay done");
        Ok(summary)
    }
}
