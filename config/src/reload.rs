//! What a SIGHUP may change live, and what needs a restart.
//!
//! Live keys are tuning: read afresh at each keyframe, they change behaviour
//! from the next keyframe on. Everything else shapes resources (devices,
//! service names, queues, the state directory) or the meaning of the state
//! (intrinsics, forced handedness) and only takes effect at a restart.

use std::collections::BTreeMap;
use std::fmt;

use crate::error::ConfigErrors;
use crate::Config;

/// How a changed key takes effect.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Reload {
    /// Applied on SIGHUP without a restart.
    Live,
    /// Needs the process restarted.
    Restart,
}

/// Key paths (or whole tables, by prefix) that are live-reloadable. Every
/// other key needs a restart.
pub const LIVE_KEYS: &[&str] = &[
    "log.level",
    "daemon.stale_sensor_timeout_s",
    "daemon.keyframe",
    "daemon.pairing",
    "daemon.alignment.ransac_iterations",
    "daemon.alignment.epipolar_max_px",
    "daemon.alignment.max_tilt_rad",
    "daemon.alignment.max_hypotheses",
    "daemon.alignment.min_pair_rotation_rad",
    "daemon.alignment.usable_rotation_3sigma_rad",
    "daemon.alignment.usable_position_3sigma_m",
    "daemon.alignment.usable_height_3sigma_m",
    "daemon.alignment.min_distinct_turns",
    "daemon.publish",
    "daemon.yielding",
];

/// Whether a change of `key` (a dotted key path) can be applied live.
pub fn reload_class(key: &str) -> Reload {
    let live = LIVE_KEYS.iter().any(|k| {
        key == *k
            || key
                .strip_prefix(k)
                .is_some_and(|rest| rest.starts_with('.'))
    });
    if live {
        Reload::Live
    } else {
        Reload::Restart
    }
}

/// A process of the system, and the sections of the file it reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Process {
    /// `layoutd`: `[ipc]`, `[log]`, `[daemon]`.
    Daemon,
    /// `rplidar-driver`: `[ipc]`, `[log]`, `[rplidar]`.
    RplidarDriver,
    /// `camera-driver`: `[ipc]`, `[log]`, `[camera]`.
    CameraDriver,
    /// `replay-driver`: `[ipc]`, `[log]`, `[replay]`.
    ReplayDriver,
}

impl Process {
    /// The top-level sections this process reads.
    pub fn sections(self) -> &'static [&'static str] {
        match self {
            Process::Daemon => &["ipc", "log", "daemon"],
            Process::RplidarDriver => &["ipc", "log", "rplidar"],
            Process::CameraDriver => &["ipc", "log", "camera"],
            Process::ReplayDriver => &["ipc", "log", "replay"],
        }
    }

    /// Whether this process reads `key`.
    pub fn reads(self, key: &str) -> bool {
        let section = key.split('.').next().unwrap_or_default();
        self.sections().contains(&section)
    }
}

/// One key whose value differs between two configs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Change {
    /// Dotted key path.
    pub key: String,
    /// Old value as TOML text; `None` if unset (an optional key).
    pub old: Option<String>,
    /// New value as TOML text; `None` if unset.
    pub new: Option<String>,
    /// How it takes effect.
    pub reload: Reload,
}

impl fmt::Display for Change {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let show = |v: &Option<String>| v.clone().unwrap_or_else(|| "(unset)".into());
        write!(
            f,
            "{}: {} -> {} ({})",
            self.key,
            show(&self.old),
            show(&self.new),
            match self.reload {
                Reload::Live => "live",
                Reload::Restart => "needs a restart",
            }
        )
    }
}

/// The keys that differ between two configs, sorted by key path.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ConfigDiff {
    /// The changed keys.
    pub changes: Vec<Change>,
}

impl ConfigDiff {
    /// No key changed.
    pub fn is_empty(&self) -> bool {
        self.changes.is_empty()
    }

    /// Only the changes `process` reads.
    pub fn for_process(&self, process: Process) -> ConfigDiff {
        ConfigDiff {
            changes: self
                .changes
                .iter()
                .filter(|c| process.reads(&c.key))
                .cloned()
                .collect(),
        }
    }

    /// Some change needs a restart.
    pub fn needs_restart(&self) -> bool {
        self.changes.iter().any(|c| c.reload == Reload::Restart)
    }

    /// The key paths of the changes that need a restart.
    pub fn restart_keys(&self) -> Vec<&str> {
        self.keys(Reload::Restart)
    }

    /// The key paths of the changes that apply live.
    pub fn live_keys(&self) -> Vec<&str> {
        self.keys(Reload::Live)
    }

    fn keys(&self, r: Reload) -> Vec<&str> {
        self.changes
            .iter()
            .filter(|c| c.reload == r)
            .map(|c| c.key.as_str())
            .collect()
    }
}

impl fmt::Display for ConfigDiff {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, c) in self.changes.iter().enumerate() {
            if i > 0 {
                f.write_str("\n")?;
            }
            write!(f, "{c}")?;
        }
        Ok(())
    }
}

fn flatten(config: &Config) -> BTreeMap<String, toml::Value> {
    fn walk(t: &toml::Table, prefix: &str, out: &mut BTreeMap<String, toml::Value>) {
        for (k, v) in t {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(sub) => walk(sub, &key, out),
                other => {
                    out.insert(key, other.clone());
                }
            }
        }
    }
    let table = toml::Table::try_from(config).expect("a config serializes to a TOML table");
    let mut out = BTreeMap::new();
    walk(&table, "", &mut out);
    out
}

/// The keys that differ from `old` to `new`, each with how it takes effect.
pub fn diff(old: &Config, new: &Config) -> ConfigDiff {
    let a = flatten(old);
    let b = flatten(new);
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let changes = keys
        .into_iter()
        .filter_map(|k| {
            let (va, vb) = (a.get(k), b.get(k));
            if va == vb {
                return None;
            }
            Some(Change {
                key: k.clone(),
                old: va.map(ToString::to_string),
                new: vb.map(ToString::to_string),
                reload: reload_class(k),
            })
        })
        .collect();
    ConfigDiff { changes }
}

/// What a SIGHUP applies: `current` with every live key taken from
/// `reloaded`; keys that need a restart keep their current values. The
/// result is validated again (a mix of old and new values must still be
/// consistent); on error keep `current`.
pub fn merge_live(current: &Config, reloaded: &Config) -> Result<Config, ConfigErrors> {
    let mut merged = toml::Table::try_from(current).expect("a config serializes to a TOML table");
    let new = flatten(reloaded);
    for (key, value) in new {
        if reload_class(&key) != Reload::Live {
            continue;
        }
        let mut t = &mut merged;
        let mut parts: Vec<&str> = key.split('.').collect();
        let last = parts.pop().expect("a key path has a last segment");
        for p in parts {
            t = match t
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            {
                toml::Value::Table(sub) => sub,
                _ => unreachable!("live key {key} under a value"),
            };
        }
        t.insert(last.to_string(), value);
    }
    let config: Config = toml::Value::Table(merged)
        .try_into()
        .expect("values taken from two valid configs deserialize");
    config.validate("reloaded config")?;
    Ok(config)
}
