//! `layoutctl config check FILE`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;

/// `layoutctl config ...`
#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Parse and validate a config file; print every problem (exit 1) or "ok" (exit 0).
    Check {
        /// The TOML file.
        file: PathBuf,
    },
}

/// Runs a config subcommand.
pub fn run(cmd: &ConfigCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        ConfigCommand::Check { file } => match layoutd_config::check_file(file) {
            Ok(_) => {
                println!("{}: ok", file.display());
                Ok(ExitCode::SUCCESS)
            }
            Err(errors) => {
                for e in errors.iter() {
                    eprintln!("{e}");
                }
                eprintln!("{}: {} error(s)", file.display(), errors.len());
                Ok(ExitCode::FAILURE)
            }
        },
    }
}
