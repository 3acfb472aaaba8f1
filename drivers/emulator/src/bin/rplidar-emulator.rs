//! `rplidar-emulator`: an emulated RPLIDAR A3 on a pseudo-terminal, scanning
//! a polygon room. Prints the path it serves (or creates the symlink given
//! with `--link`) and runs until killed.
//!
//! Faults: `--corrupt F --burst N` corrupts a fraction F of the bytes in
//! bursts of N, `--garbage P` inserts, `--drop P` drops bytes with probability
//! P, `--stall-every S --stall-for S` stalls, and `--unplug-every S
//! --unplug-for S` removes the pty (and the symlink) and brings a new one back
//! under the same link, like a USB replug. `--drop-packets F` and
//! `--corrupt-packets F` drop or corrupt a fraction F of whole packets,
//! `--writer-pause-every S --writer-pause-for S` holds the output back and
//! sends it in a burst, and `--truth FILE` appends every generated sample as
//! `t_ns,angle_ccw_rad,range_m,sent` (CLOCK_MONOTONIC acquisition time).

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use layoutd_drivers::rplidar::protocol::{Health, HealthStatus};
use layoutd_rplidar_emulator::{DeviceConfig, Emulator, Faults, PolygonRoom};

#[derive(Debug, Parser)]
#[command(
    name = "rplidar-emulator",
    version,
    about = "Emulated RPLIDAR A3 on a pseudo-terminal"
)]
struct Args {
    /// Create this symlink to the pty (replaced atomically on replug).
    #[arg(long)]
    link: Option<PathBuf>,
    /// Rotation frequency, Hz.
    #[arg(long, default_value_t = 10.0)]
    rotation_hz: f64,
    /// Line rate the emulated device talks at (output is garbled at any other rate).
    #[arg(long, default_value_t = 256_000)]
    baud: u32,
    /// Also offer a DenseBoost (0x85) mode (id 5).
    #[arg(long)]
    dense: bool,
    /// Start in Protection Stop (health Error until RESET).
    #[arg(long)]
    protection_stop: bool,
    /// Fraction of bytes corrupted (0..1).
    #[arg(long, default_value_t = 0.0)]
    corrupt: f64,
    /// Corruption burst length, bytes.
    #[arg(long, default_value_t = 1)]
    burst: usize,
    /// Probability per byte of inserting a garbage byte.
    #[arg(long, default_value_t = 0.0)]
    garbage: f64,
    /// Probability per byte of dropping it.
    #[arg(long, default_value_t = 0.0)]
    drop: f64,
    /// Stall every this many seconds.
    #[arg(long)]
    stall_every: Option<f64>,
    /// Stall length, s.
    #[arg(long, default_value_t = 0.5)]
    stall_for: f64,
    /// Unplug every this many seconds.
    #[arg(long)]
    unplug_every: Option<f64>,
    /// Unplugged for this long, s.
    #[arg(long, default_value_t = 3.0)]
    unplug_for: f64,
    /// Seed of the fault generator.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Fraction of measurement packets never sent (0..1).
    #[arg(long, default_value_t = 0.0)]
    drop_packets: f64,
    /// Fraction of measurement packets corrupted (checksum fails) (0..1).
    #[arg(long, default_value_t = 0.0)]
    corrupt_packets: f64,
    /// Pause the writer every this many seconds (the output then goes in a burst).
    #[arg(long)]
    writer_pause_every: Option<f64>,
    /// Writer pause length, s.
    #[arg(long, default_value_t = 0.3)]
    writer_pause_for: f64,
    /// Append the truth stream to this CSV file.
    #[arg(long)]
    truth: Option<PathBuf>,
}

fn main() -> Result<()> {
    let a = Args::parse();
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
    let mut cfg = if a.dense {
        DeviceConfig::a3_with_dense()
    } else {
        DeviceConfig::a3()
    };
    cfg.rotation_hz = a.rotation_hz;
    cfg.baud = a.baud;
    cfg.seed = a.seed;
    if a.protection_stop {
        cfg.health = Health {
            status: HealthStatus::Error,
            error_code: 0x0004,
        };
    }
    let mut faults = Faults::corrupted_fraction(a.corrupt, a.burst);
    faults.garbage = a.garbage;
    faults.drop = a.drop;
    faults.stall_every = a.stall_every.map(Duration::from_secs_f64);
    faults.stall_for = Duration::from_secs_f64(a.stall_for);
    faults.drop_packets = a.drop_packets;
    faults.corrupt_packets = a.corrupt_packets;
    faults.writer_pause_every = a.writer_pause_every.map(Duration::from_secs_f64);
    faults.writer_pause_for = Duration::from_secs_f64(a.writer_pause_for);
    let emu = Emulator::spawn(
        cfg,
        Box::new(PolygonRoom::l_shaped()),
        faults,
        a.link.as_deref(),
    )
    .context("starting the emulator")?;
    let mut truth = match &a.truth {
        Some(p) => {
            emu.record_truth();
            Some(std::io::BufWriter::new(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .with_context(|| format!("opening the truth file {}", p.display()))?,
            ))
        }
        None => None,
    };
    println!("{}", emu.path().display());
    if a.link.is_some() {
        eprintln!(
            "rplidar-emulator: {} -> {}",
            emu.path().display(),
            emu.pty_path().display()
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handlers")?;
    }
    let mut next_unplug = a
        .unplug_every
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
        if let Some(w) = truth.as_mut() {
            for t in emu.take_truth() {
                writeln!(
                    w,
                    "{},{:.7},{:.4},{}",
                    t.t_ns,
                    t.angle_ccw_rad(),
                    t.range_mm / 1000.0,
                    t.sent as u8
                )
                .context("writing the truth file")?;
            }
            w.flush().context("writing the truth file")?;
        }
        if let (Some(at), Some(every)) = (next_unplug, a.unplug_every) {
            if Instant::now() >= at {
                eprintln!("rplidar-emulator: unplugged for {} s", a.unplug_for);
                emu.disconnect();
                let back = Instant::now() + Duration::from_secs_f64(a.unplug_for);
                while Instant::now() < back && !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(20));
                }
                emu.reconnect();
                eprintln!("rplidar-emulator: replugged");
                next_unplug = Some(Instant::now() + Duration::from_secs_f64(every));
            }
        }
    }
    emu.shutdown();
    Ok(())
}
