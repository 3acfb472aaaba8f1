//! `[daemon]`: the fusion daemon (`layoutd`).
//!
//! Tuning keys (keyframe spacing, RANSAC budget, thresholds) can change live
//! on SIGHUP; the rest needs a restart (see [`crate::reload`]).

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::common::secs;
use crate::check::{fmt_f64, Checker};
use crate::error::ErrorKind;
use crate::strenum::string_enum;

/// `[daemon.intrinsics]`: the pinhole camera (undistorted images), pixels.
///
/// When the table is present, all of `fx`, `fy`, `cx`, `cy`, `width` and
/// `height` are required (a partial set would silently mix two cameras);
/// `skew` defaults to 0. Absent, the paper dataset's camera is used. The
/// intrinsics hold at `width` x `height`; the daemon scales them to the size
/// of the frames it receives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsConfig {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Skew, `K[0][1]`, pixels.
    #[serde(default)]
    pub skew: f64,
    /// Image width the intrinsics refer to, pixels.
    pub width: u32,
    /// Image height the intrinsics refer to, pixels.
    pub height: u32,
}

impl IntrinsicsConfig {
    /// The paper dataset's camera (data README): fx 1064.2, skew -4.0,
    /// cx 982.2, fy 1066.2, cy 519.8 at 1920x1080.
    pub const PAPER_DATASET: IntrinsicsConfig = IntrinsicsConfig {
        fx: 1064.2,
        fy: 1066.2,
        cx: 982.2,
        cy: 519.8,
        skew: -4.0,
        width: 1920,
        height: 1080,
    };

    fn check(&self, c: &mut Checker<'_>) {
        c.int_in("width", self.width, 1, 16384, "pixels");
        c.int_in("height", self.height, 1, 16384, "pixels");
        c.f64_positive("fx", self.fx, 1.0e6, "pixels");
        c.f64_positive("fy", self.fy, 1.0e6, "pixels");
        c.f64_in(
            "cx",
            self.cx,
            0.0,
            f64::from(self.width),
            "pixels (0..=width)",
        );
        c.f64_in(
            "cy",
            self.cy,
            0.0,
            f64::from(self.height),
            "pixels (0..=height)",
        );
        let bound = self.fx.abs();
        if !(self.skew.is_finite() && self.skew.abs() <= bound) {
            c.fail(
                "skew",
                Some(fmt_f64(self.skew)),
                ErrorKind::OutOfRange,
                format!(
                    "must be within -fx..=fx ({}..={}) pixels",
                    fmt_f64(-bound),
                    fmt_f64(bound)
                ),
            );
        }
    }
}

impl Default for IntrinsicsConfig {
    fn default() -> Self {
        IntrinsicsConfig::PAPER_DATASET
    }
}

/// `[daemon.keyframe]`: when a scan becomes a keyframe.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeyframeConfig {
    /// Travel since the last keyframe, m, from LiDAR odometry. The paper
    /// captures every 10-20 cm; allowed 0.05..=1.0.
    pub distance_m: f64,
    /// Or rotation since the last keyframe, rad; allowed 0.01..=1.57.
    pub rotation_rad: f64,
}

impl Default for KeyframeConfig {
    fn default() -> Self {
        KeyframeConfig {
            distance_m: 0.15,
            rotation_rad: 0.2,
        }
    }
}

/// `[daemon.pairing]`: matching frames to scans.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PairingConfig {
    /// Largest |frame stamp - scan stamp| of a pair, s; allowed 0.001..=0.5.
    pub tolerance_s: f64,
}

impl Default for PairingConfig {
    fn default() -> Self {
        PairingConfig { tolerance_s: 0.05 }
    }
}

impl PairingConfig {
    /// [`Self::tolerance_s`] as a duration.
    pub fn tolerance(&self) -> Duration {
        secs(self.tolerance_s)
    }
}

string_enum! {
    /// The LiDAR's handedness relative to the camera.
    pub enum Handedness {
        /// Estimated with the alignment (both kinds of hypotheses).
        Auto => "auto",
        /// The LiDAR's angles are counter-clockwise seen from above, as the
        /// camera's world (mounted upright, driver convention respected).
        Upright => "upright",
        /// Mirrored: mounted upside down, or a recording with the opposite
        /// angle sense (the paper's long corridor).
        Mirrored => "mirrored",
    }
}

