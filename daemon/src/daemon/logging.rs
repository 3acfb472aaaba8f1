//! Logging through tracing in a journald-friendly form: no ANSI colours
//! unless stderr is a terminal, no timestamps when stderr goes to the
//! journal (`$JOURNAL_STREAM` is set: journald stamps every line itself).
//! The level (`log.level`, live on SIGHUP) can change at run time;
//! `RUST_LOG`, when set, takes precedence.

use std::io::IsTerminal;

use layoutd_config::LogLevel;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{reload, EnvFilter, Registry};

/// Changes the log level after start.
pub struct LogHandle {
    handle: Option<reload::Handle<EnvFilter, Registry>>,
}

impl std::fmt::Debug for LogHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogHandle").finish_non_exhaustive()
    }
}

fn level_name(level: LogLevel) -> &'static str {
    match level {
        LogLevel::Error => "error",
        LogLevel::Warn => "warn",
        LogLevel::Info => "info",
        LogLevel::Debug => "debug",
        LogLevel::Trace => "trace",
    }
}

/// Installs the global subscriber (once per process; later calls return a
/// handle that changes nothing).
pub fn init(level: LogLevel) -> LogHandle {
    let from_env = std::env::var("RUST_LOG").ok().filter(|s| !s.is_empty());
    let env_set = from_env.is_some();
    let filter = from_env
        .and_then(|s| EnvFilter::try_new(s).ok())
        .unwrap_or_else(|| EnvFilter::new(level_name(level)));
    let (filter, handle) = reload::Layer::new(filter);
    let ansi = std::io::stderr().is_terminal();
    let journal = std::env::var_os("JOURNAL_STREAM").is_some();
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(ansi)
        .with_target(false);
    let registry = tracing_subscriber::registry().with(filter);
    let installed = if journal {
        registry.with(fmt.without_time()).try_init().is_ok()
    } else {
        registry.with(fmt).try_init().is_ok()
    };
    LogHandle {
        handle: (installed && !env_set).then_some(handle),
    }
}

impl LogHandle {
    /// Sets the level (ignored when `RUST_LOG` rules).
    pub fn set_level(&self, level: LogLevel) {
        if let Some(h) = &self.handle {
            if let Err(e) = h.reload(EnvFilter::new(level_name(level))) {
                tracing::warn!("cannot change the log level: {e}");
            }
        }
    }
}
