//! Settings every process reads: `[ipc]` and `[log]`, and the reconnect
//! backoff shape the drivers share.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::check::{quote, Checker};
use crate::error::ErrorKind;
use crate::strenum::string_enum;

/// The default service-name root; every layoutd service is `ROOT/<topic>`.
pub const DEFAULT_SERVICE_ROOT: &str = "layoutd";

/// The longest service root accepted. iceoryx2 service names are bounded
/// (255 bytes); the root leaves room for the topic suffixes.
pub const MAX_SERVICE_ROOT_LEN: usize = 200;

/// `[ipc]`: where the processes meet.
///
/// All processes of one robot must agree on both keys, which is why they
/// live in the one shared file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcConfig {
    /// Service-name root: every service is `root/<topic>` (`layoutd/scan`).
    /// One or more `/`-separated segments of ASCII letters, digits, `_`, `-`, `.`.
    pub root: String,
    /// The iceoryx2 config file to load explicitly (iceoryx2 would otherwise
    /// search relative to the working directory). Relative paths are resolved
    /// against the directory of the layoutd config file. `None`: iceoryx2's
    /// built-in defaults (root path `/tmp/iceoryx2/`, which `PrivateTmp=`
    /// splits apart).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iceoryx2_config: Option<PathBuf>,
}

impl Default for IpcConfig {
    fn default() -> Self {
        IpcConfig {
            root: DEFAULT_SERVICE_ROOT.to_string(),
            iceoryx2_config: None,
        }
    }
}

impl IpcConfig {
    /// The iceoryx2 config file to hand to
    /// `iceoryx2::config::Config::setup_global_config_from_file`, if any.
    pub fn iceoryx2_config_path(&self) -> Option<&Path> {
        self.iceoryx2_config.as_deref()
    }

    pub(crate) fn check(&self, c: &mut Checker<'_>) {
        let root = &self.root;
        let bad_segment = root.split('/').any(|s| {
            s.is_empty()
                || !s
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"_-.".contains(&b))
        });
        if root.is_empty() || bad_segment || root.len() > MAX_SERVICE_ROOT_LEN {
            c.fail(
                "root",
                Some(quote(root)),
                ErrorKind::InvalidValue,
                format!(
                    "must be 1..={MAX_SERVICE_ROOT_LEN} bytes of `/`-separated, non-empty segments of \
                     ASCII letters, digits, `_`, `-` or `.` (e.g. \"layoutd\" or \"robot1/layoutd\")"
                ),
            );
        }
        if let Some(p) = &self.iceoryx2_config {
            c.path("iceoryx2_config", p, false);
        }
    }
}

string_enum! {
    /// The most verbose `tracing` level that is logged.
    pub enum LogLevel {
        /// Errors only.
        Error => "error",
        /// Warnings and errors.
        Warn => "warn",
        /// The default: lifecycle events, device info, state changes.
        Info => "info",
        /// Also per-connection details (iceoryx2's reasons for refusing a port).
        Debug => "debug",
        /// Everything.
        Trace => "trace",
    }
}

/// `[log]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogConfig {
    /// Most verbose level logged; `RUST_LOG`, when set, takes precedence in
    /// the binaries.
    pub level: LogLevel,
}

impl Default for LogConfig {
    fn default() -> Self {
        LogConfig {
            level: LogLevel::Info,
        }
    }
}

/// Exponential backoff between reconnect (reopen) attempts: `initial_s`,
/// doubling per failed attempt, capped at `max_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Backoff {
    /// First delay after a failure, s.
    pub initial_s: f64,
    /// Longest delay, s.
    pub max_s: f64,
}

impl Default for Backoff {
    fn default() -> Self {
        Backoff {
            initial_s: 0.1,
            max_s: 1.0,
        }
    }
}

/// Bounds of a backoff delay, s.
const BACKOFF_MIN_S: f64 = 0.01;
const BACKOFF_MAX_S: f64 = 300.0;

impl Backoff {
    /// The first delay.
    pub fn initial(&self) -> Duration {
        secs(self.initial_s)
    }

    /// The longest delay.
    pub fn max(&self) -> Duration {
        secs(self.max_s)
    }

    /// The delay before retry number `attempt` (0 = the first retry):
    /// `min(initial * 2^attempt, max)`.
    pub fn delay(&self, attempt: u32) -> Duration {
        let factor = 2f64.powi(attempt.min(60) as i32);
        secs((self.initial_s * factor).min(self.max_s))
    }

    pub(crate) fn check(&self, c: &mut Checker<'_>) {
        c.f64_in(
            "initial_s",
            self.initial_s,
            BACKOFF_MIN_S,
            BACKOFF_MAX_S,
            "s",
        );
        c.f64_in("max_s", self.max_s, BACKOFF_MIN_S, BACKOFF_MAX_S, "s");
        if self.max_s < self.initial_s {
            c.fail(
                "max_s",
                Some(crate::check::fmt_f64(self.max_s)),
                ErrorKind::Inconsistent,
                format!(
                    "must be at least initial_s ({} s)",
                    crate::check::fmt_f64(self.initial_s)
                ),
            );
        }
    }
}

/// Seconds as a [`Duration`], saturating: negative or NaN gives zero, too
/// large gives [`Duration::MAX`]. Validated configs never reach either end.
pub fn secs(s: f64) -> Duration {
    if s.is_nan() || s <= 0.0 {
        Duration::ZERO
    } else {
        Duration::try_from_secs_f64(s).unwrap_or(Duration::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_and_caps() {
        let b = Backoff {
            initial_s: 0.1,
            max_s: 1.0,
        };
        assert_eq!(b.delay(0), Duration::from_millis(100));
        assert_eq!(b.delay(1), Duration::from_millis(200));
        assert_eq!(b.delay(3), Duration::from_millis(800));
        assert_eq!(b.delay(4), Duration::from_secs(1));
        assert_eq!(b.delay(u32::MAX), Duration::from_secs(1));
    }

    #[test]
    fn secs_saturates() {
        assert_eq!(secs(-1.0), Duration::ZERO);
        assert_eq!(secs(f64::NAN), Duration::ZERO);
        assert_eq!(secs(f64::INFINITY), Duration::MAX);
        assert_eq!(secs(1.5), Duration::from_millis(1500));
    }
}
