//! `layoutd-bridge`: layoutd's topics as ROS 2 topics over Zenoh.
//!
//! Reads `[ipc]`, `[log]` and `[bridge]` of the layoutd config; the flags
//! override single keys (for a base-station test without editing the file).
//! Logs `ready zid=<id>` once the node and its publishers are declared, its
//! counts every 10 s and at exit. SIGINT/SIGTERM stop it cleanly; under
//! systemd it answers `Type=notify` and the watchdog.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Parser;
use layoutd_bridge::bridge::Bridge;
use layoutd_config::ZenohMode;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "layoutd's poses, scans and map as ROS 2 topics over Zenoh (rmw_zenoh)"
)]
struct Cli {
    /// The config file (its [ipc], [log] and [bridge] sections).
    #[arg(long, default_value = layoutd_config::DEFAULT_CONFIG_PATH)]
    config: PathBuf,
    /// Overrides [ipc] root.
    #[arg(long)]
    root: Option<String>,
    /// Overrides [bridge] robot (the ROS namespace).
    #[arg(long)]
    robot: Option<String>,
    /// Overrides [bridge] mode: peer, client or router.
    #[arg(long)]
    mode: Option<String>,
    /// Overrides [bridge] connect (repeat for several endpoints).
    #[arg(long)]
    connect: Vec<String>,
    /// Overrides [bridge] listen (repeat for several endpoints).
    #[arg(long)]
    listen: Vec<String>,
    /// Overrides [bridge] domain_id.
    #[arg(long)]
    domain_id: Option<u32>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let mut config = match layoutd_config::check_file(&cli.config) {
        Ok(c) => c,
        Err(errors) => {
            eprintln!("{errors}");
            eprintln!(
                "layoutd-bridge: {}: refusing to start",
                cli.config.display()
            );
            return ExitCode::from(2);
        }
    };
    if let Some(r) = cli.root {
        config.ipc.root = r;
    }
    if let Some(r) = cli.robot {
        config.bridge.robot = r;
    }
    if let Some(m) = cli.mode {
        config.bridge.mode = match m.as_str() {
            "peer" => ZenohMode::Peer,
            "client" => ZenohMode::Client,
            "router" => ZenohMode::Router,
            other => {
                eprintln!(
                    "layoutd-bridge: --mode {other:?}: must be \"peer\", \"client\" or \"router\""
                );
                return ExitCode::from(2);
            }
        };
    }
    if !cli.connect.is_empty() {
        config.bridge.connect = cli.connect;
    }
    if !cli.listen.is_empty() {
        config.bridge.listen = cli.listen;
    }
    if let Some(d) = cli.domain_id {
        config.bridge.domain_id = d;
    }
    if let Err(errors) = config.validate("command line") {
        eprintln!("{errors}");
        return ExitCode::from(2);
    }
    let filter = std::env::var("RUST_LOG")
        .ok()
        .and_then(|s| tracing_subscriber::EnvFilter::try_new(s).ok())
        .unwrap_or_else(|| {
            tracing_subscriber::EnvFilter::new(format!(
                "{},zenoh=warn,zenoh_transport=warn,zenoh_link_tcp=warn",
                config.log.level
            ))
        });
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match run(&config) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("layoutd-bridge: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn log_counts(bridge: &Bridge, what: &str) {
    let c = bridge.counters();
    let r = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    tracing::info!(
        "{what}: received={} published={} unmatched={} lost={} rate_limited={} failed={} requests={} refused={}",
        r(&c.received),
        r(&c.published),
        r(&c.unmatched),
        r(&c.lost),
        r(&c.rate_limited),
        r(&c.failed),
        r(&c.requests),
        r(&c.refused)
    );
}

fn run(config: &layoutd_config::Config) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    let bridge = Bridge::start(&config.bridge, &config.ipc, stop.clone())?;
    tracing::info!(
        "ready zid={} node={} root={}",
        bridge.zid(),
        bridge.node_token(),
        config.ipc.root
    );
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
    let mut last_counts = Instant::now();
    let result = loop {
        if stop.load(Ordering::Relaxed) {
            break Ok(());
        }
        if let Some(name) = bridge.failed_reader() {
            break Err(anyhow::anyhow!("the {name} reader stopped"));
        }
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
        if last_counts.elapsed() >= Duration::from_secs(10) {
            log_counts(&bridge, "counts");
            last_counts = Instant::now();
        }
        // Not a synchronisation: the period of the watchdog and the stop check.
        std::thread::sleep(Duration::from_millis(200));
    };
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    log_counts(&bridge, "exiting");
    bridge.shutdown();
    result
}
