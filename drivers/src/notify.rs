//! systemd readiness and watchdog for the driver processes (`Type=notify`,
//! `WatchdogSec=` in their units).
//!
//! READY=1 is sent once the driver's publisher exists. The watchdog is pinged
//! from a small thread at half the interval while the driver's main loop has
//! beaten within the interval plus a grace (its longest legitimate silence,
//! e.g. the reconnect backoff): a driver stuck in its loop stops pinging and
//! systemd restarts it, while a driver waiting out a USB unplug keeps beating
//! (its reconnect attempts count) and is left alone. Outside systemd (no
//! NOTIFY_SOCKET) all of this does nothing.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Handle the driver's loop beats through.
#[derive(Debug, Clone)]
pub struct Notifier {
    start: Instant,
    last_beat_ms: Arc<AtomicU64>,
}

impl Notifier {
    /// Tells systemd the driver is ready and starts the watchdog thread if
    /// systemd asked for one. `grace`: how long the loop may be silent on
    /// top of the watchdog interval (`Duration::MAX`: liveness only).
    pub fn ready(grace: Duration) -> Self {
        let n = Notifier {
            start: Instant::now(),
            last_beat_ms: Arc::new(AtomicU64::new(0)),
        };
        if let Err(e) = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]) {
            tracing::debug!("sd_notify READY: {e}");
        }
        let mut usec = 0u64;
        if sd_notify::watchdog_enabled(false, &mut usec) && usec > 0 {
            let interval = Duration::from_micros(usec);
            let beat = n.clone();
            let spawned = std::thread::Builder::new()
                .name("watchdog".into())
                .spawn(move || loop {
                    std::thread::sleep(interval / 2);
                    if beat.since_beat() < interval.saturating_add(grace) {
                        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
                    }
                });
            if let Err(e) = spawned {
                tracing::warn!("cannot start the watchdog thread: {e}");
            }
        }
        n.beat();
        n
    }

    /// The main loop is alive.
    pub fn beat(&self) {
        self.last_beat_ms
            .store(self.start.elapsed().as_millis() as u64, Ordering::Relaxed);
    }

    fn since_beat(&self) -> Duration {
        let now = self.start.elapsed().as_millis() as u64;
        Duration::from_millis(now.saturating_sub(self.last_beat_ms.load(Ordering::Relaxed)))
    }

    /// Tells systemd the driver is stopping.
    pub fn stopping(&self) {
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    }
}
