//! `layoutd`: the fusion daemon (see `layoutd::daemon`).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use layoutd::daemon::{self, logging, Overrides};

/// The command line.
#[derive(Debug, Parser)]
#[command(
    name = "layoutd",
    version,
    about = "Fuses a 2D LiDAR and a camera into poses, a floor plan and an online alignment"
)]
struct Cli {
    /// The config file (its [ipc], [log] and [daemon] sections).
    #[arg(long, default_value = layoutd_config::DEFAULT_CONFIG_PATH)]
    config: PathBuf,
    /// Service root, overriding `ipc.root`.
    #[arg(long)]
    root: Option<String>,
    /// State directory, overriding `daemon.state_dir`.
    #[arg(long)]
    state_dir: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let mut config = match layoutd_config::check_file(&cli.config) {
        Ok(c) => c,
        Err(errors) => {
            for e in &errors.errors {
                eprintln!("layoutd: {e}");
            }
            eprintln!("layoutd: {}: refusing to start", cli.config.display());
            return ExitCode::from(2);
        }
    };
    let overrides = Overrides {
        root: cli.root,
        state_dir: cli.state_dir,
    };
    overrides.apply(&mut config);
    if let Err(errors) = config.validate("command line") {
        for e in &errors.errors {
            eprintln!("layoutd: {e}");
        }
        return ExitCode::from(2);
    }
    let log = logging::init(config.log.level);
    match daemon::run(config, &cli.config, &overrides, &log) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::FAILURE
        }
    }
}
