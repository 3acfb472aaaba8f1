//! `layoutctl`: the command-line tool, a crate of its own so that the daemon
//! (`layoutd`) links neither the simulator nor the drivers. Each subcommand
//! lives in its own module.

pub mod config_cmd;
pub mod control_cmd;
pub mod convert_cmd;
pub mod diagnose;
pub mod echo;
pub mod json;
pub mod map_cmd;
pub mod offline_cmd;
pub mod record_cmd;
pub mod services;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use layoutd_ipc::DEFAULT_ROOT;

/// The command line.
#[derive(Debug, Parser)]
#[command(name = "layoutctl", version, about = "Inspect and control layoutd")]
pub struct Cli {
    /// Options shared by every subcommand.
    #[command(flatten)]
    pub global: GlobalArgs,
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// Where the services live.
#[derive(Debug, Clone, clap::Args)]
pub struct GlobalArgs {
    /// Service root (default: the config's `ipc.root`, else "layoutd").
    #[arg(long, global = true)]
    pub root: Option<String>,
    /// iceoryx2 config file (default: the config's `ipc.iceoryx2_config`).
    #[arg(long, global = true)]
    pub iceoryx2_config: Option<PathBuf>,
    /// layoutd config file to take the root and iceoryx2 config from
    /// (default: $LAYOUTD_CONFIG, else /etc/layoutd/layoutd.toml when it
    /// exists, as the daemon; `run` reads only this flag, so an offline run
    /// does not depend on the machine's config).
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
}

/// Where to connect, resolved from flags and config.
#[derive(Debug, Clone)]
pub struct Target {
    /// Service root.
    pub root: String,
    /// iceoryx2 config file.
    pub iceoryx2_config: Option<PathBuf>,
    /// Where the root and iceoryx2 config came from, for messages
    /// (`--config FILE`, `$LAYOUTD_CONFIG=FILE`, the installed file, or the
    /// built-in defaults).
    pub config_source: String,
}

/// The environment variable naming the layoutd config (after `--config`).
pub const CONFIG_ENV: &str = layoutd_config::CONFIG_ENV;

impl GlobalArgs {
    /// The layoutd config file to read, as the daemon and the drivers find
    /// it ([`layoutd_config::locate`]): `--config`, else `$LAYOUTD_CONFIG`,
    /// else the installed `/etc/layoutd/layoutd.toml` when it exists; None:
    /// the built-in defaults. With the words naming where it came from.
    pub fn config_file(&self) -> (Option<PathBuf>, String) {
        let found = layoutd_config::locate(self.config.as_deref());
        (found.path, found.source)
    }

    /// Resolves flags over the config file over the defaults.
    pub fn target(&self) -> anyhow::Result<Target> {
        let (mut root, mut iox) = (DEFAULT_ROOT.to_string(), None);
        let (file, config_source) = self.config_file();
        if let Some(path) = &file {
            let cfg = layoutd_config::load_file(path)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            root = cfg.ipc.root.clone();
            iox = cfg.ipc.iceoryx2_config.clone();
        }
        if let Some(r) = &self.root {
            root = r.clone();
        }
        if let Some(p) = &self.iceoryx2_config {
            iox = Some(p.clone());
        }
        Ok(Target {
            root,
            iceoryx2_config: iox,
            config_source,
        })
    }
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the messages of a topic (scan, frame, pose, layout, alignment, labels).
    Echo(echo::EchoArgs),
    /// Configuration files.
    #[command(subcommand)]
    Config(config_cmd::ConfigCommand),
    /// List the live layoutd services under the root and the iceoryx2 nodes.
    Services(services::ServicesArgs),
    /// Ask the running daemon for its alignment status (control service).
    Status(control_cmd::ControlArgs),
    /// Drop the current alignment and search anew (hot re-alignment on request).
    Realign(control_cmd::ControlArgs),
    /// Run the whole engine offline over a dataset folder, writing the output contract.
    Run(offline_cmd::RunArgs),
    /// Score a run against the dataset's ground truth with the paper's metrics.
    Eval(offline_cmd::EvalArgs),
    /// Write a simulated dataset (built-in scenario or TOML file).
    Sim(offline_cmd::SimArgs),
    /// The map that survives restarts: save, export, clear, info (map service).
    #[command(subcommand)]
    Map(map_cmd::MapCmd),
    /// Localise in the restored map near a given pose (map service).
    Localize(map_cmd::LocalizeArgs),
    /// Record the services into an MCAP file (or --repair a cut one).
    Record(record_cmd::RecordArgs),
    /// Turn a dataset folder into an MCAP recording.
    Convert(convert_cmd::ConvertArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Echo(a) => echo::run(&cli.global.target()?, &a),
        Command::Config(c) => config_cmd::run(&c),
        Command::Services(a) => services::run(&cli.global.target()?, &a),
        Command::Status(a) => control_cmd::run(
            &cli.global.target()?,
            layoutd_ipc::ControlCommand::Status,
            &a,
        ),
        Command::Realign(a) => control_cmd::run(
            &cli.global.target()?,
            layoutd_ipc::ControlCommand::Realign,
            &a,
        ),
        Command::Run(a) => offline_cmd::run(cli.global.config.as_ref(), &a),
        Command::Eval(a) => offline_cmd::eval(&a),
        Command::Sim(a) => offline_cmd::sim(&a),
        Command::Map(c) => map_cmd::run(&cli.global.target()?, &c),
        Command::Localize(a) => map_cmd::localize(&cli.global.target()?, &a),
        Command::Record(a) => record_cmd::run(&cli.global, &a),
        Command::Convert(a) => convert_cmd::run(cli.global.config.as_ref(), &a),
    }
}

/// The `layoutctl` entry point: parses the arguments, runs, maps errors to
/// exit code 1 with the message (and its causes) on stderr.
pub fn main() -> ExitCode {
    main_from(std::env::args_os())
}

/// [`main`] over the given arguments (the first is the program name): for
/// test binaries that run layoutctl as a process of their own.
pub fn main_from<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    // Output to a closed pipe (`layoutctl status | head -1`, `| true`) ends
    // the process quietly, as `echo` and `cat` do: the default action of
    // SIGPIPE, which Rust's runtime sets to "ignore" (so that every print
    // would panic with "failed printing to stdout: Broken pipe", rc 101).
    // Restoring the default covers every print path at once (println!, the
    // JSON writers, clap's help) where an EPIPE-aware writer would have to
    // be used everywhere and forgotten nowhere; layoutctl writes to no
    // socket whose EPIPE it would need to see.
    // SAFETY: signal(2) with SIG_DFL, before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("LAYOUTD_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .try_init();
    let cli = Cli::parse_from(args);
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("layoutctl: {e:#}");
            ExitCode::FAILURE
        }
    }
}
