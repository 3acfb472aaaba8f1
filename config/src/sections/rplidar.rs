//! `[rplidar]`: the RPLIDAR serial driver (`rplidar-driver`).

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::common::{secs, Backoff};
use crate::check::{quote, Checker};
use crate::error::ErrorKind;
use crate::strenum::string_enum;

/// Baud rates the RPLIDAR family uses (docs/design.md §3.5). 256000 and
/// 1000000 are non-standard rates that `serialport` sets through termios2.
pub const ALLOWED_BAUDS: [u32; 4] = [115_200, 256_000, 460_800, 1_000_000];

/// Longest scan-mode name: the device sends names NUL-padded in a
/// LIDAR_CONF answer of a few dozen bytes; 63 is generous.
pub const MAX_SCAN_MODE_NAME_LEN: usize = 63;

string_enum! {
    /// The device model, which fixes the baud rate and how the motor is
    /// driven (DTR for the A1, SET_MOTOR_PWM for the A2/A3).
    pub enum LidarModel {
        /// Decided from the device's INFO answer; any allowed baud.
        Auto => "auto",
        /// A1 (A1M8): 115200 baud, motor on DTR.
        A1 => "a1",
        /// A2 (A2M4/M6/M8 at 115200, A2M7/M12 at 256000).
        A2 => "a2",
        /// A3 (A3M1): 256000 baud. The robot's LiDAR.
        A3 => "a3",
        /// C1: 460800 baud.
        C1 => "c1",
        /// S1: 256000 baud.
        S1 => "s1",
        /// S2: 1000000 baud.
        S2 => "s2",
        /// S3: 1000000 baud.
        S3 => "s3",
    }
}

impl LidarModel {
    /// The baud rates this model talks at (docs/design.md §3.5).
    pub fn bauds(self) -> &'static [u32] {
        match self {
            LidarModel::Auto => &ALLOWED_BAUDS,
            LidarModel::A1 => &[115_200],
            LidarModel::A2 => &[115_200, 256_000],
            LidarModel::A3 | LidarModel::S1 => &[256_000],
            LidarModel::C1 => &[460_800],
            LidarModel::S2 | LidarModel::S3 => &[1_000_000],
        }
    }
}

/// Which scan mode to start: the device's typical one, or one by name.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ScanMode {
    /// The mode the device reports as typical (LIDAR_CONF 0x7C); for an A3
    /// that is "Sensitivity". Written `"typical"`.
    Typical,
    /// A mode by the name the device reports (SCAN_MODE_NAME), compared
    /// case-insensitively: "Standard", "Express", "Boost", "Sensitivity",
    /// "Stability", "DenseBoost", ...
    Named(String),
}

impl ScanMode {
    /// The TOML spelling.
    pub fn as_str(&self) -> &str {
        match self {
            ScanMode::Typical => "typical",
            ScanMode::Named(n) => n,
        }
    }

    /// Whether `device_name` (as the device reports it, NULs trimmed) is
    /// this mode. `Typical` matches nothing by name.
    pub fn matches(&self, device_name: &str) -> bool {
        match self {
            ScanMode::Typical => false,
            ScanMode::Named(n) => n.eq_ignore_ascii_case(device_name.trim_end_matches('\0')),
        }
    }
}

impl std::str::FromStr for ScanMode {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(if s.eq_ignore_ascii_case("typical") {
            ScanMode::Typical
        } else {
            ScanMode::Named(s.to_string())
        })
    }
}

impl std::fmt::Display for ScanMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Serialize for ScanMode {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for ScanMode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        let Ok(mode) = s.parse();
        Ok(mode)
    }
}

/// `[rplidar.timeouts]`, s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RplidarTimeouts {
    /// Wait for the answer to a request (INFO, HEALTH, LIDAR_CONF, ...).
    /// The SDK uses 2 s, 0.5 s for the probes at connect.
    pub response_s: f64,
    /// Wait for the first measurement after starting a scan: the device holds
    /// data until the motor is stable (allow 3 s, docs/design.md §3.5).
    pub first_scan_s: f64,
    /// While scanning, no bytes for this long means the device is gone or
    /// stuck: reconnect.
    pub stall_s: f64,
}

impl Default for RplidarTimeouts {
    fn default() -> Self {
        RplidarTimeouts {
            response_s: 1.0,
            first_scan_s: 3.0,
            stall_s: 1.0,
        }
    }
}

