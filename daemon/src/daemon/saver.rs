//! Writes the state file on a thread of its own, so the engine thread (the
//! pose path) only takes a snapshot: serialising a long-lived map and the
//! fsyncs of [`crate::state::save_atomic`] take milliseconds to tens of
//! milliseconds. One writer, in order: a save that waits (a request, the
//! shutdown) is never overtaken by an older snapshot.

use std::path::PathBuf;
use std::thread::JoinHandle;

use crossbeam_channel::{bounded, Sender, TrySendError};

use crate::state::{save_atomic, DaemonState, SaveError};

struct Job {
    state: DaemonState,
    why: String,
    reply: Option<Sender<Result<(), SaveError>>>,
}

/// The state file's writer thread.
pub struct Saver {
    path: PathBuf,
    tx: Option<Sender<Job>>,
    handle: Option<JoinHandle<()>>,
}

fn write(path: &std::path::Path, s: &DaemonState, why: &str) -> Result<(), SaveError> {
    match save_atomic(path, s) {
        Ok(()) => {
            tracing::info!(
                path = %path.display(),
                epoch = s.engine.epoch,
                aligned = s.engine.alignment.is_some(),
                walls = s.engine.walls.len(),
                map_keyframes = s.map.as_ref().map_or(0, |m| m.keyframes.len()),
                "state saved ({why})"
            );
            Ok(())
        }
        Err(e) => {
            tracing::error!(path = %path.display(), "cannot save the state ({why}): {e}");
            Err(e)
        }
    }
}

impl Saver {
    /// Starts the writer of `path` (when the thread cannot start, saves are
    /// written by the caller instead).
    pub fn spawn(path: PathBuf) -> Self {
        // One snapshot queued behind the one being written: a newer one
        // replaces nothing, it is simply not queued (the next save carries
        // everything).
        let (tx, rx) = bounded::<Job>(1);
        let p = path.clone();
        let handle = std::thread::Builder::new()
            .name("state-saver".into())
            .spawn(move || {
                for job in rx {
                    let r = write(&p, &job.state, &job.why);
                    if let Some(reply) = job.reply {
                        let _ = reply.send(r);
                    }
                }
            });
        match handle {
            Ok(h) => Self {
                path,
                tx: Some(tx),
                handle: Some(h),
            },
            Err(e) => {
                tracing::warn!("cannot start the state saver thread ({e}): saving inline");
                Self {
                    path,
                    tx: None,
                    handle: None,
                }
            }
        }
    }

    /// Queues a snapshot; skipped (logged) when one is already waiting.
    pub fn save_later(&self, state: DaemonState, why: &str) {
        let Some(tx) = &self.tx else {
            let _ = write(&self.path, &state, why);
            return;
        };
        let job = Job {
            state,
            why: why.to_string(),
            reply: None,
        };
        match tx.try_send(job) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                tracing::debug!("a state save is already queued: this one ({why}) is skipped")
            }
            Err(TrySendError::Disconnected(j)) => {
                let _ = write(&self.path, &j.state, why);
            }
        }
    }

    /// Writes a snapshot after anything queued, and waits for the result.
    pub fn save_now(&self, state: DaemonState, why: &str) -> Result<(), SaveError> {
        let Some(tx) = &self.tx else {
            return write(&self.path, &state, why);
        };
        let (rtx, rrx) = bounded(1);
        let job = Job {
            state,
            why: why.to_string(),
            reply: Some(rtx),
        };
        match tx.send(job) {
            Ok(()) => match rrx.recv() {
                Ok(r) => r,
                Err(_) => Err(SaveError::Io {
                    op: "wait for the saver thread",
                    path: self.path.clone(),
                    source: std::io::Error::other("the state saver thread stopped"),
                }),
            },
            Err(e) => write(&self.path, &e.into_inner().state, why),
        }
    }
}

impl Drop for Saver {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saves_land_in_order() {
        let d = std::env::temp_dir().join(format!("layoutd-saver-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let p = d.join("state.json");
        let saver = Saver::spawn(p.clone());
        for epoch in 0..20 {
            let mut s = DaemonState::default();
            s.engine.epoch = epoch;
            saver.save_later(s, "test");
        }
        let mut last = DaemonState::default();
        last.engine.epoch = 99;
        saver.save_now(last.clone(), "test").expect("saved");
        match crate::state::load::<DaemonState>(&p) {
            crate::state::LoadOutcome::Loaded(s) => assert_eq!(s, last),
            other => panic!("{other:?}"),
        }
        drop(saver);
        let _ = std::fs::remove_dir_all(&d);
    }
}
