//! `[replay]`: the dataset replay driver (`replay-driver`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::strenum::string_enum;

/// Fastest replay speed accepted (times real time).
pub const MAX_REPLAY_SPEED: f64 = 1000.0;

string_enum! {
    /// What to do with a malformed dataset file.
    pub enum OnMalformed {
        /// Report it (path and line) and go on with the next scan or frame.
        Skip => "skip",
        /// Report it and stop the replay with an error.
        Stop => "stop",
    }
}

/// How the replay is paced, derived from `speed` and `lockstep`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// Publish in real time scaled by `speed` (2.0 = twice as fast).
    RealTime {
        /// Times real time, > 0.
        speed: f64,
    },
    /// Wait until the daemon has consumed each keyframe: deterministic runs.
    Lockstep,
}

/// `[replay]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// Dataset folder (the paper's layout or the simulator's output). No
    /// default: give it here or with `replay-driver --dataset DIR`. Relative
    /// paths are resolved against the config file's directory.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dataset: Option<PathBuf>,
    /// Times real time, greater than 0 and at most 1000; ignored in lockstep.
    pub speed: f64,
    /// Wait for the daemon to consume each keyframe instead of a clock.
    pub lockstep: bool,
    /// What to do with a malformed file.
    pub on_malformed: OnMalformed,
    /// Start over at the end, forever.
    pub r#loop: bool,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        ReplayConfig {
            dataset: None,
            speed: 1.0,
            lockstep: false,
            on_malformed: OnMalformed::Skip,
            r#loop: false,
        }
    }
}

impl ReplayConfig {
    /// The pacing these settings ask for.
    pub fn pacing(&self) -> Pacing {
        if self.lockstep {
            Pacing::Lockstep
        } else {
            Pacing::RealTime { speed: self.speed }
        }
    }

    pub(crate) fn check(&self, c: &mut Checker<'_>) {
        if let Some(d) = &self.dataset {
            c.path("dataset", d, false);
        }
        c.f64_positive("speed", self.speed, MAX_REPLAY_SPEED, "x real time");
    }
}
