//! Typed TOML configuration for every layoutd process, with defaults and
//! validation that points at the line of the problem.
//!
//! One file, `/etc/layoutd/layoutd.toml` (the commented default ships as
//! `config/layoutd.toml`), holds a section per process: `[rplidar]`,
//! `[camera]`, `[replay]`, `[daemon]`, plus `[ipc]` and `[log]` that all of
//! them read. One file because the processes must agree on `[ipc]` (service
//! root, iceoryx2 config) and because `layoutctl config check FILE` can then
//! check a whole robot at once; each process uses its own section
//! ([`Process::sections`]) and every section has defaults, so a file need
//! only hold what differs.
//!
//! ```
//! let config = layoutd_config::from_str("[daemon.keyframe]\ndistance_m = 0.12\n", "inline")?;
//! assert_eq!(config.daemon.keyframe.distance_m, 0.12);
//! assert_eq!(config.rplidar.baud, 256_000);
//!
//! let err = layoutd_config::from_str("[daemon.keyframe]\ndistance_m = 0.01\n", "x.toml").unwrap_err();
//! assert_eq!(err.to_string(), "x.toml:2:1: daemon.keyframe.distance_m = 0.01: must be within 0.05..=1.0 m");
//! # Ok::<(), layoutd_config::ConfigError>(())
//! ```
//!
//! A key the schema does not know is refused with its place in the file and
//! the nearest known key:
//!
//! ```
//! let err = layoutd_config::from_str("[rplidar]\nbaudrate = 256000\n", "robot.toml").unwrap_err();
//! let text = err.to_string();
//! assert!(text.starts_with("robot.toml:2:1: rplidar.baudrate"), "{text}");
//! assert!(text.contains("did you mean `baud`"), "{text}");
//! ```
//!
//! Problems are reported with the key path, the value, what is allowed and
//! the line and column: unknown keys (with a "did you mean"), wrong types,
//! missing keys, duplicate keys, syntax errors, out-of-range and
//! inconsistent values. [`check_file`] reports all of them at once.
#![cfg_attr(not(test), deny(clippy::unwrap_used))]

mod check;
mod document;
mod error;
mod load;
pub mod reload;
mod schema;
mod sections;
mod strenum;
mod suggest;

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use error::{ConfigError, ConfigErrors, ErrorKind, Location};
pub use reload::{diff, merge_live, reload_class, Change, ConfigDiff, Process, Reload};
pub use schema::known_keys;
pub use sections::bridge::{
    BridgeConfig, BridgeFrames, BridgeServices, BridgeTopics, ScanFormat, TopicConfig, ZenohMode,
    MAX_SERVICE_TIMEOUT_S, MAX_TOPIC_RATE_HZ,
};
pub use sections::camera::{CameraConfig, PixelFormat, MAX_FRAME_BYTES_LIMIT, V4L_BY_ID_DIR};
pub use sections::common::{
    secs, Backoff, IpcConfig, LogConfig, LogLevel, DEFAULT_SERVICE_ROOT, MAX_SERVICE_ROOT_LEN,
};
pub use sections::daemon::{
    AlignmentConfig, DaemonConfig, Handedness, IntrinsicsConfig, KeyframeConfig,
    LocalizationConfig, PairingConfig, PublishConfig, QueueConfig, WatchdogConfig,
};
pub use sections::daemon::{SchedulingConfig, YieldingConfig};
pub use sections::replay::{OnMalformed, Pacing, ReplayConfig, MAX_REPLAY_SPEED};
pub use sections::rplidar::{
    LidarModel, RplidarConfig, RplidarTimeouts, ScanMode, ALLOWED_BAUDS, MAX_SCAN_MODE_NAME_LEN,
};
pub use sections::viz::{VizConfig, VizFrames, MAX_VIZ_IMAGE_WIDTH};

/// Where the processes look for their config by default.
pub const DEFAULT_CONFIG_PATH: &str = "/etc/layoutd/layoutd.toml";

/// The environment variable naming the config file for clients (after an
/// explicit path, before [`DEFAULT_CONFIG_PATH`]).
pub const CONFIG_ENV: &str = "LAYOUTD_CONFIG";

/// The config file a client (`layoutctl`, the client library) reads, found
/// as the daemon and the drivers find theirs, and the words saying where
/// it came from (for "nothing answers" messages).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Located {
    /// The file; `None`: the built-in defaults.
    pub path: Option<std::path::PathBuf>,
    /// `--config FILE`, `$LAYOUTD_CONFIG=FILE`, the installed file, or the
    /// built-in defaults.
    pub source: String,
}

