//! `hmc bench-net`: the network benchmark's flags.

use clap::Args;
use hmc::tools::bench_net::{BenchNetSettings, Variant};
use hmc_protocol::{AgentId, Wire};

/// Arguments of `hmc bench-net`.
#[derive(Debug, Args)]
pub struct BenchNetArgs {
    /// Measured ticks of each measurement (the lockstep trial lasts this many control ticks).
    #[arg(long, default_value_t = 12_000)]
    pub ticks: u64,
    /// Unmeasured ticks of the raw pattern before the measured ones.
    #[arg(long, default_value_t = 1_000)]
    pub warmup: u64,
    /// Zenoh option sets to try, in this order (comma-separated).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_values_t = [Variant::Default, Variant::NoQos, Variant::Lowlatency, Variant::NoBatching]
    )]
    pub options: Vec<Variant>,
    /// Another Zenoh configuration key for every process of every measurement (repeatable).
    #[arg(long = "cfg", value_name = "KEY:VALUE")]
    pub cfg: Vec<String>,
    /// Rounds over all option sets; the summary shows each measurement's best round.
    #[arg(long, default_value_t = 2)]
    pub repeat: u32,
    /// Encoding of every message of the measurement: postcard or json.
    #[arg(long, default_value_t = Wire::Postcard, value_name = "postcard|json")]
    pub wire: Wire,
    /// Measure only the raw pattern (skip `hmc launch`).
    #[arg(long)]
    pub raw_only: bool,
    /// Internal: be replier 1 or 2 of the raw pattern (the benchmark starts them).
    #[arg(long, hide = true)]
    pub replier: Option<AgentId>,
    /// Internal: the benchmark's endpoint, for a replier.
    #[arg(long, hide = true, requires = "replier")]
    pub endpoint: Option<String>,
    /// Internal: the key-expression namespace of the raw pattern, for a replier.
    #[arg(long, hide = true, requires = "replier")]
    pub namespace: Option<String>,
}

impl BenchNetArgs {
    /// The settings asked for.
    pub fn settings(&self) -> BenchNetSettings {
        BenchNetSettings {
            ticks: self.ticks,
            warmup: self.warmup,
            options: self.options.clone(),
            cfg: self.cfg.clone(),
            repeat: self.repeat,
            wire: self.wire,
            raw_only: self.raw_only,
            replier: self.replier,
            endpoint: self.endpoint.clone(),
            namespace: self.namespace.clone(),
        }
    }
}
