//! Command-line arguments and terminal output shared by every binary.

use anyhow::Context;
use clap::Args;
use hmc_config::Config;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

/// Where the configuration comes from: the built-in paper defaults, a TOML file,
/// and `--set` overrides on top.
#[derive(Debug, Clone, Default, Args)]
pub struct ConfigArgs {
    /// Project configuration file (TOML); the paper's setup is built in.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Override one key, e.g. `--set plant.object.mass_kg=0.5` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
}

impl ConfigArgs {
    /// Loads and validates the configuration.
    pub fn load(&self) -> anyhow::Result<Config> {
        Config::load(self.config.as_deref(), &self.overrides).context("invalid configuration")
    }
}

/// Logs through `tracing` to stderr; `RUST_LOG` filters (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

/// A progress bar on stderr for `total` items; it draws nothing when stderr is
/// not a terminal.
pub fn progress_bar(total: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({elapsed}, eta {eta})")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}