/// `[daemon.alignment]`: hypothesis generation and evaluation (paper
/// sections II-C and II-D).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlignmentConfig {
    /// RANSAC iterations per hypothesis generation; the paper's budget is
    /// 25 (its section II-C). Allowed 1..=10000.
    pub ransac_iterations: u32,
    /// Epipolar inlier gate, pixels: a KLT pair is an inlier of a hypothesis
    /// when its first-order (Sampson) distance to the epipolar geometry of
    /// eq. 6-7 is below this. The paper's algebraic test `d^2 (p'^T F p)^2
    /// < tau` is the same constraint, but its scale grows with the baseline
    /// and the image position; the Sampson distance is in pixels whatever
    /// the keyframe spacing. 0.3..=10.
    pub epipolar_max_px: f64,
    /// Tilt of the camera between two keyframes that the planar motion
    /// does not model (the robot rocking on the floor), rad, allowed when a
    /// pair is tested against a live hypothesis; 0 disables it, at most
    /// 0.035 (2 degrees), kept below a knock of the mount.
    pub max_tilt_rad: f64,
    /// Hypotheses kept by the recursive RANSAC, 1..=64.
    pub max_hypotheses: u32,
    /// Keyframe pairs that rotate less than this are ill-conditioned for the
    /// motion-cue solver (eq. 3-5) and are not used, rad; 0.005..=1.0.
    pub min_pair_rotation_rad: f64,
    /// Force the LiDAR handedness, or estimate it.
    pub handedness: Handedness,
    /// The alignment is usable (camera poses, labels, camera-based
    /// localisation) only once 3 sigma of its camera rotation, from its own
    /// evidence, is below this, rad; 0.0005..=0.1 (0.8 degrees: with the
    /// 1.25x hysteresis a usable alignment is 3-sigma certain to be within
    /// 1 deg / 6 cm / 3 cm, docs/design.md §9.3).
    pub usable_rotation_3sigma_rad: f64,
    /// ... and 3 sigma of the camera's horizontal position below this, m;
    /// 0.001..=0.5.
    pub usable_position_3sigma_m: f64,
    /// ... and 3 sigma of the camera's height below this, m; 0.001..=0.5.
    pub usable_height_3sigma_m: f64,
    /// ... and its supporting keyframe pairs turned about at least this many
    /// distinct centres of rotation (not one arc); 1..=16.
    pub min_distinct_turns: u32,
    /// The paper's refinement (its section II-D): each keyframe's LiDAR
    /// points, projected as the walls' feet, are also pulled onto the image's
    /// ground-wall boundary segments (docs/design.md §6.6). Off by default:
    /// docs/results.md §4 says where it pays.
    pub refine_with_boundaries: bool,
}

impl Default for AlignmentConfig {
    fn default() -> Self {
        AlignmentConfig {
            ransac_iterations: 25,
            epipolar_max_px: 1.5,
            max_tilt_rad: 0.0175,
            max_hypotheses: 6,
            min_pair_rotation_rad: 0.0524,
            handedness: Handedness::Auto,
            usable_rotation_3sigma_rad: 0.013963,
            usable_position_3sigma_m: 0.05,
            usable_height_3sigma_m: 0.025,
            min_distinct_turns: 2,
            refine_with_boundaries: false,
        }
    }
}

/// `[daemon.publish]`: optional outputs (all off by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PublishConfig {
    /// Publish a segmentation label image per keyframe (about width x height
    /// bytes each).
    pub segmentation: bool,
}

/// `[daemon.localization]`: how keyframe poses are estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalizationConfig {
    /// Fuse the camera's top-down floor motion with the LiDAR odometry by
    /// information once the alignment is usable (what keeps a corridor's
    /// length right); `false` gives LiDAR-only poses.
    pub fuse_camera: bool,
    /// Keyframes in the sliding-window pose graph, 2..=64.
    pub window_keyframes: usize,
    /// Close loops: match the scan against the walls older keyframes saw
    /// when the robot is back where it has been, and correct the whole
    /// trajectory and map (docs/design.md §8.4).
    pub loop_closure: bool,
}

