//! `layoutd-viz`: layoutd live in Foxglove or Lichtblick.
//!
//! Reads `[ipc]`, `[log]`, `[viz]` and `[daemon.intrinsics]` of the layoutd
//! config; the flags override single keys. Serves the Foxglove WebSocket
//! protocol on `[viz] bind`:`port` (loopback by default) and logs
//! `ready ws://ADDR:PORT` once it listens, its counts every 10 s and at
//! exit. SIGINT/SIGTERM stop it cleanly; under systemd it answers
//! `Type=notify` and the watchdog.
//!
//! Two threads: the receiver (this one) sleeps in a WaitSet on layoutd's
//! services and copies each sample out at once; the worker encodes and
//! sends ([`layoutd_viz::view`]). The queue between them drops when full.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Parser;
use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use layoutd_config::Config;
use layoutd_ipc::transport::{Ipc, IpcOptions, SignalHandlingMode};
use layoutd_ipc::{monotonic_now_ns, Topic};
use layoutd_record::live::Subscriptions;
use layoutd_record::Message;
use layoutd_viz::view::{View, ViewOptions};

#[derive(Debug, Parser)]
#[command(
    version,
    about = "layoutd live in Foxglove or Lichtblick (Foxglove WebSocket protocol)"
)]
struct Cli {
    /// The config file (its [ipc], [log], [viz] and [daemon.intrinsics]).
    #[arg(long, default_value = layoutd_config::DEFAULT_CONFIG_PATH)]
    config: PathBuf,
    /// Overrides [ipc] root.
    #[arg(long)]
    root: Option<String>,
    /// Overrides [viz] bind (an IP address).
    #[arg(long)]
    bind: Option<String>,
    /// Overrides [viz] port (0: any free port).
    #[arg(long)]
    port: Option<u16>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let mut config = match layoutd_config::check_file(&cli.config) {
        Ok(c) => c,
        Err(errors) => {
            eprintln!("{errors}");
            eprintln!("layoutd-viz: {}: refusing to start", cli.config.display());
            return ExitCode::from(2);
        }
    };
    if let Some(r) = cli.root {
        config.ipc.root = r;
    }
    if let Some(b) = cli.bind {
        config.viz.bind = b;
    }
    if let Some(p) = cli.port {
        config.viz.port = p;
    }
    if let Err(errors) = config.validate("command line") {
        eprintln!("{errors}");
        return ExitCode::from(2);
    }
    let filter = std::env::var("RUST_LOG")
        .ok()
        .and_then(|s| tracing_subscriber::EnvFilter::try_new(s).ok())
        .unwrap_or_else(|| {
            tracing_subscriber::EnvFilter::new(format!("{},foxglove=warn", config.log.level))
        });
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match run(&config) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("layoutd-viz: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// What the receiver hands the worker.
struct Incoming {
    message: Message,
    received_ns: u64,
}

fn run(config: &Config) -> anyhow::Result<()> {
    let intrinsics = layoutd::daemon::convert::engine_params(config, None).intrinsics;
    let options = ViewOptions::from_config(&config.viz, intrinsics);
    let frames = options.frames != layoutd_config::VizFrames::None;
    let ctx = foxglove::Context::new();
    let view = View::new(&ctx, options).context("declaring the Foxglove channels")?;
    let topics = view.topics();
    let bind = config.viz.bind.clone();
    let server = foxglove::WebSocketServer::new()
        .name("layoutd-viz")
        .bind(bind.clone(), config.viz.port)
        .context(&ctx)
        .message_backlog_size(config.viz.client_backlog as usize)
        .server_info(
            [
                ("layoutd".to_string(), env!("CARGO_PKG_VERSION").to_string()),
                ("root".to_string(), config.ipc.root.clone()),
            ]
            .into(),
        )
        .start_blocking()
        .with_context(|| format!("cannot listen on {bind}:{}", config.viz.port))?;
    let host = if bind.contains(':') {
        format!("[{bind}]")
    } else {
        bind
    };

    let ipc_options = IpcOptions::new("layoutd-viz")
        .iceoryx2_config(config.ipc.iceoryx2_config.as_deref())
        .signal_handling(SignalHandlingMode::HandleTerminationRequests);
    let ipc = Ipc::open_with(&config.ipc.root, &ipc_options)
        .with_context(|| format!("opening the service root {:?}", config.ipc.root))?;
    let subs = Subscriptions::open(&ipc, &Topic::ALL, frames)?;
    let waitset = ipc.waitset()?;
    let mut guards = Vec::new();
    for l in subs.listeners() {
        guards.push(
            waitset
                .attach_notification(l)
                .map_err(|e| anyhow::anyhow!("cannot attach a listener to the WaitSet: {e:?}"))?,
        );
    }

    let (tx, rx) = sync_channel::<Incoming>(64);
    let dropped = Arc::new(AtomicU64::new(0));
    let worker = {
        let dropped = dropped.clone();
        std::thread::Builder::new()
            .name("viz-worker".into())
            .spawn(move || work(view, rx, &dropped))
            .context("starting the worker thread")?
    };
    tracing::info!(
        "ready ws://{host}:{} root={} channels={}",
        server.port(),
        config.ipc.root,
        topics.join(",")
    );
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Ready]);
    let mut alive = true;
    while alive {
        let r = waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_millis(200),
            )
            .map_err(|e| anyhow::anyhow!("waiting for messages: {e:?}"))?;
        if matches!(
            r,
            WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
        ) {
            break;
        }
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
        alive = subs.drain(|message| {
            let incoming = Incoming {
                message,
                received_ns: monotonic_now_ns(),
            };
            match tx.try_send(incoming) {
                Ok(()) => true,
                Err(TrySendError::Full(_)) => {
                    dropped.fetch_add(1, Ordering::Relaxed);
                    true
                }
                Err(TrySendError::Disconnected(_)) => false,
            }
        })?;
    }
    let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    drop(guards);
    drop(tx);
    worker
        .join()
        .map_err(|_| anyhow::anyhow!("the worker thread panicked"))?;
    server.stop().wait_blocking();
    Ok(())
}

fn log_counts(view: &View, dropped: &AtomicU64, what: &str) {
    let c = view.counts();
    tracing::info!(
        "{what}: received={:?} sent={:?} unsubscribed={} failed={} dropped_worker_behind={}",
        c.received,
        c.sent,
        c.unsubscribed,
        c.failed,
        dropped.load(Ordering::Relaxed)
    );
}

fn work(mut view: View, rx: Receiver<Incoming>, dropped: &AtomicU64) {
    let mut last = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_secs(1)) {
            Ok(i) => view.handle(i.message, i.received_ns),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if last.elapsed() >= Duration::from_secs(10) {
            log_counts(&view, dropped, "counts");
            last = Instant::now();
        }
    }
    log_counts(&view, dropped, "exiting");
}
