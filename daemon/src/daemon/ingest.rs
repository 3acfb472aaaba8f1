//! The ingest thread: sleeps in one WaitSet on the scan and frame services
//! (no busy waiting; a 100 ms timeout bounds the reaction to a stop or a
//! reload), runs the pipeline's scan stage ([`ScanStage`]: the LiDAR
//! odometry and the keyframe selection) on every revolution, and pairs each
//! keyframe scan with the frame nearest in time.
//!
//! Frames are read in place in shared memory. At most two are borrowed at a
//! time (the frame service's `subscriber_borrowed`): the newest, and the one
//! being received. A frame that is not a keyframe's is released as soon as a
//! newer one arrives, so the camera driver never runs out of chunks; only a
//! keyframe's frame is copied out (and then released at once), because the
//! engine works on it for tens of milliseconds on another thread.
//!
//! A keyframe scan's stamp is the middle of its revolution. When the newest
//! frame is older than that, a newer one may still come that is nearer: the
//! keyframe waits for it (at most the pairing tolerance), then takes the
//! nearer of the two.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, TrySendError};
use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use layoutd_config::Config;
use layoutd_dataset::Return;
use layoutd_fusion::engine::EngineError;
use layoutd_fusion::pipeline::{Keyframe, ScanStage};
use layoutd_ipc::transport::{FrameSubscriber, Ipc, IpcOptions, Sample};
use layoutd_ipc::{FrameHeader, FOURCC_GREY, FOURCC_YUYV};

use super::convert::returns_from_samples;
use super::frame_pool::FramePool;
use super::lockstep::LockstepAcks;
use super::shared::Shared;
use super::{DaemonError, NotReady};
use crate::keyframe::FramePairer;

/// Wake at least this often to check the stop flag and reloads.
const TICK: Duration = Duration::from_millis(100);

