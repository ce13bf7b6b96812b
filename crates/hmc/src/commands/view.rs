//! `hmc view`: the Foxglove view's flags.

use clap::Args;
use hmc::cli::zenoh::SessionArgs;
use hmc::cli::ConfigArgs;
use hmc::tools::view::{parse_address, ViewSettings, DEFAULT_ADDRESS};

/// Arguments of `hmc view`.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// Where the Foxglove WebSocket server listens, HOST:PORT (port 0: any free port).
    #[arg(long, value_name = "HOST:PORT", default_value = DEFAULT_ADDRESS, value_parser = parse_address)]
    pub foxglove: (String, u16),
    /// Stop after S seconds [default: run until Ctrl-C or SIGTERM].
    #[arg(long, value_name = "S", value_parser = hmc::cli::seconds)]
    pub duration: Option<f64>,
    /// Exit when the plant of the system ends (its liveliness token, once seen,
    /// drops), as `hmc launch --foxglove` runs it.
    #[arg(long)]
    pub exit_with_plant: bool,
    #[command(flatten)]
    pub zenoh: SessionArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
}

impl ViewArgs {
    /// The settings asked for.
    pub fn settings(&self) -> ViewSettings {
        ViewSettings {
            foxglove: self.foxglove.clone(),
            duration: self.duration,
            exit_with_plant: self.exit_with_plant,
            zenoh: self.zenoh.settings(),
            config: self.config.sources(),
        }
    }
}
