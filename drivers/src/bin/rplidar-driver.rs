//! `rplidar-driver`: reads an RPLIDAR over a serial port and publishes every
//! revolution as a LiDAR scan message (`<root>/scan`: `ScanHeader` +
//! `[LidarSample]`, counter-clockwise angles, CLOCK_MONOTONIC stamps).
//!
//! Config: the `[rplidar]`, `[ipc]` and `[log]` sections of the layoutd TOML
//! config (`--config`, else /etc/layoutd/layoutd.toml when it exists, else
//! defaults); `--port`, `--baud`, `--mode` override it. `--probe` prints the
//! device's info, health and scan modes and exits.
//!
//! It survives USB unplug/replug (reopens the same path with backoff), a
//! device left streaming by a crashed process (STOP + flush at connect) and a
//! Protection Stop (RESET). Exit codes: 0 on SIGINT/SIGTERM, 1 on permanent
//! errors (permission, unknown mode, bad config), 2 when `--probe` fails.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use layoutd_config::{Config, LidarModel, ScanMode as ConfigScanMode};
use layoutd_drivers::rplidar::scan::to_scan_message;
use layoutd_drivers::rplidar::session::{
    supervise, ModeSelect, ReconnectPolicy, Session, SessionConfig, SupervisorEvent, Timeouts,
};
use layoutd_ipc::transport::{Ipc, IpcOptions};
use layoutd_ipc::LidarSample;
use tracing::{error, info, warn};

#[derive(Debug, Parser)]
#[command(
    name = "rplidar-driver",
    version,
    about = "RPLIDAR serial driver: publishes LiDAR scans over iceoryx2"
)]
struct Args {
    /// layoutd config file (TOML); default /etc/layoutd/layoutd.toml if present.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Serial port (overrides rplidar.port), e.g. /dev/serial/by-id/usb-Silicon_Labs_CP2102...
    #[arg(long)]
    port: Option<PathBuf>,
    /// Baud rate (overrides rplidar.baud).
    #[arg(long)]
    baud: Option<u32>,
    /// Scan mode: "typical", a name ("Sensitivity") or a device mode id (overrides rplidar.scan_mode).
    #[arg(long)]
    mode: Option<String>,
    /// Print device info, health and scan modes, then exit.
    #[arg(long)]
    probe: bool,
    /// Service root (overrides ipc.root).
    #[arg(long)]
    root: Option<String>,
}

fn main() {
    let args = Args::parse();
    // One driver per serial device and per root's scan service, held until
    // the process ends (the kernel releases them however it ends).
    let _locks = match load_config(&args).and_then(|cfg| {
        let roles: &[&str] = if args.probe { &[] } else { &["scan"] };
        layoutd_ipc::lock::take_instance_locks(
            cfg.ipc.iceoryx2_config.as_deref(),
            &cfg.ipc.root,
            roles,
            Some(&cfg.rplidar.port),
        )
        .map_err(anyhow::Error::from)
    }) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("rplidar-driver: {e:#}");
            std::process::exit(1);
        }
    };
    let code = match run(args) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("rplidar-driver: {e:#}");
            1
        }
    };
    std::process::exit(code);
}

fn load_config(args: &Args) -> Result<Config> {
    let (mut cfg, _path) = layoutd_drivers::cli::load_config(args.config.as_deref())?;
    if let Some(p) = &args.port {
        cfg.rplidar.port = p.clone();
    }
    if let Some(b) = args.baud {
        cfg.rplidar.baud = b;
    }
    if let Some(m) = &args.mode {
        cfg.rplidar.scan_mode = m.parse().unwrap_or(ConfigScanMode::Typical);
    }
    if let Some(r) = &args.root {
        cfg.ipc.root = r.clone();
    }
    // Overrides are checked like the file (e.g. a --baud the model cannot do);
    // the port path is not required to exist: it may be unplugged right now.
    if let Err(errs) = cfg.validate("command line") {
        let real: Vec<_> = errs
            .errors
            .iter()
            .filter(|e| e.key.as_deref() != Some("rplidar.port"))
            .collect();
        if let Some(e) = real.first() {
            anyhow::bail!("{e}");
        }
    }
    Ok(cfg)
}

