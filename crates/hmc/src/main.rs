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
    /// Run the whole system on loopback: plant, two agents and supervisor as processes.
    Launch(commands::launch::LaunchArgs),
    /// Be the supervisor of processes started elsewhere (other terminals or hosts).
    Supervise(commands::supervise::SuperviseArgs),
    /// Print decoded samples of a key expression as JSON lines.
    Echo(commands::inspect::EchoArgs),
    /// List the live keys, their message types and rates.
    Topics(commands::inspect::TopicsArgs),
    /// Serve a running system live to Foxglove (WebSocket), as forces, corrections, state and phase.
    View(commands::view::ViewArgs),
    /// Trip every plant of the namespace (an operator's e-stop), or clear a latched stop with --reset.
    Estop(commands::estop::EstopArgs),
    /// Use a run's recording again: verify it bit for bit, re-run an agent with changes, or play it back.
    Replay(commands::replay::ReplayArgs),
    /// Run a Zenoh router for client-mode processes (a stand-in for zenohd).
    Router(commands::router::RouterArgs),
    /// Run the paper's experiments and write one page with the paper's numbers beside ours.
    Report(commands::report::ReportArgs),
    /// Measure the simulator: ns per RK4 step, ms per learning trial, Monte Carlo wall time.
    Bench(commands::bench::BenchArgs),
    /// Measure the distributed system: lockstep cost per tick beside the raw Zenoh pattern.
    BenchNet(commands::bench_net::BenchNetArgs),
    /// Write the JSON schema of every message (the JSON wire's and the recordings').
    Schemas(commands::schemas::SchemasArgs),
}

fn main() -> std::process::ExitCode {
    init_logging();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => commands::simulate::run(&args),
        Command::Experiment(experiment) => commands::experiment::run(&experiment),
        Command::Echo(args) => hmc::tools::inspect::echo(&args.settings()),
        Command::Topics(args) => hmc::tools::inspect::topics(&args.settings()),
        Command::View(args) => hmc::tools::view::run(&args.settings()),
        Command::Replay(args) => hmc::tools::replay::run(&args.settings()),
        Command::Router(args) => hmc::tools::router::run(&args.settings()),
        Command::Estop(args) => hmc::tools::estop::run(&args.settings()),
        Command::Report(args) => commands::report::run(&args),
        Command::Bench(args) => commands::bench::run(&args),
        Command::BenchNet(args) => hmc::tools::bench_net::run(&args.settings()),
        Command::Launch(args) => commands::launch::run(&args),
        Command::Supervise(args) => commands::supervise::run(&args),
        Command::Schemas(args) => commands::schemas::run(&args),
    };
    hmc::cli::exit_with(result)
}