impl Default for LocalizationConfig {
    fn default() -> Self {
        LocalizationConfig {
            fuse_camera: true,
            window_keyframes: 10,
            loop_closure: true,
        }
    }
}

/// `[daemon.queues]`: bounded channels between the daemon's stages. When
/// one is full the oldest entry is dropped and counted in the status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QueueConfig {
    /// Scans waiting for pairing and odometry, 1..=4096.
    pub scans: usize,
    /// Frames waiting for pairing, 1..=4096.
    pub frames: usize,
    /// Keyframe candidates waiting for the engine, 1..=4096.
    pub keyframes: usize,
}

impl Default for QueueConfig {
    fn default() -> Self {
        QueueConfig {
            scans: 32,
            frames: 8,
            keyframes: 4,
        }
    }
}

/// `[daemon.watchdog]`: the systemd watchdog (`WatchdogSec=` sets the ping
/// interval through `WATCHDOG_USEC`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WatchdogConfig {
    /// Ping systemd when it asks for it.
    pub enabled: bool,
    /// Stop pinging when the engine has made no progress for this long while
    /// it has work, so systemd restarts a hung daemon, s; 0.5..=600.
    pub engine_stall_s: f64,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        WatchdogConfig {
            enabled: true,
            engine_stall_s: 5.0,
        }
    }
}

impl WatchdogConfig {
    /// [`Self::engine_stall_s`] as a duration.
    pub fn engine_stall(&self) -> Duration {
        secs(self.engine_stall_s)
    }
}

/// `[daemon.yielding]`: what gives way when the engine falls behind, so
/// the pose path (scan ingest, ICP, alignment tracking, pose publish) keeps
/// its deadline (docs/design.md §2.3).
///
/// Only the floor plan (the `layout` message) and the labels of a keyframe
/// are skipped: views of the map that change nothing. The keyframe still
/// goes into the map, its corners are still detected for the next
/// keyframe's tracking, and the alignment (what notices a knock of the
/// mount) runs on every keyframe; the next layout published is the same as
/// if nothing had been skipped. Skips are counted in the alignment status
/// (`layouts_skipped`, `labels_skipped`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct YieldingConfig {
    /// Skip a keyframe's layout and labels when, once its pose is
    /// published, the next keyframe is already waiting for the engine.
    pub on_backlog: bool,
    /// Also skip them when the pose came later than this after the scan
    /// arrived, s; 0 disables the budget, at most 10.
    pub pose_budget_s: f64,
}

impl Default for YieldingConfig {
    fn default() -> Self {
        YieldingConfig {
            on_backlog: true,
            pose_budget_s: 0.0,
        }
    }
}

impl YieldingConfig {
    /// [`Self::pose_budget_s`] as a duration; `None` when disabled.
    pub fn pose_budget(&self) -> Option<Duration> {
        (self.pose_budget_s > 0.0).then(|| secs(self.pose_budget_s))
    }
}

/// `[daemon.scheduling]`: the priority of the pose path's threads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SchedulingConfig {
    /// Real-time (`SCHED_FIFO`) priority the daemon gives its two pose-path
    /// threads (ingest and engine, and the engine's front-end helper), so a
    /// CPU-bound process beside it cannot delay a pose; 1..=99, or 0 to
    /// keep the scheduling the process was started with (the systemd unit's
    /// `CPUSchedulingPolicy=`). Needs `CAP_SYS_NICE` or an `RLIMIT_RTPRIO`
    /// of at least this (`LimitRTPRIO=`); when refused, the daemon says so
    /// and runs on at the priority it has.
    pub pose_priority: u32,
}

