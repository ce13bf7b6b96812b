//! `hmc-plant`: the plant process.

use clap::Parser;

/// The plant of the hmc system: both hydraulic actuators and the object, simulated.
///
/// It integrates them (RK4, 1 ms), publishes force i on `NS/plant/force/i` and
/// applies the corrections of `NS/agent/i/correction`; it takes its run
/// configuration from the supervisor.
#[derive(Debug, Parser)]
#[command(name = "hmc-plant", version)]
struct Cli {
    #[command(flatten, next_help_heading = "Real time")]
    rt: hmc::cli::processes::RtArgs,
    #[command(flatten)]
    plant: hmc::cli::processes::PlantArgs,
}

fn main() -> std::process::ExitCode {
    hmc::cli::init_logging();
    let cli = Cli::parse();
    cli.rt.settings().apply();
    hmc::cli::exit_with(hmc::node::plant::run(&cli.plant.settings()))
}
