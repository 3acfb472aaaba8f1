//! `replay-driver --dataset DIR [--speed X | --lockstep]`: publishes a
//! recorded dataset (the paper's layout or the simulator's output) on the
//! scan and frame services, as the real drivers would.
//!
//! Reads `[ipc]`, `[log]` and `[replay]` of the config (`--config`, else
//! /etc/layoutd/layoutd.toml when it exists, else the defaults); flags
//! override. Lockstep protocol: see `layoutd_drivers::replay::lockstep`.
//! Exit status: 0 when the replay finished (or on SIGINT/SIGTERM), 1 on an
//! error (a malformed file with `on_malformed = "stop"`, no ack in lockstep).

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use layoutd_config::{Config, OnMalformed};
use layoutd_drivers::replay::{Pacing, ReplaySettings, Replayer};
use layoutd_ipc::transport::{Ipc, IpcOptions};

#[derive(Parser, Debug)]
#[command(
    version,
    about = "Replays a dataset folder onto ROOT/scan and ROOT/frame"
)]
struct Args {
    /// Dataset folder, or a recording (`.mcap`, from `layoutctl record`) (overrides `replay.dataset`).
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Times real time (overrides `replay.speed`).
    #[arg(long, conflicts_with = "lockstep")]
    speed: Option<f64>,
    /// Wait for the consumer's ack of each keyframe (overrides `replay.lockstep`).
    #[arg(long)]
    lockstep: bool,
    /// Recorded time between keyframes, s (the dataset has no timestamps).
    #[arg(long, default_value_t = 0.5)]
    interval_s: f64,
    /// Lockstep: fail when no ack comes for this long, s.
    #[arg(long, default_value_t = 30.0)]
    ack_timeout_s: f64,
    /// Malformed files: "skip" or "stop" (overrides `replay.on_malformed`).
    #[arg(long)]
    on_malformed: Option<String>,
    /// Start over at the end (overrides `replay.loop`).
    #[arg(long = "loop")]
    looping: bool,
    /// Header `device_id` of scans and frames.
    #[arg(long, default_value_t = 0)]
    device_id: u32,
    /// Config file (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override `ipc.root`.
    #[arg(long)]
    root: Option<String>,
}

fn load(args: &Args) -> anyhow::Result<Config> {
    let (mut cfg, path) = layoutd_drivers::cli::load_config(args.config.as_deref())?;
    if let Some(d) = &args.dataset {
        cfg.replay.dataset = Some(d.clone());
    }
    if let Some(s) = args.speed {
        cfg.replay.speed = s;
        cfg.replay.lockstep = false;
    }
    if args.lockstep {
        cfg.replay.lockstep = true;
    }
    if let Some(m) = &args.on_malformed {
        cfg.replay.on_malformed = match m.as_str() {
            "skip" => OnMalformed::Skip,
            "stop" => OnMalformed::Stop,
            other => anyhow::bail!("--on-malformed {other:?}: must be skip or stop"),
        };
    }
    if args.looping {
        cfg.replay.r#loop = true;
    }
    if let Some(r) = &args.root {
        cfg.ipc.root = r.clone();
    }
    layoutd_drivers::cli::validate(&cfg, path.as_deref())?;
    Ok(cfg)
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = load(&args)?;
    // One publisher per root's scan and frame services (until exit).
    let _locks = layoutd_ipc::lock::take_instance_locks(
        cfg.ipc.iceoryx2_config_path(),
        &cfg.ipc.root,
        &["scan", "frame"],
        None,
    )?;
    layoutd_drivers::cli::init_logging(&cfg);
    let Some(dataset) = cfg.replay.dataset.clone() else {
        anyhow::bail!("no dataset: pass --dataset DIR or set replay.dataset");
    };
    if !(args.interval_s > 0.0 && args.interval_s.is_finite()) {
        anyhow::bail!(
            "--interval-s {}: must be a positive number of seconds",
            args.interval_s
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let ipc = Ipc::open_with(
        &cfg.ipc.root,
        &IpcOptions::new("replay-driver").iceoryx2_config(cfg.ipc.iceoryx2_config_path()),
    )?;
    let settings = ReplaySettings {
        dataset,
        pacing: if cfg.replay.lockstep {
            Pacing::Lockstep {
                timeout: Duration::from_secs_f64(args.ack_timeout_s.max(0.1)),
            }
        } else {
            Pacing::RealTime {
                speed: cfg.replay.speed,
            }
        },
        interval: Duration::from_secs_f64(args.interval_s),
        on_malformed: cfg.replay.on_malformed,
        looping: cfg.replay.r#loop,
        device_id: args.device_id,
    };
    let summary = Replayer::new(&ipc, settings, stop).run().map_err(|e| {
        tracing::error!(error = %e, "replay failed");
        anyhow::anyhow!("{e}")
    })?;
    tracing::info!(
        published = summary.published,
        skipped = summary.skipped,
        "replay-driver done"
    );
    Ok(())
}