/// `[daemon]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DaemonConfig {
    /// Where the alignment and the map persist (systemd `StateDirectory=`).
    /// Relative paths are resolved against the config file's directory.
    pub state_dir: PathBuf,
    /// A sensor that published nothing for this long is reported stale, s;
    /// 0.05..=60.
    pub stale_sensor_timeout_s: f64,
    /// Camera intrinsics.
    pub intrinsics: IntrinsicsConfig,
    /// Keyframe selection.
    pub keyframe: KeyframeConfig,
    /// Scan-frame pairing.
    pub pairing: PairingConfig,
    /// Alignment search.
    pub alignment: AlignmentConfig,
    /// Optional outputs.
    pub publish: PublishConfig,
    /// Pose estimation (camera fusion, pose graph window).
    pub localization: LocalizationConfig,
    /// Stage queue depths.
    pub queues: QueueConfig,
    /// systemd watchdog.
    pub watchdog: WatchdogConfig,
    /// What gives way when the engine is behind.
    pub yielding: YieldingConfig,
    /// The pose path's thread priority.
    pub scheduling: SchedulingConfig,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            state_dir: PathBuf::from("/var/lib/layoutd"),
            stale_sensor_timeout_s: 1.0,
            intrinsics: IntrinsicsConfig::default(),
            keyframe: KeyframeConfig::default(),
            pairing: PairingConfig::default(),
            alignment: AlignmentConfig::default(),
            publish: PublishConfig::default(),
            localization: LocalizationConfig::default(),
            queues: QueueConfig::default(),
            watchdog: WatchdogConfig::default(),
            yielding: YieldingConfig::default(),
            scheduling: SchedulingConfig::default(),
        }
    }
}

impl DaemonConfig {
    /// [`Self::stale_sensor_timeout_s`] as a duration.
    pub fn stale_sensor_timeout(&self) -> Duration {
        secs(self.stale_sensor_timeout_s)
    }

    pub(crate) fn check(&self, c: &mut Checker<'_>) {
        c.path("state_dir", &self.state_dir, false);
        c.f64_in(
            "stale_sensor_timeout_s",
            self.stale_sensor_timeout_s,
            0.05,
            60.0,
            "s",
        );
        self.intrinsics.check(&mut c.table("intrinsics"));
        {
            let mut k = c.table("keyframe");
            k.f64_in("distance_m", self.keyframe.distance_m, 0.05, 1.0, "m");
            k.f64_in(
                "rotation_rad",
                self.keyframe.rotation_rad,
                0.01,
                1.57,
                "rad",
            );
        }
        c.table("pairing")
            .f64_in("tolerance_s", self.pairing.tolerance_s, 0.001, 0.5, "s");
        {
            let a = &self.alignment;
            let mut k = c.table("alignment");
            k.int_in("ransac_iterations", a.ransac_iterations, 1, 10_000, "");
            k.f64_in("epipolar_max_px", a.epipolar_max_px, 0.3, 10.0, "px");
            k.f64_in("max_tilt_rad", a.max_tilt_rad, 0.0, 0.035, "rad");
            k.int_in("max_hypotheses", a.max_hypotheses, 1, 64, "");
            k.f64_in(
                "min_pair_rotation_rad",
                a.min_pair_rotation_rad,
                0.005,
                1.0,
                "rad",
            );
            k.f64_in(
                "usable_rotation_3sigma_rad",
                a.usable_rotation_3sigma_rad,
                0.0005,
                0.1,
                "rad",
            );
            k.f64_in(
                "usable_position_3sigma_m",
                a.usable_position_3sigma_m,
                0.001,
                0.5,
                "m",
            );
            k.f64_in(
                "usable_height_3sigma_m",
                a.usable_height_3sigma_m,
                0.001,
                0.5,
                "m",
            );
            k.int_in("min_distinct_turns", a.min_distinct_turns, 1, 16, "");
        }
        c.table("localization").int_in(
            "window_keyframes",
            self.localization.window_keyframes,
            2,
            64,
            "",
        );
        {
            let q = &self.queues;
            let mut k = c.table("queues");
            k.int_in("scans", q.scans, 1, 4096, "");
            k.int_in("frames", q.frames, 1, 4096, "");
            k.int_in("keyframes", q.keyframes, 1, 4096, "");
        }
        c.table("watchdog").f64_in(
            "engine_stall_s",
            self.watchdog.engine_stall_s,
            0.5,
            600.0,
            "s",
        );
        c.table("yielding").f64_in(
            "pose_budget_s",
            self.yielding.pose_budget_s,
            0.0,
            10.0,
            "s (0 disables)",
        );
        c.table("scheduling").int_in(
            "pose_priority",
            self.scheduling.pose_priority,
            0,
            99,
            "(0 keeps the started scheduling)",
        );
    }
}
