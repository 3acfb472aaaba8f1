//! The `layoutd` fusion daemon.
//!
//! Threads and what crosses between them:
//!
//! ```text
//!  scan svc ─┐  ingest thread (WaitSet on scan+frame listeners, 100 ms tick)
//! frame svc ─┴─> pipeline ScanStage on every scan; FramePairer holds <= 2 frame samples
//!                 in shared memory; a keyframe's frame is copied out once
//!                      │ bounded crossbeam channel (daemon.queues.keyframes),
//!                      │ oldest dropped and counted when full
//!                      v
//!               engine thread: pipeline KeyframeStage::process; publishes pose, layout,
//!               status, labels; serves control; stale sensors; saves state
//!                      ^ config reloads (crossbeam)
//!  main thread: signals (signal-hook), sd-notify READY/WATCHDOG/STOPPING, SIGHUP reload
//! ```
//!
//! Each thread opens its own iceoryx2 node: ports of `ipc::Service` are not
//! `Send`. Nothing on the scan path waits for the engine.

pub mod convert;
pub mod engine_thread;
pub mod frame_pool;
pub mod ingest;
pub mod lockstep;
pub mod logging;
pub mod map;
pub mod saver;
pub mod sched;
pub mod shared;

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, unbounded, RecvTimeoutError, Sender};
use layoutd_config::{Config, ConfigErrors, Process};
use layoutd_fusion::align::AlignParams;
use layoutd_fusion::pipeline::{check_restored, Pipeline, Selection};
use sd_notify::NotifyState;
use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use thiserror::Error;

use crate::state::{load_checked, DaemonState, LoadOutcome};
use logging::LogHandle;
use shared::Shared;

/// The state file's name in `daemon.state_dir`.
pub const STATE_FILE: &str = "state.json";

/// Why a service thread did not become ready: what it sends on its ready
/// channel before it returns the same error.
#[derive(Debug, Clone, Error)]
pub enum NotReady {
    /// Its node or services could not be opened.
    #[error(transparent)]
    Ipc(Arc<layoutd_ipc::transport::IpcError>),
    /// The lockstep ack service could not be opened.
    #[error(transparent)]
    Lockstep(Arc<layoutd_ipc::lockstep::LockstepError>),
    /// No thread reported within the wait.
    #[error("a thread did not report readiness within 30 s")]
    Timeout,
}

impl From<layoutd_ipc::transport::IpcError> for DaemonError {
    fn from(e: layoutd_ipc::transport::IpcError) -> Self {
        Self::Ipc(Arc::new(e))
    }
}

/// Why the daemon could not start or had to stop.
#[derive(Debug, Error)]
pub enum DaemonError {
    /// The transport failed (shared: a thread that fails to set up sends
    /// the same error on its ready channel, as [`NotReady::Ipc`]).
    #[error(transparent)]
    Ipc(Arc<layoutd_ipc::transport::IpcError>),
    /// Signal handlers could not be installed.
    #[error("cannot install signal handlers: {0}")]
    Signals(std::io::Error),
    /// A thread could not start.
    #[error("cannot start the {name} thread: {source}")]
    Spawn {
        /// Which.
        name: &'static str,
        /// Why.
        source: std::io::Error,
    },
    /// A thread failed to set up its services.
    #[error("{name} thread: {reason}")]
    Setup {
        /// Which.
        name: &'static str,
        /// Why.
        reason: NotReady,
    },
    /// A thread panicked.
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
    /// Another layoutd runs on the same root or state directory.
    #[error("refusing to start: {0}")]
    Lock(#[from] layoutd_ipc::lock::LockError),
}

/// Command-line overrides that win over the config file (and over reloads).
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `--root`: the service root.
    pub root: Option<String>,
    /// `--state-dir`.
    pub state_dir: Option<PathBuf>,
}

impl Overrides {
    /// Applies the overrides to a config.
    pub fn apply(&self, c: &mut Config) {
        if let Some(r) = &self.root {
            c.ipc.root = r.clone();
        }
        if let Some(d) = &self.state_dir {
            c.daemon.state_dir = d.clone();
        }
    }
}

