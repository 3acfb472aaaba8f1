//! What the daemon's threads share: counters, heartbeats and sensor arrival
//! times as atomics (no locks on the hot paths), and the stop flag.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Shared by every thread of one daemon.
#[derive(Debug)]
pub struct Shared {
    /// Set on SIGTERM/SIGINT (by signal-hook directly, and by the main loop):
    /// every waiting loop checks it between short waits.
    pub stop: Arc<AtomicBool>,
    /// Keyframe candidates dropped because the engine fell behind.
    pub dropped_keyframes: AtomicU64,
    /// Keyframe scans that found no frame within the pairing tolerance.
    pub unpaired_keyframes: AtomicU64,
    start: Instant,
    last_scan_ns: AtomicU64,
    last_frame_ns: AtomicU64,
    ingest_beat_ns: AtomicU64,
    engine_beat_ns: AtomicU64,
}

/// "Never" for the arrival times.
const NEVER: u64 = u64::MAX;

impl Shared {
    /// Fresh state; `stop` is the flag the signal handlers set.
    pub fn new(stop: Arc<AtomicBool>) -> Self {
        Self {
            stop,
            dropped_keyframes: AtomicU64::new(0),
            unpaired_keyframes: AtomicU64::new(0),
            start: Instant::now(),
            last_scan_ns: AtomicU64::new(NEVER),
            last_frame_ns: AtomicU64::new(NEVER),
            ingest_beat_ns: AtomicU64::new(0),
            engine_beat_ns: AtomicU64::new(0),
        }
    }

    fn now_ns(&self) -> u64 {
        self.start.elapsed().as_nanos() as u64
    }

    /// True once a stop was requested.
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Requests a stop.
    pub fn request_stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// A scan arrived now.
    pub fn scan_arrived(&self) {
        self.last_scan_ns.store(self.now_ns(), Ordering::Relaxed);
    }

    /// A frame arrived now.
    pub fn frame_arrived(&self) {
        self.last_frame_ns.store(self.now_ns(), Ordering::Relaxed);
    }

    fn age(&self, at: &AtomicU64) -> Duration {
        let t = at.load(Ordering::Relaxed);
        // Before the first message, count from the daemon's start: a sensor
        // that never published is stale after the timeout too.
        let t = if t == NEVER { 0 } else { t };
        Duration::from_nanos(self.now_ns().saturating_sub(t))
    }

    /// Time since the last scan (or since the start, before the first one).
    pub fn scan_age(&self) -> Duration {
        self.age(&self.last_scan_ns)
    }

    /// Time since the last frame (or since the start, before the first one).
    pub fn frame_age(&self) -> Duration {
        self.age(&self.last_frame_ns)
    }

    /// The ingest loop is alive.
    pub fn ingest_beat(&self) {
        self.ingest_beat_ns.store(self.now_ns(), Ordering::Relaxed);
    }

    /// The engine loop is alive (between keyframes, or finished one).
    pub fn engine_beat(&self) {
        self.engine_beat_ns.store(self.now_ns(), Ordering::Relaxed);
    }

    /// The longer of the two loops' silences: the watchdog stops pinging when
    /// it exceeds the stall limit, so systemd restarts a hung daemon.
    pub fn worst_silence(&self) -> Duration {
        self.age(&self.ingest_beat_ns)
            .max(self.age(&self.engine_beat_ns))
    }
}
