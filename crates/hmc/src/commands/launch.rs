//! `hmc launch`: the whole system on loopback, as four processes.

use clap::Args;
use hmc::cli::processes::{RtArgs, TrialArgs};
use hmc::cli::zenoh::ZenohArgs;
use hmc::cli::ConfigArgs;
use hmc::tools::launch::LaunchSettings;

/// Arguments of `hmc launch`.
#[derive(Debug, Args)]
pub struct LaunchArgs {
    /// The configuration of every process (the paper's setup is built in).
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Zenoh flags for every process on top of the loopback links that launch
    /// sets up: `--connect` (a router, another host) goes to all four, `--listen`
    /// to the supervisor (where `hmc topics -e` and `hmc view -e` can connect).
    #[command(flatten, next_help_heading = "Zenoh")]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub trial: TrialArgs,
    /// Upper bound on the whole launch (s); every process is stopped after it
    /// [default: the trial's duration + 300 s].
    #[arg(long, value_name = "S", value_parser = hmc::cli::seconds)]
    pub timeout: Option<f64>,
    /// Real-time scheduling of the plant's and agents' tick threads (passed on to them).
    #[command(flatten, next_help_heading = "Real time")]
    pub rt: RtArgs,
    /// Show every process's log on the terminal (as RUST_LOG=info does), not only
    /// in its file in the run folder (`OUT/plant.log`, `OUT/agent-1.log`, ...).
    #[arg(short, long)]
    pub verbose: bool,
    /// Serve the run live to Foxglove (`hmc view` as one more process), on
    /// 127.0.0.1:8765 or `--foxglove=HOST:PORT`.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, require_equals = true,
          default_missing_value = hmc::tools::view::DEFAULT_ADDRESS, value_parser = hmc::tools::view::parse_address)]
    pub foxglove: Option<(String, u16)>,
    /// The secured layout: throw-away keys and passwords for this run in
    /// `OUT/secure/` (a new certificate authority each run, its key never
    /// written), QUIC links with mutual TLS (each certificate's common name is
    /// its process's role), user/password authentication, and the access-control
    /// list of launch/secure/ applied by every process to its links
    /// (docs/security.md). Not with --foxglove, --connect, --listen, another
    /// --namespace or a Zenoh configuration file.
    #[arg(long)]
    pub secure: bool,
}

/// Runs `hmc launch`.
pub fn run(args: &LaunchArgs) -> anyhow::Result<()> {
    hmc::tools::launch::run(&LaunchSettings {
        config: args.config.sources(),
        zenoh: args.zenoh.settings(),
        schedule: args.trial.schedule.schedule(),
        trial: args.trial.settings(),
        json: args.trial.json,
        timeout: args.timeout,
        rt: args.rt.settings(),
        verbose: args.verbose,
        foxglove: args.foxglove.clone(),
        secure: args.secure,
    })
}