/// Finds the config file: `explicit` (a `--config` flag or an API
/// argument), else `$LAYOUTD_CONFIG` when set and not empty, else
/// [`DEFAULT_CONFIG_PATH`] when it exists, else none (the defaults).
pub fn locate(explicit: Option<&Path>) -> Located {
    use std::path::PathBuf;
    if let Some(p) = explicit {
        return Located {
            path: Some(p.to_path_buf()),
            source: format!("--config {}", p.display()),
        };
    }
    if let Some(p) = std::env::var_os(CONFIG_ENV).filter(|v| !v.is_empty()) {
        let p = PathBuf::from(p);
        let source = format!("${CONFIG_ENV}={}", p.display());
        return Located {
            path: Some(p),
            source,
        };
    }
    let installed = PathBuf::from(DEFAULT_CONFIG_PATH);
    if installed.exists() {
        return Located {
            source: installed.display().to_string(),
            path: Some(installed),
        };
    }
    Located {
        path: None,
        source: format!(
            "built-in defaults (no --config, no ${CONFIG_ENV}, no {DEFAULT_CONFIG_PATH})"
        ),
    }
}

/// The whole config file. Every field's doc gives its unit and allowed
/// values; key paths in messages are the field paths (`daemon.keyframe.distance_m`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Shared by all processes.
    pub ipc: IpcConfig,
    /// Shared by all processes.
    pub log: LogConfig,
    /// `rplidar-driver`.
    pub rplidar: RplidarConfig,
    /// `camera-driver`.
    pub camera: CameraConfig,
    /// `replay-driver`.
    pub replay: ReplayConfig,
    /// `layoutd`.
    pub daemon: DaemonConfig,
    /// `layoutd-bridge`.
    pub bridge: BridgeConfig,
    /// `layoutd-viz`.
    pub viz: VizConfig,
}

impl Config {
    /// Checks the values (ranges, allowed sets, consistency), e.g. after
    /// command-line overrides. The errors carry key paths and values but no
    /// location; `source_name` names the config in them.
    pub fn validate(&self, source_name: &str) -> Result<(), ConfigErrors> {
        let errors: Vec<ConfigError> = self
            .violations()
            .into_iter()
            .map(|v| ConfigError {
                source_name: source_name.to_string(),
                location: None,
                key: Some(v.key),
                value: v.value,
                kind: v.kind,
                message: v.message,
                further: 0,
            })
            .collect();
        if errors.is_empty() {
            Ok(())
        } else {
            Err(ConfigErrors { errors })
        }
    }

    pub(crate) fn violations(&self) -> Vec<check::Violation> {
        let mut out = Vec::new();
        let mut c = check::Checker::new(&mut out);
        self.ipc.check(&mut c.table("ipc"));
        self.rplidar.check(&mut c.table("rplidar"));
        self.camera.check(&mut c.table("camera"));
        self.replay.check(&mut c.table("replay"));
        self.daemon.check(&mut c.table("daemon"));
        self.bridge.check(&mut c.table("bridge"));
        self.viz.check(&mut c.table("viz"));
        out
    }

    /// Makes the relative file paths (`ipc.iceoryx2_config`,
    /// `replay.dataset`, `daemon.state_dir`) relative to `base`, the config
    /// file's directory. Device paths are not touched.
    pub fn resolve_relative_paths(&mut self, base: &Path) {
        let fix = |p: &mut std::path::PathBuf| {
            if p.is_relative() && !p.as_os_str().is_empty() {
                *p = base.join(&*p);
            }
        };
        if let Some(p) = self.ipc.iceoryx2_config.as_mut() {
            fix(p);
        }
        if let Some(p) = self.replay.dataset.as_mut() {
            fix(p);
        }
        fix(&mut self.daemon.state_dir);
    }

    /// The config as TOML text (every key, no comments): `layoutctl config
    /// defaults`, or a record of what a process ran with.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a config serializes to TOML")
    }
}

/// Reads, parses and validates a config file; relative paths in it are
/// resolved against its directory. On error, the first problem (in file
/// order), with [`ConfigError::further`] counting the others.
#[allow(clippy::result_large_err)] // Once per start or reload: size is irrelevant, field access is not.
pub fn load_file(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
    check_file(path).map_err(ConfigErrors::into_first)
}

/// Parses and validates config text; `source_name` names it in messages.
/// Relative paths stay as written. On error, the first problem.
#[allow(clippy::result_large_err)] // As load_file.
pub fn from_str(text: &str, source_name: &str) -> Result<Config, ConfigError> {
    check_str(text, source_name).map_err(ConfigErrors::into_first)
}

/// Like [`load_file`], but reports every problem found (a syntax error stops
/// the check at the syntax stage): `layoutctl config check FILE`.
pub fn check_file(path: impl AsRef<Path>) -> Result<Config, ConfigErrors> {
    load::check_path(path.as_ref())
}

/// Like [`from_str`], but reports every problem found.
pub fn check_str(text: &str, source_name: &str) -> Result<Config, ConfigErrors> {
    load::check_text(text, source_name)
}