/// Loads the persisted state; an untrustworthy file (corrupt, or with a
/// value outside the mount's plausible ranges in `align` or the map's
/// extent: [`check_restored`]) is logged with the reason and where it was
/// moved (never deleted).
pub fn restore_state(path: &Path, align: &AlignParams) -> Option<DaemonState> {
    let plausible = |s: &DaemonState| check_restored(&s.engine, align);
    match load_checked::<DaemonState, _>(path, plausible) {
        LoadOutcome::Missing => {
            tracing::info!(path = %path.display(), "no saved state: starting fresh");
            None
        }
        LoadOutcome::Loaded(s) => {
            tracing::info!(
                path = %path.display(),
                epoch = s.engine.epoch,
                aligned = s.engine.alignment.is_some(),
                walls = s.engine.walls.len(),
                keyframes = s.engine.keyframes,
                map = %s.map.as_ref().map_or_else(|| "none".to_string(), |m| format!("{:016x}", m.map_id)),
                "restored saved state as a prior (to be confirmed by new keyframes)"
            );
            Some(s)
        }
        LoadOutcome::SetAside { reason, moved_to } => {
            match moved_to {
                Some(m) => tracing::error!(
                    path = %path.display(),
                    moved_to = %m.display(),
                    "saved state not trusted: {reason}; set aside as {}, starting fresh",
                    m.display()
                ),
                None => tracing::error!(
                    path = %path.display(),
                    "saved state not trusted: {reason}; it could not be moved aside and stays in place, starting fresh"
                ),
            }
            None
        }
    }
}

fn notify(states: &[NotifyState]) {
    // Not under systemd: NOTIFY_SOCKET is unset and this does nothing.
    if let Err(e) = sd_notify::notify(false, states) {
        tracing::debug!("sd_notify: {e}");
    }
}

