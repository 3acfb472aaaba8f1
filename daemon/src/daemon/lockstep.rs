//! The consumer's side of `replay-driver --lockstep` (`replay.lockstep = true`
//! in the shared config): layoutd acknowledges every replayed scan once it is
//! done with it, so a replay runs as fast as the daemon and drops nothing.
//!
//! Protocol: `layoutd_ipc::lockstep`. A scan that does not become
//! a keyframe is acknowledged by the ingest thread at once; a keyframe
//! candidate carries its scan's sequence to the engine thread, which
//! acknowledges it after processing and publishing it. Each thread has its
//! own ack publisher (iceoryx2 ports are not `Send`). The ingest thread opens
//! its publisher right after its scan and frame subscribers, so the replay
//! (which publishes nothing before an ack publisher exists) cannot start
//! before the daemon listens; the engine thread opens its own at its first
//! keyframe, when the subscribers surely exist.

use layoutd_ipc::lockstep::Acker;
use layoutd_ipc::transport::Ipc;

/// Lazily opened acknowledgements; a no-op when lockstep is off.
pub struct LockstepAcks {
    enabled: bool,
    acker: Option<Acker>,
    /// Set after the first failure, so a broken service is reported once.
    failed: bool,
}

impl LockstepAcks {
    /// Acks only when `enabled` (the config's `replay.lockstep`).
    pub fn new(enabled: bool) -> Self {
        Self {
            enabled,
            acker: None,
            failed: false,
        }
    }

    /// Whether acks are sent.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Opens the ack publisher now (call after the subscribers exist).
    pub fn open(&mut self, ipc: &Ipc) -> Result<(), String> {
        if self.enabled && self.acker.is_none() {
            self.acker = Some(Acker::open(ipc).map_err(|e| e.to_string())?);
            tracing::info!("lockstep: acknowledging each replayed scan once consumed");
        }
        Ok(())
    }

    /// Acknowledges scan `sequence` (opening the publisher on first use).
    pub fn ack(&mut self, ipc: &Ipc, sequence: u64) {
        if !self.enabled || self.failed {
            return;
        }
        if let Err(e) = self.open(ipc) {
            self.failed = true;
            tracing::error!("lockstep: cannot open the ack service: {e}");
            return;
        }
        if let Some(a) = &self.acker {
            if let Err(e) = a.ack(sequence) {
                self.failed = true;
                tracing::error!(sequence, "lockstep: cannot send an ack: {e}");
            }
        }
    }
}
