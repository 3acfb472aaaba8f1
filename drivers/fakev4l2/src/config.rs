//! The fake device's configuration, from `LAYOUTD_FAKEV4L2_*` environment
//! variables (see the crate docs for the table).

use crate::abi::{fourcc, PIX_GREY, PIX_MJPG, PIX_YUYV};
use crate::frames::first_image_size;
use std::path::PathBuf;

/// Prefix of every variable.
pub const ENV_PREFIX: &str = "LAYOUTD_FAKEV4L2_";

/// Where the frames come from (defined with the frames, which read it).
pub use crate::frames::Source;

/// How frames are paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// A frame every period on a fixed clock; lost when no buffer is queued.
    Realtime,
    /// The next frame as soon as a buffer is queued.
    Asap,
}

/// The fake device's settings.
#[derive(Debug, Clone)]
pub struct Config {
    /// Device path served.
    pub path: String,
    /// Formats enumerated, first = default.
    pub formats: Vec<u32>,
    /// Formats enumerated but refused by `S_FMT`.
    pub refuse: Vec<u32>,
    /// Refusal with EINVAL instead of adjusting.
    pub refuse_einval: bool,
    /// Frame size.
    pub width: u32,
    /// Frame size.
    pub height: u32,
    /// Extra bytes per row for GREY and YUYV.
    pub pad: u32,
    /// Frame rates, first = default.
    pub fps: Vec<u32>,
    /// Frame source.
    pub source: Source,
    /// Pacing.
    pub pacing: Pacing,
    /// Maximum buffers.
    pub max_buffers: u32,
    /// Every K-th frame lost.
    pub drop_every: Option<u64>,
    /// Stall after N frames.
    pub stall_after: Option<u64>,
    /// Stall length, ns.
    pub stall_ns: u64,
    /// Unplug after N frames.
    pub unplug_after: Option<u64>,
    /// Replug after this long, ns.
    pub replug_ns: Option<u64>,
    /// Advertise VIDEO_CAPTURE.
    pub cap_capture: bool,
    /// Advertise STREAMING.
    pub cap_streaming: bool,
    /// Advertise READWRITE.
    pub cap_readwrite: bool,
    /// No stderr messages.
    pub quiet: bool,
    /// Problems found while reading the variables (reported at the first open).
    pub warnings: Vec<String>,
}

fn parse_fourcc(s: &str) -> Option<u32> {
    let s = s.trim().to_ascii_uppercase();
    let s = if s == "MJPEG" { "MJPG".to_string() } else { s };
    let b = s.as_bytes();
    (b.len() == 4).then(|| fourcc(&[b[0], b[1], b[2], b[3]]))
}

