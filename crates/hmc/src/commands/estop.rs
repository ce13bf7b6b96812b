//! `hmc estop`: the operator's e-stop flags.

use clap::Args;
use hmc::cli::zenoh::ZenohArgs;
use hmc::cli::ConfigArgs;
use hmc::tools::estop::EstopSettings;

/// Arguments of `hmc estop`.
#[derive(Debug, Args)]
pub struct EstopArgs {
    /// Clear a plant's latched safety stop (between runs) instead of tripping it.
    #[arg(long)]
    pub reset: bool,
    /// How long to wait for a plant's e-stop subscriber (s); fails after it.
    #[arg(long, default_value_t = 10.0, value_parser = hmc::cli::seconds)]
    pub wait_timeout: f64,
    #[command(flatten, next_help_heading = "Zenoh")]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
}

impl EstopArgs {
    /// The settings asked for.
    pub fn settings(&self) -> EstopSettings {
        EstopSettings {
            zenoh: self.zenoh.settings(),
            config: self.config.sources(),
            reset: self.reset,
            wait_timeout: self.wait_timeout,
        }
    }
}