fn session_config(cfg: &Config, mode_arg: Option<&str>) -> SessionConfig {
    let r = &cfg.rplidar;
    let mode = match mode_arg {
        // A number on the command line is a device mode id.
        Some(m) => m.parse().unwrap_or_default(),
        None => match &r.scan_mode {
            ConfigScanMode::Typical => ModeSelect::Typical,
            ConfigScanMode::Named(n) => ModeSelect::Name(n.clone()),
        },
    };
    let fallbacks = match r.model {
        LidarModel::Auto => layoutd_config::ALLOWED_BAUDS.to_vec(),
        m => m.bauds().to_vec(),
    };
    let t = &r.timeouts;
    SessionConfig {
        port: r.port.clone(),
        baud: Some(r.baud),
        baud_fallbacks: fallbacks,
        mode,
        motor_pwm: Some(r.motor_pwm),
        timeouts: Timeouts {
            response: t.response(),
            probe: t.response().min(Duration::from_millis(700)),
            first_revolution: t.first_scan() + t.stall(),
            revolution: t.stall(),
            ..Timeouts::default()
        },
    }
}

fn probe(scfg: &SessionConfig) -> Result<()> {
    let s = Session::connect(scfg).map_err(anyhow::Error::new)?;
    let report = s.report().clone();
    print!("port: {}\n{}", scfg.port.display(), report.describe());
    let _ = s.stop();
    Ok(())
}

fn run(args: Args) -> Result<()> {
    let cfg = load_config(&args)?;
    layoutd_drivers::cli::init_logging(&cfg);
    let scfg = session_config(&cfg, args.mode.as_deref());
    if args.probe {
        return probe(&scfg).map_err(|e| {
            eprintln!("rplidar-driver --probe: {e:#}");
            std::process::exit(2);
        });
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handlers")?;
    }
    let options =
        IpcOptions::new("rplidar-driver").iceoryx2_config(cfg.ipc.iceoryx2_config.as_deref());
    let ipc = Ipc::open_with(&cfg.ipc.root, &options).context("opening iceoryx2")?;
    let publisher = ipc
        .scan_publisher()
        .context("creating the scan publisher")?;
    info!(service = publisher.service_name(), port = %scfg.port.display(), "rplidar-driver started");
    let policy = ReconnectPolicy {
        initial: cfg.rplidar.reconnect.initial(),
        max: cfg
            .rplidar
            .reconnect
            .max()
            .max(cfg.rplidar.reconnect.initial()),
        max_when_absent: cfg.rplidar.reconnect.max().min(Duration::from_millis(250)),
    };
    let device_id = cfg.rplidar.device_id;
    let min_quality = cfg.rplidar.min_quality;
    let mut sequence = 0u64;
    let mut samples: Vec<LidarSample> = Vec::with_capacity(8192);
    let mut logged_info = false;
    let mut last_error = String::new();
    let notifier = layoutd_drivers::notify::Notifier::ready(policy.max + Duration::from_secs(5));
    let result = supervise(&scfg, policy, &stop, |ev| {
        notifier.beat();
        match ev {
            SupervisorEvent::Connected {
                report,
                mode,
                connects,
            } => {
                if !logged_info {
                    logged_info = true;
                    for line in report.describe().lines() {
                        info!("device {line}");
                    }
                } else {
                    info!(connects, serial = %report.info.serial_hex(), "reconnected");
                }
                info!(mode = %mode.name, us_per_sample = mode.us_per_sample, "scanning");
                last_error.clear();
            }
            SupervisorEvent::Revolution(rev, mode) => {
                let header =
                    to_scan_message(rev, mode, device_id, sequence, min_quality, &mut samples);
                sequence += 1;
                if sequence.is_multiple_of(50) {
                    let d = &rev.decode;
                    info!(
                        scans = sequence,
                        packets = d.packets,
                        continuity_breaks = d.continuity_breaks,
                        vanished_packets = d.vanished_packets,
                        dropped_packets = d.dropped_packets,
                        checksum_failures = d.checksum_failures,
                        skipped_bytes = d.skipped_bytes,
                        relocks = d.relocks,
                        us_per_sample = rev.us_per_sample,
                        "decode stats"
                    );
                }
                let n = samples.len().min(publisher.max_len());
                if let Err(e) = publisher.publish_copy(&header, &samples[..n]) {
                    warn!("publishing scan {}: {e}", header.sequence);
                }
            }
            SupervisorEvent::Failed { error, retry_in } => {
                let msg = error.to_string();
                if msg != last_error {
                    warn!("{msg}; retrying in {retry_in:?}");
                    last_error = msg;
                } else {
                    tracing::debug!("{msg}; retrying in {retry_in:?}");
                }
            }
        }
    });
    notifier.stopping();
    match result {
        Ok(()) => {
            info!(scans = sequence, "stopped");
            let _ = stop.load(Ordering::Relaxed);
            Ok(())
        }
        Err(e) => {
            error!("{e}");
            Err(anyhow::Error::new(e))
        }
    }
}
