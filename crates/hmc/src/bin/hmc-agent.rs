//! `hmc-agent`: one agent process.

use clap::Parser;

/// One RLNN agent of the hmc system: hears only `NS/plant/force/ID`, publishes
/// only `NS/agent/ID/correction`. Takes its run configuration from the supervisor.
#[derive(Debug, Parser)]
#[command(name = "hmc-agent", version, about)]
struct Cli {
    #[command(flatten, next_help_heading = "Real time")]
    rt: hmc::process::rt::RtArgs,
    #[command(flatten)]
    agent: hmc::node::agent::AgentArgs,
}

fn main() -> std::process::ExitCode {
    hmc::cli::init_logging();
    let cli = Cli::parse();
    cli.rt.apply();
    hmc::cli::exit_with(hmc::node::agent::run(&cli.agent))
}
