//! `hmc`: the command-line entry of the project. Runs single trials and the
//! paper's experiments in process, and measures the simulator's speed.

use clap::{Parser, Subcommand};
use hmc::cli::init_logging;

mod commands;

/// Decentralized reinforcement-learning coordination of two hydraulic
/// manipulators (Karpenko, Anderson & Sepehri), simulated.
#[derive(Debug, Parser)]
#[command(name = "hmc", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run one trial in process and print its figures.
    Simulate(commands::simulate::SimulateArgs),
    /// Run one of the paper's experiments.
    #[command(subcommand)]
    Experiment(commands::experiment::Experiment),
    /// Measure the simulator: ns per RK4 step, ms per learning trial, Monte Carlo wall time.
    Bench(commands::bench::BenchArgs),
}

fn main() -> std::process::ExitCode {
    init_logging();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => commands::simulate::run(&args),
        Command::Experiment(experiment) => commands::experiment::run(&experiment),
        Command::Bench(args) => commands::bench::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
