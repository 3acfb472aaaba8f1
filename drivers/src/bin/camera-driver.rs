//! `camera-driver`: a V4L2 camera into the layoutd frame service.
//!
//! Reads `[ipc]`, `[log]` and `[camera]` of the config (`--config`, else
//! /etc/layoutd/layoutd.toml when it exists, else the defaults); the flags
//! override single keys. Exits 0 on SIGINT/SIGTERM, 1 on a fatal error (the
//! device will not do what the config asks). A missing or unplugged device
//! is waited for.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use layoutd_config::{Config, PixelFormat};
use layoutd_drivers::camera::{CameraDriver, CaptureSettings};
use layoutd_ipc::transport::{FrameGeometry, Ipc, IpcOptions};

#[derive(Parser, Debug)]
#[command(
    version,
    about = "V4L2 camera driver: publishes 8-bit gray frames on ROOT/frame"
)]
struct Args {
    /// Config file (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override `camera.device` (absolute path or /dev/v4l/by-id name).
    #[arg(long)]
    device: Option<PathBuf>,
    /// Override `camera.pixel_format` (GREY, YUYV, MJPG).
    #[arg(long)]
    format: Option<String>,
    /// Override `camera.width`.
    #[arg(long)]
    width: Option<u32>,
    /// Override `camera.height`.
    #[arg(long)]
    height: Option<u32>,
    /// Override `camera.fps`.
    #[arg(long)]
    fps: Option<u32>,
    /// Override `camera.device_id`.
    #[arg(long)]
    device_id: Option<u32>,
    /// Override `ipc.root`.
    #[arg(long)]
    root: Option<String>,
}

fn load(args: &Args) -> anyhow::Result<Config> {
    let (mut cfg, path) = layoutd_drivers::cli::load_config(args.config.as_deref())?;
    if let Some(d) = &args.device {
        cfg.camera.device = d.clone();
    }
    if let Some(f) = &args.format {
        cfg.camera.pixel_format = match f.to_ascii_uppercase().as_str() {
            "GREY" | "GRAY" => PixelFormat::Grey,
            "YUYV" => PixelFormat::Yuyv,
            "MJPG" | "MJPEG" => PixelFormat::Mjpg,
            other => anyhow::bail!("--format {other:?}: must be GREY, YUYV or MJPG"),
        };
    }
    if let Some(v) = args.width {
        cfg.camera.width = v;
    }
    if let Some(v) = args.height {
        cfg.camera.height = v;
    }
    if let Some(v) = args.fps {
        cfg.camera.fps = v;
    }
    if let Some(v) = args.device_id {
        cfg.camera.device_id = v;
    }
    if let Some(r) = &args.root {
        cfg.ipc.root = r.clone();
    }
    // Keep the frame capacity consistent with a size given on the command line.
    cfg.camera.max_frame_bytes = cfg
        .camera
        .max_frame_bytes
        .max(cfg.camera.gray_frame_bytes());
    layoutd_drivers::cli::validate(&cfg, path.as_deref())?;
    Ok(cfg)
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = load(&args)?;
    // One driver per device and per root's frame service (until exit).
    let _locks = layoutd_ipc::lock::take_instance_locks(
        cfg.ipc.iceoryx2_config_path(),
        &cfg.ipc.root,
        &["frame"],
        Some(&cfg.camera.device),
    )?;
    layoutd_drivers::cli::init_logging(&cfg);
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let ipc = Ipc::open_with(
        &cfg.ipc.root,
        &IpcOptions::new("camera-driver").iceoryx2_config(cfg.ipc.iceoryx2_config_path()),
    )?;
    let publisher = ipc.frame_publisher(FrameGeometry {
        width: cfg.camera.width,
        height: cfg.camera.height,
        bytes_per_pixel: 1,
    })?;
    let settings = CaptureSettings::from_config(&cfg.camera);
    tracing::info!(device = %settings.path.display(), root = %cfg.ipc.root, "camera-driver starting");
    let mut driver = CameraDriver::new(settings, publisher, stop);
    // The capture loop has no hook to beat from: the watchdog proves the
    // process alive; stalls and unplugs are the driver's own to recover.
    let notifier = layoutd_drivers::notify::Notifier::ready(Duration::MAX);
    let result = driver.run();
    notifier.stopping();
    tracing::info!(
        published = driver.published(),
        dropped = driver.dropped(),
        "camera-driver stopping"
    );
    result.map_err(|e| {
        tracing::error!(error = %e, "camera-driver failed");
        anyhow::anyhow!("{e}")
    })
}
