//! `hmc echo` and `hmc topics`: the inspectors' flags.

use clap::Args;
use hmc::cli::zenoh::SessionArgs;
use hmc::cli::ConfigArgs;
use hmc::tools::inspect::{EchoSettings, TopicsSettings};

/// Arguments of `hmc echo`.
#[derive(Debug, Args)]
pub struct EchoArgs {
    /// Key expression to subscribe to, e.g. `hmc/plant/force/1` or `hmc/**`
    /// [default: NAMESPACE/**].
    #[arg(value_name = "KEYEXPR")]
    pub key_expr: Option<String>,
    /// Stop after N samples (fail if fewer arrive before `--timeout`).
    #[arg(long, value_name = "N")]
    pub count: Option<u64>,
    /// Stop after S seconds.
    #[arg(long, value_name = "S")]
    pub timeout: Option<f64>,
    #[command(flatten)]
    pub zenoh: SessionArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
}

impl EchoArgs {
    /// The settings asked for.
    pub fn settings(&self) -> EchoSettings {
        EchoSettings {
            key_expr: self.key_expr.clone(),
            count: self.count,
            timeout: self.timeout,
            zenoh: self.zenoh.settings(),
            config: self.config.sources(),
        }
    }
}

/// Arguments of `hmc topics`.
#[derive(Debug, Args)]
pub struct TopicsArgs {
    /// How long to count samples (s).
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    pub duration: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub zenoh: SessionArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
}

impl TopicsArgs {
    /// The settings asked for.
    pub fn settings(&self) -> TopicsSettings {
        TopicsSettings {
            duration: self.duration,
            json: self.json,
            zenoh: self.zenoh.settings(),
            config: self.config.sources(),
        }
    }
}
