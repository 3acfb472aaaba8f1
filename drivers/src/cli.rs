//! What every driver binary does the same way at start: find and load the
//! config file, and set up logging.

use layoutd_config::{Config, DEFAULT_CONFIG_PATH};
use std::path::{Path, PathBuf};

/// Loads `--config FILE`, else the installed default if it exists, else the
/// built-in defaults. Returns the config and the file it came from.
pub fn load_config(explicit: Option<&Path>) -> anyhow::Result<(Config, Option<PathBuf>)> {
    let path = explicit.map(Path::to_path_buf).or_else(|| {
        let p = PathBuf::from(DEFAULT_CONFIG_PATH);
        p.exists().then_some(p)
    });
    let cfg = match &path {
        Some(p) => layoutd_config::load_file(p).map_err(|e| anyhow::anyhow!("{e}"))?,
        None => Config::default(),
    };
    Ok((cfg, path))
}

/// Re-validates a config after command-line overrides, naming its source.
pub fn validate(cfg: &Config, path: Option<&Path>) -> anyhow::Result<()> {
    let name = path.map_or("command line".to_string(), |p| p.display().to_string());
    cfg.validate(&name).map_err(|e| anyhow::anyhow!("{e}"))
}

/// Logs to stderr (journald-friendly: no colours unless a terminal) at the
/// config's level, unless `RUST_LOG` says otherwise.
pub fn init_logging(cfg: &Config) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(cfg.log.level.as_str()));
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(filter)
        .try_init();
}
