//! `layoutctl echo <topic>`: prints the messages of any layoutd topic, one
//! per line (JSON with `--json`). Waits in a WaitSet on the topic's event
//! service (no polling); Ctrl-C ends it cleanly.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use layoutd_ipc::transport::{Ipc, IpcError, IpcOptions, SignalHandlingMode, WaitOutcome};
use layoutd_ipc::Topic;
use serde_json::Value;

use super::{diagnose, json, Target};

/// Arguments of `layoutctl echo`.
#[derive(Debug, clap::Args)]
pub struct EchoArgs {
    /// scan, frame, pose, layout, alignment or labels.
    #[arg(value_parser = parse_topic)]
    pub topic: Topic,
    /// Stop after N messages.
    #[arg(long)]
    pub count: Option<u64>,
    /// One JSON object per line.
    #[arg(long)]
    pub json: bool,
    /// Give up (exit 1) when no message arrives for this many seconds.
    #[arg(long)]
    pub timeout: Option<f64>,
}

fn parse_topic(s: &str) -> Result<Topic, String> {
    Topic::parse(s).ok_or_else(|| {
        let all: Vec<&str> = Topic::ALL.iter().map(|t| t.as_str()).collect();
        format!("unknown topic {s:?}; one of {}", all.join(", "))
    })
}

/// Runs `layoutctl echo`.
pub fn run(target: &Target, args: &EchoArgs) -> anyhow::Result<ExitCode> {
    // layoutctl installs no signal handlers: let iceoryx2 turn SIGINT/SIGTERM
    // into a clean return from the wait, so the node is removed on exit.
    let options = IpcOptions::new("layoutctl-echo")
        .iceoryx2_config(target.iceoryx2_config.as_deref())
        .signal_handling(SignalHandlingMode::HandleTerminationRequests);
    let ipc =
        Ipc::open_with(&target.root, &options).map_err(|e| diagnose::open_error(target, e))?;
    let service = layoutd_ipc::service_name(&target.root, args.topic);
    if !matches!(
        diagnose::find(target, &service),
        diagnose::Finding::Silent { .. }
    ) {
        // Waiting is right (a publisher may start later); say why nothing
        // comes yet.
        eprintln!(
            "layoutctl: {}; waiting for a publisher",
            diagnose::explain(target, &service)
        );
    }
    let timeout = match args.timeout {
        Some(t) if t.is_finite() && t > 0.0 => Some(Duration::from_secs_f64(t)),
        Some(t) => anyhow::bail!("--timeout must be a positive number of seconds, got {t}"),
        None => None,
    };
    match echo_loop(&ipc, target, args, timeout) {
        Err(e) if matches!(e.downcast_ref::<IpcError>(), Some(IpcError::Interrupted)) => {
            Ok(ExitCode::SUCCESS)
        }
        other => other,
    }
}

fn echo_loop(
    ipc: &Ipc,
    target: &Target,
    args: &EchoArgs,
    timeout: Option<Duration>,
) -> anyhow::Result<ExitCode> {
    let mut out = Printer {
        json: args.json,
        count: 0,
        limit: args.count,
    };
    macro_rules! pump {
        ($sub:expr, |$s:ident| $to_json:expr) => {{
            let sub =
                $sub.with_context(|| format!("cannot subscribe to {}", args.topic.as_str()))?;
            eprintln!("layoutctl: listening on {}", sub.service_name());
            let mut last = Instant::now();
            loop {
                while let Some($s) = sub.receive()? {
                    last = Instant::now();
                    if out.print(&$to_json)? {
                        return Ok(ExitCode::SUCCESS);
                    }
                }
                let wait = match timeout {
                    Some(t) => {
                        let left = t.saturating_sub(last.elapsed());
                        if left.is_zero() {
                            anyhow::bail!(
                                "no message on {} for {:.1} s ({} received): {}",
                                sub.service_name(),
                                t.as_secs_f64(),
                                out.count,
                                diagnose::explain(target, sub.service_name())
                            );
                        }
                        left
                    }
                    None => Duration::from_secs(3600),
                };
                match sub.wait(wait)? {
                    WaitOutcome::Ready | WaitOutcome::TimedOut => {}
                    WaitOutcome::Interrupted | WaitOutcome::TerminationRequested => {
                        return Ok(ExitCode::SUCCESS)
                    }
                }
            }
        }};
    }
    match args.topic {
        Topic::Scan => pump!(ipc.scan_subscriber(), |s| json::scan(
            s.user_header(),
            s.payload()
        )),
        Topic::Frame => pump!(ipc.frame_subscriber(), |s| json::frame(
            s.user_header(),
            s.payload()
        )),
        Topic::Labels => pump!(ipc.labels_subscriber(), |s| json::labels(
            s.user_header(),
            s.payload()
        )),
        Topic::Pose => pump!(ipc.pose_subscriber(), |s| json::pose(s.payload())),
        Topic::Layout => pump!(ipc.layout_subscriber(), |s| json::layout(s.payload())),
        Topic::Alignment => pump!(ipc.alignment_subscriber(), |s| json::alignment(s.payload())),
    }
}

struct Printer {
    json: bool,
    count: u64,
    limit: Option<u64>,
}

impl Printer {
    /// Prints one message; true when the count is reached.
    fn print(&mut self, v: &Value) -> anyhow::Result<bool> {
        let mut stdout = std::io::stdout().lock();
        if self.json {
            writeln!(stdout, "{v}")?;
        } else {
            writeln!(stdout, "{}", json::text_line(v))?;
        }
        stdout.flush()?;
        self.count += 1;
        Ok(self.limit.is_some_and(|n| self.count >= n))
    }
}