fn spawn<F>(name: &'static str, f: F) -> Result<JoinHandle<Result<(), DaemonError>>, DaemonError>
where
    F: FnOnce() -> Result<(), DaemonError> + Send + 'static,
{
    std::thread::Builder::new()
        .name(format!("layoutd-{name}"))
        .spawn(f)
        .map_err(|source| DaemonError::Spawn { name, source })
}

/// Runs the daemon until SIGTERM/SIGINT (or a thread fails). `config` is
/// the loaded config with `overrides` applied; `config_path` is re-read on
/// SIGHUP.
pub fn run(
    config: Config,
    config_path: &Path,
    overrides: &Overrides,
    log: &LogHandle,
) -> Result<(), DaemonError> {
    // One daemon per service root and per state directory: a second one
    // would interleave its poses with the first's and write the same
    // state.json. Held until `run` returns; the kernel releases them if the
    // process dies, so a killed daemon never blocks its restart.
    let mut _locks = layoutd_ipc::lock::take_instance_locks(
        config.ipc.iceoryx2_config_path(),
        &config.ipc.root,
        &["daemon"],
        None,
    )?;
    _locks.push(layoutd_ipc::lock::InstanceLock::acquire(
        &config.daemon.state_dir.join("layoutd.lock"),
        &format!("state directory {}", config.daemon.state_dir.display()),
    )?);
    let stop = Arc::new(AtomicBool::new(false));
    // The flag is set inside the signal handler itself, so the waiting
    // loops see it even if the main thread is busy.
    for sig in [SIGTERM, SIGINT] {
        signal_hook::flag::register(sig, stop.clone()).map_err(DaemonError::Signals)?;
    }
    let mut signals = signal_hook::iterator::Signals::new([SIGTERM, SIGINT, SIGHUP])
        .map_err(DaemonError::Signals)?;
    let signal_handle = signals.handle();
    let (sig_tx, sig_rx) = unbounded::<i32>();
    let signal_thread = std::thread::Builder::new()
        .name("layoutd-signals".into())
        .spawn(move || {
            for s in signals.forever() {
                if sig_tx.send(s).is_err() {
                    break;
                }
            }
        })
        .map_err(|source| DaemonError::Spawn {
            name: "signals",
            source,
        })?;

    let shared = Arc::new(Shared::new(stop));
    let state_path = config.daemon.state_dir.join(STATE_FILE);
    let params = convert::engine_params(&config, None);
    let (prior, map) = match restore_state(&state_path, &params.align) {
        Some(s) => (Some(s.engine), s.map),
        None => (None, None),
    };
    // One pipeline, its two stages on two threads.
    let (scans, keyframes) = Pipeline::new(params, prior, Selection::Odometry).split();

    let (cand_tx, cand_rx) = bounded(config.daemon.queues.keyframes);
    // Frame buffers for every place a keyframe's frame can be at once: the
    // queue, the candidate waiting for a nearer frame, the one being copied
    // and the one the engine works on.
    let frame_pool = frame_pool::FramePool::new(config.daemon.queues.keyframes + 3);
    let (ingest_reload_tx, ingest_reload_rx) = unbounded();
    let (engine_reload_tx, engine_reload_rx) = unbounded();
    let (ready_tx, ready_rx) = bounded::<Result<(), NotReady>>(2);

    let engine_setup = engine_thread::EngineSetup {
        root: config.ipc.root.clone(),
        iceoryx2_config: config.ipc.iceoryx2_config.clone(),
        config: config.clone(),
        state_path: state_path.clone(),
        pipeline: keyframes,
        map,
        shared: shared.clone(),
        candidates: cand_rx.clone(),
        reloads: engine_reload_rx,
        frame_pool: frame_pool.clone(),
    };
    let ready = ready_tx.clone();
    let engine = spawn("engine", move || engine_thread::run(engine_setup, ready))?;
    let mut threads = vec![("engine", engine)];
    // One thread at a time opens its node (each cleans dead nodes at open).
    let mut failure = wait_ready(&ready_rx);
    if failure.is_none() {
        let ingest_setup = ingest::IngestSetup {
            root: config.ipc.root.clone(),
            iceoryx2_config: config.ipc.iceoryx2_config.clone(),
            config: config.clone(),
            scans,
            shared: shared.clone(),
            candidates: cand_tx,
            candidates_oldest: cand_rx,
            reloads: ingest_reload_rx,
            frame_pool,
        };
        // Joined first at shutdown: it feeds the engine.
        threads.insert(
            0,
            (
                "ingest",
                spawn("ingest", move || ingest::run(ingest_setup, ready_tx))?,
            ),
        );
        failure = wait_ready(&ready_rx);
    }
    if failure.is_none() {
        tracing::info!(
            root = %config.ipc.root,
            state = %state_path.display(),
            "layoutd ready: subscribed to scan and frame, offering pose, layout, alignment, labels, control"
        );
        notify(&[NotifyState::Ready, NotifyState::Status("running")]);
        failure = main_loop(
            config,
            config_path,
            overrides,
            log,
            &shared,
            &sig_rx,
            &threads,
            &[ingest_reload_tx, engine_reload_tx],
        )
        .err();
    }

    let t0 = Instant::now();
    notify(&[NotifyState::Stopping]);
    tracing::info!("shutting down");
    shared.request_stop();
    let mut result = Ok(());
    for (name, t) in threads.drain(..) {
        match t.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                tracing::error!("{name} thread: {e}");
                result = Err(e);
            }
            Err(_) => result = Err(DaemonError::Panicked(name)),
        }
    }
    signal_handle.close();
    let _ = signal_thread.join();
    tracing::info!(took_ms = t0.elapsed().as_millis() as u64, "stopped");
    match failure {
        Some(e) => Err(e),
        None => result,
    }
}

fn wait_ready(ready: &crossbeam_channel::Receiver<Result<(), NotReady>>) -> Option<DaemonError> {
    match ready.recv_timeout(Duration::from_secs(30)) {
        Ok(Ok(())) => None,
        Ok(Err(reason)) => Some(DaemonError::Setup {
            name: "service",
            reason,
        }),
        Err(_) => Some(DaemonError::Setup {
            name: "service",
            reason: NotReady::Timeout,
        }),
    }
}

