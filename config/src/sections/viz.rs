//! `[viz]`: `layoutd-viz`, the live view: a Foxglove WebSocket server
//! (Foxglove, Lichtblick) with the channels the recorder writes, plus the
//! calibration check. Loopback only unless `bind` says otherwise: the
//! server has no authentication. Every key takes effect at its start
//! ([restart]).

use std::net::IpAddr;

use serde::{Deserialize, Serialize};

use crate::check::{quote, Checker};
use crate::error::ErrorKind;
use crate::strenum::string_enum;

string_enum! {
    /// Which camera frames the view sends.
    pub enum VizFrames {
        /// None (scans, poses, the map and the status only).
        None => "none",
        /// The frames the daemon paired with its keyframes (and the
        /// calibration check, drawn on them).
        Keyframes => "keyframes",
    }
}

/// Widest JPEG accepted, px.
pub const MAX_VIZ_IMAGE_WIDTH: u32 = 7680;

/// `[viz]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VizConfig {
    /// The IP address the server listens on: `127.0.0.1` (this machine
    /// only), `0.0.0.0` or `::` (every interface), or one interface's.
    pub bind: String,
    /// The TCP port, 0..=65535; 0: any free port (logged at start).
    pub port: u16,
    /// Which frames are sent.
    pub frames: VizFrames,
    /// JPEG images (frames, calibration check) at most this wide, px,
    /// 16..=7680, scaled keeping the aspect; 0: the frames' own size.
    pub image_width: u32,
    /// JPEG quality, 1..=100.
    pub jpeg_quality: u32,
    /// Send the calibration check (`/calibration/check`): the keyframe's
    /// image with its scan drawn at the walls' feet through the current
    /// alignment (needs `frames = "keyframes"`).
    pub calibration_check: bool,
    /// Messages queued per client before the oldest are dropped, 16..=65536.
    pub client_backlog: u32,
}

impl Default for VizConfig {
    fn default() -> Self {
        VizConfig {
            bind: "127.0.0.1".into(),
            port: 8765,
            frames: VizFrames::Keyframes,
            image_width: 640,
            jpeg_quality: 80,
            calibration_check: true,
            client_backlog: 1024,
        }
    }
}

impl VizConfig {
    /// The bind address, when it is one.
    pub fn bind_addr(&self) -> Option<IpAddr> {
        self.bind.parse().ok()
    }

    pub(crate) fn check(&self, c: &mut Checker<'_>) {
        if self.bind_addr().is_none() {
            c.fail(
                "bind",
                Some(quote(&self.bind)),
                ErrorKind::InvalidValue,
                "must be an IP address without a port, e.g. \"127.0.0.1\" (this machine only) or \"0.0.0.0\" (every interface); the port is `port`",
            );
        }
        if self.image_width != 0 && !(16..=MAX_VIZ_IMAGE_WIDTH).contains(&self.image_width) {
            c.fail(
                "image_width",
                Some(self.image_width.to_string()),
                ErrorKind::OutOfRange,
                format!("must be 0 (the frames' own size) or within 16..={MAX_VIZ_IMAGE_WIDTH} px"),
            );
        }
        c.int_in("jpeg_quality", self.jpeg_quality, 1, 100, "");
        c.int_in("client_backlog", self.client_backlog, 16, 65536, "");
        if self.calibration_check && self.frames == VizFrames::None {
            c.fail(
                "calibration_check",
                Some("true".into()),
                ErrorKind::Inconsistent,
                "needs frames = \"keyframes\" (it is drawn on the keyframes' images); set it to false with frames = \"none\"",
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_and_bad_values_are_named() {
        let mut out = Vec::new();
        VizConfig::default().check(&mut Checker::new(&mut out).table("viz"));
        assert!(out.is_empty(), "{out:?}");
        assert_eq!(
            VizConfig::default().bind_addr(),
            Some(IpAddr::from([127, 0, 0, 1])),
            "loopback only by default"
        );

        let bad = VizConfig {
            bind: "localhost:8765".into(),
            image_width: 8,
            jpeg_quality: 0,
            frames: VizFrames::None,
            ..Default::default()
        };
        let mut out = Vec::new();
        bad.check(&mut Checker::new(&mut out).table("viz"));
        let keys: Vec<&str> = out.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "viz.bind",
                "viz.image_width",
                "viz.jpeg_quality",
                "viz.calibration_check"
            ]
        );
        assert_eq!(out[0].value.as_deref(), Some("\"localhost:8765\""));
        let ok = VizConfig {
            bind: "::".into(),
            image_width: 0,
            ..Default::default()
        };
        let mut out = Vec::new();
        ok.check(&mut Checker::new(&mut out).table("viz"));
        assert!(out.is_empty(), "{out:?}");
    }
}