impl RplidarTimeouts {
    /// [`Self::response_s`] as a duration.
    pub fn response(&self) -> Duration {
        secs(self.response_s)
    }
    /// [`Self::first_scan_s`] as a duration.
    pub fn first_scan(&self) -> Duration {
        secs(self.first_scan_s)
    }
    /// [`Self::stall_s`] as a duration.
    pub fn stall(&self) -> Duration {
        secs(self.stall_s)
    }

    fn check(&self, c: &mut Checker<'_>) {
        c.f64_in("response_s", self.response_s, 0.05, 10.0, "s");
        c.f64_in("first_scan_s", self.first_scan_s, 0.5, 30.0, "s");
        c.f64_in("stall_s", self.stall_s, 0.1, 30.0, "s");
    }
}

/// `[rplidar]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RplidarConfig {
    /// Serial device, absolute; prefer the stable `/dev/serial/by-id/...`
    /// name over `/dev/ttyUSB0`, which changes with plug order.
    pub port: PathBuf,
    /// Line rate, 8N1, no flow control: one of [`ALLOWED_BAUDS`], and one of
    /// [`LidarModel::bauds`] when the model is given.
    pub baud: u32,
    /// Device model, or `auto` (from INFO).
    pub model: LidarModel,
    /// Scan mode to start.
    pub scan_mode: ScanMode,
    /// Motor PWM duty for SET_MOTOR_PWM (A2/A3), 0..=1023; 660 gives about
    /// 10 Hz on an A3; 0 stops the motor. Ignored by DTR-driven models.
    pub motor_pwm: u16,
    /// Samples with a lower quality byte are flagged invalid (0 keeps all).
    pub min_quality: u8,
    /// Written into every scan header, to tell LiDARs apart.
    pub device_id: u32,
    /// Timeouts.
    pub timeouts: RplidarTimeouts,
    /// Delay between reconnect attempts after an I/O error or unplug.
    pub reconnect: Backoff,
}

impl Default for RplidarConfig {
    fn default() -> Self {
        RplidarConfig {
            port: PathBuf::from("/dev/ttyUSB0"),
            baud: 256_000,
            model: LidarModel::Auto,
            scan_mode: ScanMode::Typical,
            motor_pwm: 660,
            min_quality: 0,
            device_id: 0,
            timeouts: RplidarTimeouts::default(),
            reconnect: Backoff::default(),
        }
    }
}

impl RplidarConfig {
    pub(crate) fn check(&self, c: &mut Checker<'_>) {
        c.path("port", &self.port, true);
        if !ALLOWED_BAUDS.contains(&self.baud) {
            c.fail(
                "baud",
                Some(self.baud.to_string()),
                ErrorKind::InvalidValue,
                format!(
                    "must be one of {} (RPLIDAR line rates)",
                    list(&ALLOWED_BAUDS)
                ),
            );
        } else if !self.model.bauds().contains(&self.baud) {
            c.fail(
                "baud",
                Some(self.baud.to_string()),
                ErrorKind::Inconsistent,
                format!(
                    "model \"{}\" talks at {} baud; set that or model = \"auto\"",
                    self.model,
                    list(self.model.bauds())
                ),
            );
        }
        if let ScanMode::Named(name) = &self.scan_mode {
            let printable = name.bytes().all(|b| (0x20..0x7f).contains(&b));
            if name.trim().is_empty() || !printable || name.len() > MAX_SCAN_MODE_NAME_LEN {
                c.fail(
                    "scan_mode",
                    Some(quote(name)),
                    ErrorKind::InvalidValue,
                    format!(
                        "must be \"typical\" or a mode name the device reports (\"Standard\", \
                         \"Express\", \"Boost\", \"Sensitivity\", \"Stability\", ...): 1..={MAX_SCAN_MODE_NAME_LEN} \
                         printable ASCII characters"
                    ),
                );
            }
        }
        c.int_in("motor_pwm", self.motor_pwm, 0, 1023, "");
        self.timeouts.check(&mut c.table("timeouts"));
        self.reconnect.check(&mut c.table("reconnect"));
    }
}

fn list(v: &[u32]) -> String {
    match v {
        [one] => one.to_string(),
        _ => v.iter().map(u32::to_string).collect::<Vec<_>>().join(", "),
    }
}