#[allow(clippy::too_many_arguments)]
fn main_loop(
    mut config: Config,
    config_path: &Path,
    overrides: &Overrides,
    log: &LogHandle,
    shared: &Shared,
    signals: &crossbeam_channel::Receiver<i32>,
    threads: &[(&'static str, JoinHandle<Result<(), DaemonError>>)],
    reload_to: &[Sender<Config>],
) -> Result<(), DaemonError> {
    let mut usec = 0u64;
    let watchdog = (config.daemon.watchdog.enabled
        && sd_notify::watchdog_enabled(false, &mut usec))
    .then(|| Duration::from_micros(usec) / 2);
    if let Some(half) = watchdog {
        tracing::info!(
            ping_every_ms = half.as_millis() as u64,
            "systemd watchdog enabled"
        );
    }
    let stall = config.daemon.watchdog.engine_stall();
    let tick = watchdog
        .unwrap_or(Duration::from_millis(500))
        .min(Duration::from_millis(500));
    let mut last_ping = Instant::now();
    let mut warned_stall = false;
    loop {
        match signals.recv_timeout(tick) {
            Ok(SIGHUP) => {
                if let Some(c) = reload(&config, config_path, overrides) {
                    log.set_level(c.log.level);
                    for tx in reload_to {
                        let _ = tx.send(c.clone());
                    }
                    config = c;
                }
            }
            Ok(s) => {
                tracing::info!(signal = s, "termination requested");
                return Ok(());
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        }
        if shared.stopping() {
            return Ok(());
        }
        if let Some((name, _)) = threads.iter().find(|(_, t)| t.is_finished()) {
            tracing::error!("the {name} thread ended unexpectedly");
            return Ok(());
        }
        if let Some(half) = watchdog {
            if last_ping.elapsed() >= half {
                let silence = shared.worst_silence();
                if silence < stall {
                    notify(&[NotifyState::Watchdog]);
                    last_ping = Instant::now();
                    warned_stall = false;
                } else if !warned_stall {
                    warned_stall = true;
                    tracing::error!(
                        silent_s = silence.as_secs_f64(),
                        "a worker made no progress for {:.1} s: not answering the watchdog",
                        silence.as_secs_f64()
                    );
                }
            }
        }
    }
}

/// Re-reads the config for SIGHUP: a bad file is refused (the old config
/// stays), restart-only changes are warned about, live ones applied.
pub fn reload(current: &Config, path: &Path, overrides: &Overrides) -> Option<Config> {
    tracing::info!(path = %path.display(), "SIGHUP: reloading the config");
    // A file with no keys parses as all defaults: taken as it is, a
    // truncated or half-written file would silently reset every live key.
    if std::fs::read_to_string(path).is_ok_and(|text| {
        text.lines()
            .map(str::trim)
            .all(|l| l.is_empty() || l.starts_with('#'))
    }) {
        tracing::error!(
            path = %path.display(),
            "config reload refused: the file is empty (no keys; it would reset every live key to its default); the running config stays"
        );
        return None;
    }
    let mut new = match layoutd_config::check_file(path) {
        Ok(c) => c,
        Err(errors) => {
            log_refused(path, &errors);
            return None;
        }
    };
    overrides.apply(&mut new);
    let changes = layoutd_config::diff(current, &new).for_process(Process::Daemon);
    if changes.is_empty() {
        tracing::info!("config unchanged");
        return None;
    }
    for c in changes
        .changes
        .iter()
        .filter(|c| c.reload == layoutd_config::Reload::Restart)
    {
        tracing::warn!("{c}: not applied until layoutd restarts");
    }
    match layoutd_config::merge_live(current, &new) {
        Ok(merged) => {
            let live = changes.live_keys();
            if live.is_empty() {
                tracing::info!("no live key changed");
            } else {
                tracing::info!(keys = %live.join(", "), "config reloaded");
            }
            Some(merged)
        }
        Err(errors) => {
            log_refused(path, &errors);
            None
        }
    }
}

fn log_refused(path: &Path, errors: &ConfigErrors) {
    for e in &errors.errors {
        tracing::error!("{e}");
    }
    tracing::error!(
        path = %path.display(),
        errors = errors.errors.len(),
        "config reload refused: keeping the running config"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("layoutd-reload-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("tmp dir");
        d
    }

    #[test]
    fn reload_refuses_bad_files_and_applies_live_keys_only() {
        let d = tmp("r");
        let path = d.join("layoutd.toml");
        let current = Config::default();
        std::fs::write(&path, "[daemon]\nstale_sensor_timeout_s = 0.0\n").expect("w");
        assert!(
            reload(&current, &path, &Overrides::default()).is_none(),
            "bad value refused"
        );
        std::fs::write(&path, "[daemon]\nbogus = 1\n").expect("w");
        assert!(
            reload(&current, &path, &Overrides::default()).is_none(),
            "unknown key refused"
        );
        assert!(reload(&current, &d.join("missing.toml"), &Overrides::default()).is_none());

        std::fs::write(
            &path,
            "[ipc]\nroot = \"elsewhere\"\n[daemon]\nstale_sensor_timeout_s = 2.5\n[daemon.queues]\nkeyframes = 9\n",
        )
        .expect("w");
        let merged = reload(&current, &path, &Overrides::default()).expect("applied");
        assert_eq!(
            merged.daemon.stale_sensor_timeout_s, 2.5,
            "live key applied"
        );
        assert_eq!(
            merged.daemon.queues.keyframes, current.daemon.queues.keyframes,
            "restart key kept"
        );
        assert_eq!(merged.ipc.root, current.ipc.root, "restart key kept");

        // Command-line overrides win over the file.
        let o = Overrides {
            root: Some("cli-root".into()),
            state_dir: None,
        };
        let mut cur = Config::default();
        o.apply(&mut cur);
        let merged = reload(&cur, &path, &o).expect("applied");
        assert_eq!(merged.ipc.root, "cli-root");
        let _ = std::fs::remove_dir_all(&d);
    }

    /// A state file whose values pass the schema but not the mount's
    /// plausible ranges or the map's extent is set aside like a corrupt one
    /// (never restored, so never saved again), with the key and why.
    #[test]
    fn implausible_state_is_set_aside() {
        use layoutd_fusion::align::Hypothesis;
        use layoutd_fusion::engine::EngineState;
        use layoutd_fusion::geometry::Segment2;
        use nalgebra::{Matrix3, Point2, Vector2};
        let d = tmp("implausible");
        let path = d.join(STATE_FILE);
        let align = convert::engine_params(&Config::default(), None).align;
        let good = EngineState {
            alignment: Some(Hypothesis {
                d: 0.9,
                phi: -1.5,
                o: Vector2::new(0.08, 0.0),
                mirrored: false,
                r_g: Matrix3::identity(),
            }),
            alignment_evidence: None,
            epoch: 3,
            walls: vec![(
                1,
                Segment2::new(Point2::new(0.0, 0.0), Point2::new(2.0, 0.0)),
            )],
            keyframes: 40,
        };
        crate::state::save_atomic(&path, &good).expect("save");
        assert_eq!(
            restore_state(&path, &align).map(|s| s.engine),
            Some(good.clone())
        );
        type Edit = fn(&mut EngineState);
        let cases: [(Edit, &str); 5] = [
            (
                |s| s.alignment.as_mut().expect("a").d = 1e9,
                "implausible state.alignment.d",
            ),
            (
                |s| s.alignment.as_mut().expect("a").o = Vector2::new(1e9, 0.0),
                "implausible state.alignment.o",
            ),
            (
                |s| s.alignment.as_mut().expect("a").o = Vector2::new(0.0, -1e9),
                "implausible state.alignment.o",
            ),
            (
                |s| s.alignment.as_mut().expect("a").phi = 1e9,
                "implausible state.alignment.phi",
            ),
            (|s| s.walls[0].1.b.x = 1e300, "implausible state.walls[0]"),
        ];
        for (edit, key) in cases {
            let _ = std::fs::remove_dir_all(&d);
            let mut bad = good.clone();
            edit(&mut bad);
            crate::state::save_atomic(&path, &bad).expect("save");
            let bytes = std::fs::read(&path).expect("read");
            let plausible = |s: &EngineState| check_restored(s, &align);
            match load_checked::<EngineState, _>(&path, plausible) {
                LoadOutcome::SetAside { reason, moved_to } => {
                    assert!(reason.to_string().starts_with(key), "{reason}");
                    let m = moved_to.expect("moved aside");
                    assert_eq!(std::fs::read(&m).expect("kept"), bytes, "kept as it was");
                }
                other => panic!("{key}: {other:?}"),
            }
            assert!(!path.exists(), "{key}: not left in place");
            // Through the daemon's restore: a fresh start.
            crate::state::save_atomic(&path, &bad).expect("save");
            assert_eq!(restore_state(&path, &align), None, "{key}");
            assert!(!path.exists());
        }
        let _ = std::fs::remove_dir_all(&d);
    }
}
