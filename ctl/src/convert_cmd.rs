//! `layoutctl convert --dataset DIR --out F.mcap`: a dataset folder (the
//! paper's layout, the simulator's output) as a recording, so that the same
//! tools (Foxglove, `replay-driver --dataset F.mcap`, `layoutctl run`) take
//! it.
//!
//! Keyframe N becomes what `replay-driver --dataset DIR` publishes for it: a
//! scan (samples as f32, the first flagged as the revolution's start, a
//! range of 0 as no return, one instant: start = end, offsets 0) and a gray
//! frame, both with `sequence = N` and one CLOCK_MONOTONIC-like stamp,
//! `N x interval` (the dataset has no timestamps). Log times put keyframe 0
//! at `--start-unix-s` (default: now).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use layoutd_dataset::{load_keyframe, Dataset, Keyframe};
use layoutd_ipc::{
    FrameHeader, LidarSample, ScanHeader, ScanMode, FOURCC_GREY, SAMPLE_FLAG_NO_RETURN,
    SAMPLE_FLAG_SYNC, SCHEMA_VERSION,
};
use layoutd_record::foxglove::{FoxgloveEncoder, FoxgloveOptions, Intrinsics};
use layoutd_record::{meta, Message, SessionWriter, WriterOptions};

/// Arguments of `layoutctl convert`.
#[derive(Debug, clap::Args)]
pub struct ConvertArgs {
    /// Dataset folder.
    #[arg(long)]
    pub dataset: PathBuf,
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Time between keyframes, s (as `replay-driver --interval-s`).
    #[arg(long, default_value_t = 0.5)]
    pub interval_s: f64,
    /// Unix time of keyframe 0, s (default: now).
    #[arg(long)]
    pub start_unix_s: Option<f64>,
    /// Width of the Foxglove JPEG images, px (0: the images' own size).
    #[arg(long, default_value_t = 640)]
    pub image_width: u32,
    /// Raw layoutd channels only.
    #[arg(long)]
    pub raw_only: bool,
    /// Header `device_id` of scans and frames.
    #[arg(long, default_value_t = 0)]
    pub device_id: u32,
}

/// The scan and frame messages of one keyframe, as the replay publishes them.
pub fn keyframe_messages(kf: &Keyframe, stamp_ns: u64, device_id: u32) -> [Message; 2] {
    let samples: Vec<LidarSample> = kf
        .returns
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let mut flags = if i == 0 { SAMPLE_FLAG_SYNC } else { 0 };
            if r.range <= 0.0 {
                flags |= SAMPLE_FLAG_NO_RETURN;
            }
            LidarSample {
                angle_rad: r.angle as f32,
                range_m: r.range as f32,
                offset_ns: 0,
                quality: r.quality,
                flags,
                _reserved: 0,
            }
        })
        .collect();
    let (w, h) = kf.image.dimensions();
    let n = w as usize * h as usize;
    [
        Message::Scan {
            header: ScanHeader {
                schema_version: SCHEMA_VERSION,
                device_id,
                sequence: kf.index,
                stamp_start_ns: stamp_ns,
                stamp_end_ns: stamp_ns,
                sample_count: samples.len() as u32,
                scan_mode: ScanMode::Replay as u32,
                lost_samples: 0,
                _reserved: 0,
            },
            samples,
        },
        Message::Frame {
            header: FrameHeader {
                schema_version: SCHEMA_VERSION,
                device_id,
                sequence: kf.index,
                stamp_ns,
                width: w,
                height: h,
                stride: w,
                fourcc: FOURCC_GREY,
                dropped_frames: 0,
                payload_len: n as u64,
            },
            pixels: kf.image.as_raw().clone(),
        },
    ]
}

/// Runs `layoutctl convert`.
pub fn run(config: Option<&PathBuf>, a: &ConvertArgs) -> anyhow::Result<ExitCode> {
    if !(a.interval_s.is_finite() && a.interval_s > 0.0) {
        anyhow::bail!(
            "--interval-s must be a positive number of seconds, got {}",
            a.interval_s
        );
    }
    let cfg = match config {
        Some(p) => layoutd_config::load_file(p).map_err(|e| anyhow::anyhow!("{e}"))?,
        None => layoutd_config::Config::default(),
    };
    let ds = Dataset::open(&a.dataset)
        .with_context(|| format!("opening dataset {}", a.dataset.display()))?;
    let start_unix_ns = match a.start_unix_s {
        Some(s) if s.is_finite() && s >= 0.0 => (s * 1e9) as u64,
        Some(s) => anyhow::bail!("--start-unix-s must be a non-negative number, got {s}"),
        None => std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64),
    };
    let interval_ns = (a.interval_s * 1e9) as u64;
    // Stamps from one interval on (0 is "no stamp" in the messages).
    let offset = start_unix_ns as i64 - interval_ns as i64;
    let mut w = SessionWriter::create(&a.out, WriterOptions::default())?;
    w.metadata(
        meta::VERSIONS,
        BTreeMap::from([
            ("layoutd".into(), env!("CARGO_PKG_VERSION").into()),
            ("schema".into(), SCHEMA_VERSION.to_string()),
            ("recorder".into(), "layoutctl convert".into()),
            ("dataset".into(), a.dataset.display().to_string()),
            ("interval_s".into(), a.interval_s.to_string()),
        ]),
    )?;
    let mut cfg_meta = BTreeMap::new();
    match config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            cfg_meta.insert("path".to_string(), p.display().to_string());
            cfg_meta.insert("text".to_string(), text);
        }
        None => {
            cfg_meta.insert("source".to_string(), "built-in defaults".to_string());
        }
    }
    w.metadata(meta::CONFIG, cfg_meta)?;
    w.metadata(
        meta::CLOCK,
        BTreeMap::from([
            ("mono_to_unix_ns".into(), offset.to_string()),
            ("source".into(), "layoutctl convert".into()),
        ]),
    )?;
    let i = cfg.daemon.intrinsics;
    let encoder = (!a.raw_only).then(|| {
        FoxgloveEncoder::new(FoxgloveOptions {
            image_width: (a.image_width > 0).then_some(a.image_width),
            jpeg_quality: 80,
            intrinsics: Some(Intrinsics {
                fx: i.fx,
                fy: i.fy,
                cx: i.cx,
                cy: i.cy,
                skew: i.skew,
                width: i.width,
                height: i.height,
            }),
        })
    });
    let (mut converted, mut skipped) = (0u64, 0u64);
    for (k, files) in ds.keyframes.iter().enumerate() {
        let kf = match load_keyframe(files) {
            Ok(kf) => kf,
            Err(e) => {
                eprintln!("layoutctl: skipping keyframe {}: {e}", files.index);
                skipped += 1;
                continue;
            }
        };
        let stamp = (k as u64 + 1) * interval_ns;
        let log_time = stamp.saturating_add_signed(offset);
        for m in keyframe_messages(&kf, stamp, a.device_id) {
            w.write_raw(&m, log_time)?;
            if let Some(enc) = &encoder {
                for e in enc.encode(&m, log_time)? {
                    w.write(e.topic, &e.schema, e.encoding, &e.data, log_time, stamp)?;
                }
            }
        }
        converted += 1;
    }
    let parts = w.finish()?;
    println!(
        "{}: {converted} keyframes{}",
        parts
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        if skipped > 0 {
            format!(" ({skipped} skipped)")
        } else {
            String::new()
        }
    );
    Ok(ExitCode::SUCCESS)
}