/// A camera frame copied out of shared memory, 8-bit gray, rows packed.
#[derive(Debug, Clone)]
pub struct OwnedFrame {
    /// Capture stamp, ns.
    pub stamp_ns: u64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height` gray pixels.
    pub pixels: Vec<u8>,
}

/// A keyframe candidate for the engine thread.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// The scan's header `sequence` (acknowledged in lockstep once processed).
    pub sequence: u64,
    /// The keyframe scan (stamped with the middle of its revolution).
    pub keyframe: Keyframe,
    /// The paired frame; `None` when no frame was within the tolerance
    /// (camera stale): the engine thread then publishes a LiDAR-only pose.
    pub frame: Option<OwnedFrame>,
    /// When the ingest thread took the scan out of shared memory: where the
    /// keyframe's latency starts on this side of the scan service.
    pub received: Instant,
    /// When it was handed to the engine (paired, its frame copied).
    pub queued: Instant,
}

/// What the ingest thread needs.
pub struct IngestSetup {
    /// Service root.
    pub root: String,
    /// iceoryx2 config file.
    pub iceoryx2_config: Option<std::path::PathBuf>,
    /// The config at start.
    pub config: Config,
    /// The pipeline's scan stage.
    pub scans: ScanStage,
    /// Shared counters and flags.
    pub shared: Arc<Shared>,
    /// Candidates to the engine.
    pub candidates: Sender<Candidate>,
    /// The same channel's receiving end, to drop the oldest when it is full.
    pub candidates_oldest: Receiver<Candidate>,
    /// Live config reloads.
    pub reloads: Receiver<Config>,
    /// The keyframe frame buffers (the engine hands them back).
    pub frame_pool: FramePool,
}

type FrameSample = Sample<layoutd_ipc::transport::IpcService, [u8], FrameHeader>;

struct Pending {
    candidate: Candidate,
    deadline: Instant,
}

struct Ingest {
    shared: Arc<Shared>,
    tx: Sender<Candidate>,
    oldest: Receiver<Candidate>,
    tracker: ScanStage,
    pairer: FramePairer<FrameSample>,
    tolerance: Duration,
    stale_timeout: Duration,
    pending: Option<Pending>,
    returns: Vec<Return>,
    odometry_failures: u64,
    warned_format: bool,
    /// Lockstep replay: acks of the scans that are not keyframes.
    acks: LockstepAcks,
    frame_pool: FramePool,
    /// The frame size the pool was filled for (bytes).
    pool_frame_len: usize,
}

/// Runs the ingest thread until a stop is requested. `ready` gets `Ok` once
/// the subscribers exist.
pub fn run(setup: IngestSetup, ready: Sender<Result<(), NotReady>>) -> Result<(), DaemonError> {
    // The pose path: scan ingest and ICP.
    super::sched::pose_thread("ingest", setup.config.daemon.scheduling.pose_priority);
    let opened = (|| {
        let ipc = Ipc::open_with(
            &setup.root,
            &IpcOptions::new("layoutd-ingest").iceoryx2_config(setup.iceoryx2_config.as_deref()),
        )?;
        let scans = ipc.scan_subscriber()?;
        let frames = ipc.frame_subscriber()?;
        let waitset = ipc.waitset()?;
        Ok::<_, layoutd_ipc::transport::IpcError>((ipc, scans, frames, waitset))
    })();
    let (ipc, scans, frames, waitset) = match opened {
        Ok(o) => o,
        Err(e) => {
            let e = Arc::new(e);
            let _ = ready.send(Err(NotReady::Ipc(e.clone())));
            return Err(DaemonError::Ipc(e));
        }
    };
    // After the subscribers: a lockstep replay starts once this exists.
    let mut acks = LockstepAcks::new(setup.config.replay.lockstep);
    if let Err(e) = acks.open(&ipc) {
        let reason = NotReady::Lockstep(Arc::new(e));
        let _ = ready.send(Err(reason.clone()));
        return Err(DaemonError::Setup {
            name: "ingest",
            reason,
        });
    }
    let _ = ready.send(Ok(()));
    let wait_err =
        |e: String| DaemonError::from(layoutd_ipc::transport::IpcError::Wait { reason: e });
    let scan_guard = waitset
        .attach_notification(scans.listener())
        .map_err(|e| wait_err(format!("attach scan listener: {e:?}")))?;
    let frame_guard = waitset
        .attach_notification(frames.listener())
        .map_err(|e| wait_err(format!("attach frame listener: {e:?}")))?;

    let cfg = &setup.config;
    let tolerance = cfg.daemon.pairing.tolerance();
    let mut ing = Ingest {
        shared: setup.shared.clone(),
        tx: setup.candidates.clone(),
        oldest: setup.candidates_oldest.clone(),
        tracker: setup.scans,
        // Two borrowed frames at most (see the module doc).
        pairer: FramePairer::new(tolerance.as_nanos() as u64, 2),
        tolerance,
        stale_timeout: cfg.daemon.stale_sensor_timeout(),
        pending: None,
        returns: Vec::with_capacity(2048),
        odometry_failures: 0,
        warned_format: false,
        acks,
        frame_pool: setup.frame_pool.clone(),
        pool_frame_len: 0,
    };

    while !ing.shared.stopping() {
        ing.shared.ingest_beat();
        while let Ok(c) = setup.reloads.try_recv() {
            ing.reload(&c);
        }
        let timeout = match &ing.pending {
            Some(p) => p
                .deadline
                .saturating_duration_since(Instant::now())
                .min(TICK),
            None => TICK,
        };
        let result = waitset
            .wait_and_process_once_with_timeout(|_id| CallbackProgression::Continue, timeout)
            .map_err(|e| wait_err(format!("{e:?}")))?;
        if matches!(result, WaitSetRunResult::TerminationRequest) {
            break;
        }
        let _ = (&scan_guard, &frame_guard);
        scans.take_announcements()?;
        frames.take_announcements()?;
        // Frames first: a keyframe scan then finds the newest frame.
        ing.drain_frames(&frames)?;
        while let Some(sample) = scans.receive()? {
            ing.shared.scan_arrived();
            let h = *sample.user_header();
            let n = (h.sample_count as usize).min(sample.payload().len());
            let received = Instant::now();
            returns_from_samples(&sample.payload()[..n], &mut ing.returns);
            drop(sample);
            let stamp = h.stamp_start_ns / 2 + h.stamp_end_ns / 2;
            if !ing.on_scan(stamp, h.sequence, received) {
                // Not a keyframe: done with it (a keyframe is acked by the engine).
                ing.acks.ack(&ipc, h.sequence);
            }
        }
        ing.expire_pending();
    }
    // A keyframe still waiting for its frame goes to the engine as it is.
    if let Some(p) = ing.pending.take() {
        ing.resolve(p.candidate);
    }
    tracing::debug!("ingest thread stopped");
    Ok(())
}

impl Ingest {
    fn reload(&mut self, c: &Config) {
        self.tolerance = c.daemon.pairing.tolerance();
        self.pairer.set_tolerance(self.tolerance.as_nanos() as u64);
        self.stale_timeout = c.daemon.stale_sensor_timeout();
        self.tracker
            .set_keyframe_thresholds(c.daemon.keyframe.distance_m, c.daemon.keyframe.rotation_rad);
    }

    fn drain_frames(&mut self, frames: &FrameSubscriber) -> Result<(), DaemonError> {
        loop {
            // Keep one frame before receiving another: at most two borrowed.
            drop(self.pairer.retain_newest(1));
            let Some(sample) = frames.receive()? else {
                return Ok(());
            };
            self.shared.frame_arrived();
            let stamp = sample.user_header().stamp_ns;
            drop(self.pairer.push(stamp, sample));
            if let Some(p) = self.pending.take() {
                if stamp >= p.candidate.keyframe.stamp_ns {
                    // The frame after the scan is here: the nearest is one of the two held.
                    self.resolve(p.candidate);
                } else {
                    self.pending = Some(p);
                }
            }
        }
    }

    /// Runs the odometry on a scan; true when it became a keyframe candidate.
    fn on_scan(&mut self, stamp_ns: u64, sequence: u64, received: Instant) -> bool {
        let keyframe = match self.tracker.track(&self.returns, stamp_ns) {
            Ok(Some(k)) => k,
            Ok(None) => return false,
            Err(e) => {
                self.odometry_failures += 1;
                log_odometry_failure(&e, self.odometry_failures);
                return false;
            }
        };
        if let Some(p) = self.pending.take() {
            self.resolve(p.candidate);
        }
        let candidate = Candidate {
            sequence,
            keyframe,
            frame: None,
            received,
            queued: received,
        };
        let newest_after = self.pairer.newest_stamp().is_some_and(|s| s >= stamp_ns);
        // A lockstep replay publishes each scan's frame right after it, the
        // first one included: always wait for it (at most the tolerance).
        let camera_alive = self.acks.enabled() || self.shared.frame_age() < self.stale_timeout;
        if newest_after || !camera_alive {
            self.resolve(candidate);
        } else {
            self.pending = Some(Pending {
                candidate,
                deadline: Instant::now() + self.tolerance,
            });
        }
        true
    }

    fn expire_pending(&mut self) {
        if self
            .pending
            .as_ref()
            .is_some_and(|p| Instant::now() >= p.deadline)
        {
            if let Some(p) = self.pending.take() {
                self.resolve(p.candidate);
            }
        }
    }

    /// Pairs the candidate with the nearest held frame (copied out, then
    /// released) and hands it to the engine.
    fn resolve(&mut self, mut candidate: Candidate) {
        if let Some((stamp, sample)) = self.pairer.take_nearest(candidate.keyframe.stamp_ns) {
            candidate.frame = self.copy_frame(stamp, &sample);
        }
        if candidate.frame.is_none() {
            self.shared
                .unpaired_keyframes
                .fetch_add(1, Ordering::Relaxed);
        }
        candidate.queued = Instant::now();
        self.send(candidate);
    }

    fn copy_frame(&mut self, stamp_ns: u64, sample: &FrameSample) -> Option<OwnedFrame> {
        let h = sample.user_header();
        let (w, ht, stride) = (h.width as usize, h.height as usize, h.stride as usize);
        let data = sample.payload();
        let bpp = match h.fourcc {
            FOURCC_GREY => 1,
            FOURCC_YUYV => 2,
            other => {
                if !self.warned_format {
                    self.warned_format = true;
                    tracing::warn!(
                        fourcc = %String::from_utf8_lossy(&other.to_le_bytes()),
                        "frames are not GREY or YUYV: keyframes go on without images"
                    );
                }
                return None;
            }
        };
        if w == 0 || ht == 0 || stride < w * bpp || data.len() < stride * (ht - 1) + w * bpp {
            tracing::warn!(
                width = w,
                height = ht,
                stride,
                bytes = data.len(),
                "frame header does not match its payload; frame ignored"
            );
            return None;
        }
        if self.pool_frame_len != w * ht {
            // The first frame (or a new size): the pool's buffers now.
            self.pool_frame_len = w * ht;
            self.frame_pool.prefill(w * ht);
            tracing::debug!(
                buffers = self.frame_pool.capacity(),
                bytes = w * ht,
                "keyframe frame buffers allocated"
            );
        }
        let mut pixels = self.frame_pool.take(w * ht);
        for row in data.chunks(stride).take(ht) {
            if bpp == 1 {
                pixels.extend_from_slice(&row[..w]);
            } else {
                // YUYV: the luma is every other byte.
                pixels.extend(row[..2 * w].iter().step_by(2));
            }
        }
        Some(OwnedFrame {
            stamp_ns,
            width: h.width,
            height: h.height,
            pixels,
        })
    }

    /// Sends without blocking; when the engine is behind, the oldest waiting
    /// candidate is dropped and counted.
    fn send(&mut self, candidate: Candidate) {
        let pool = &self.frame_pool;
        let recycle = |c: Candidate| {
            if let Some(f) = c.frame {
                pool.give(f.pixels);
            }
        };
        if send_dropping_oldest(&self.tx, &self.oldest, candidate, recycle) {
            let n = self
                .shared
                .dropped_keyframes
                .fetch_add(1, Ordering::Relaxed)
                + 1;
            tracing::warn!(
                dropped_total = n,
                "engine behind: dropped the oldest keyframe candidate"
            );
        }
    }
}

/// Sends `item` on a bounded channel without blocking: when it is full, the
/// oldest queued item (taken through `oldest`, a receiver of the same
/// channel) makes room and goes to `on_drop`. Returns true when an item was
/// dropped.
pub fn send_dropping_oldest<T>(
    tx: &Sender<T>,
    oldest: &Receiver<T>,
    item: T,
    mut on_drop: impl FnMut(T),
) -> bool {
    let mut item = item;
    let mut dropped = false;
    loop {
        match tx.try_send(item) {
            Ok(()) | Err(TrySendError::Disconnected(_)) => return dropped,
            Err(TrySendError::Full(back)) => {
                if let Ok(old) = oldest.try_recv() {
                    on_drop(old);
                    dropped = true;
                }
                item = back;
            }
        }
    }
}

fn log_odometry_failure(e: &EngineError, n: u64) {
    // The first few, then every hundredth: a blocked LiDAR must not flood the journal.
    if n <= 3 || n.is_multiple_of(100) {
        tracing::warn!(failures = n, "scan not registered: {e}");
    } else {
        tracing::debug!(failures = n, "scan not registered: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_drops_its_oldest() {
        let (tx, rx) = crossbeam_channel::bounded(2);
        let mut gone = Vec::new();
        assert!(!send_dropping_oldest(&tx, &rx, 1, |x| gone.push(x)));
        assert!(!send_dropping_oldest(&tx, &rx, 2, |x| gone.push(x)));
        assert!(send_dropping_oldest(&tx, &rx, 3, |x| gone.push(x)));
        assert!(send_dropping_oldest(&tx, &rx, 4, |x| gone.push(x)));
        assert_eq!(rx.try_iter().collect::<Vec<_>>(), vec![3, 4]);
        // What made room was handed back (its frame buffer is recycled).
        assert_eq!(gone, vec![1, 2]);
    }
}