impl Config {
    /// Reads the configuration through `get` (the environment in the shim).
    pub fn from_lookup(get: impl Fn(&str) -> Option<String>) -> Config {
        let mut warnings = Vec::new();
        let var = |name: &str| get(&format!("{ENV_PREFIX}{name}")).filter(|v| !v.trim().is_empty());
        let num = |name: &str, warnings: &mut Vec<String>| -> Option<u64> {
            let v = var(name)?;
            match v.trim().parse::<u64>() {
                Ok(n) => Some(n),
                Err(_) => {
                    warnings.push(format!("{ENV_PREFIX}{name}={v:?} is not a number; ignored"));
                    None
                }
            }
        };
        let fourccs = |name: &str, default: &[u32], warnings: &mut Vec<String>| -> Vec<u32> {
            match var(name) {
                None => default.to_vec(),
                Some(v) => v
                    .split(',')
                    .filter(|s| !s.trim().is_empty())
                    .filter_map(|s| {
                        let f = parse_fourcc(s);
                        if f.is_none() {
                            warnings.push(format!(
                                "{ENV_PREFIX}{name}: {s:?} is not a FourCC; ignored"
                            ));
                        }
                        f
                    })
                    .collect(),
            }
        };
        let mut formats = fourccs("FORMATS", &[PIX_GREY, PIX_YUYV, PIX_MJPG], &mut warnings);
        formats.retain(|f| {
            let ok = [PIX_GREY, PIX_YUYV, PIX_MJPG].contains(f);
            if !ok {
                warnings.push(format!(
                    "{ENV_PREFIX}FORMATS: {} is not served (GREY, YUYV, MJPG); ignored",
                    crate::abi::fourcc_str(*f)
                ));
            }
            ok
        });
        if formats.is_empty() {
            formats.push(PIX_GREY);
        }
        let refuse = fourccs("REFUSE", &[], &mut warnings);
        let source = match var("SOURCE") {
            None => Source::Pattern,
            Some(s) if s.trim() == "pattern" => Source::Pattern,
            Some(s) => Source::Dir(PathBuf::from(s.trim())),
        };
        let (dw, dh) = match &source {
            Source::Dir(d) => first_image_size(d).unwrap_or((640, 480)),
            Source::Pattern => (640, 480),
        };
        let width = num("WIDTH", &mut warnings).map_or(dw, |v| v as u32).max(2) & !1;
        let height = num("HEIGHT", &mut warnings).map_or(dh, |v| v as u32).max(1);
        let fps: Vec<u32> = match var("FPS") {
            None => vec![30, 15],
            Some(v) => v
                .split(',')
                .filter_map(|s| s.trim().parse::<u32>().ok().filter(|&f| f > 0))
                .collect(),
        };
        let fps = if fps.is_empty() { vec![30] } else { fps };
        let pacing = match var("PACING").as_deref().map(str::trim) {
            Some("asap") => Pacing::Asap,
            Some("realtime") | None => Pacing::Realtime,
            Some(other) => {
                warnings.push(format!(
                    "{ENV_PREFIX}PACING={other:?}: want realtime or asap"
                ));
                Pacing::Realtime
            }
        };
        let caps = var("CAPS").unwrap_or_else(|| "capture,streaming".into());
        let has = |c: &str| caps.split(',').any(|s| s.trim() == c);
        Config {
            path: var("PATH").unwrap_or_else(|| "/dev/video42".into()),
            formats,
            refuse,
            refuse_einval: var("REFUSE_MODE").as_deref().map(str::trim) == Some("einval"),
            width,
            height,
            pad: num("PAD", &mut warnings).unwrap_or(0) as u32,
            fps,
            source,
            pacing,
            max_buffers: num("MAX_BUFFERS", &mut warnings).unwrap_or(8).clamp(1, 32) as u32,
            drop_every: num("DROP_EVERY", &mut warnings).filter(|&k| k >= 2),
            stall_after: num("STALL_AFTER", &mut warnings),
            stall_ns: num("STALL_MS", &mut warnings).unwrap_or(1000) * 1_000_000,
            unplug_after: num("UNPLUG_AFTER", &mut warnings),
            replug_ns: num("REPLUG_MS", &mut warnings).map(|ms| ms * 1_000_000),
            cap_capture: has("capture"),
            cap_streaming: has("streaming"),
            cap_readwrite: has("readwrite"),
            quiet: var("QUIET").as_deref() == Some("1"),
            warnings,
        }
    }

    /// The configuration from the process environment.
    pub fn from_env() -> Config {
        Config::from_lookup(|k| std::env::var(k).ok())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn defaults_and_overrides() {
        let c = Config::from_lookup(|_| None);
        assert_eq!(c.path, "/dev/video42");
        assert_eq!(c.formats, vec![PIX_GREY, PIX_YUYV, PIX_MJPG]);
        assert_eq!((c.width, c.height), (640, 480));
        assert_eq!(c.pacing, Pacing::Realtime);
        let env: HashMap<String, String> = [
            ("LAYOUTD_FAKEV4L2_FORMATS", "yuyv,mjpeg,XRGB"),
            ("LAYOUTD_FAKEV4L2_WIDTH", "321"),
            ("LAYOUTD_FAKEV4L2_UNPLUG_AFTER", "10"),
            ("LAYOUTD_FAKEV4L2_REPLUG_MS", "250"),
            ("LAYOUTD_FAKEV4L2_FPS", "x"),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
        let c = Config::from_lookup(|k| env.get(k).cloned());
        assert_eq!(c.formats, vec![PIX_YUYV, PIX_MJPG]);
        assert_eq!(c.width, 320, "YUYV needs an even width");
        assert_eq!(c.unplug_after, Some(10));
        assert_eq!(c.replug_ns, Some(250_000_000));
        assert_eq!(c.fps, vec![30]);
        assert_eq!(c.warnings.len(), 1, "{:?}", c.warnings);
    }
}
