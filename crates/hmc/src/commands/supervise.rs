//! `hmc supervise`: the supervisor of processes started elsewhere.

use clap::Args;
use hmc::cli::processes::TrialArgs;
use hmc::cli::run_args::print_human;
use hmc::cli::zenoh::ZenohArgs;
use hmc::cli::ConfigArgs;
use hmc::link::Listen;

/// Arguments of `hmc supervise`.
#[derive(Debug, Args)]
pub struct SuperviseArgs {
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    #[command(flatten)]
    pub config: ConfigArgs,
    #[command(flatten)]
    pub trial: TrialArgs,
}

/// Runs `hmc supervise`: one trial across the processes.
pub fn run(args: &SuperviseArgs) -> anyhow::Result<()> {
    hmc::process::lifecycle::install()?;
    hmc::process::lifecycle::exit_when_stuck();
    let config = args.trial.schedule.schedule().apply(args.config.load()?)?;
    let zenoh = args.zenoh.settings();
    // Before the session starts Zenoh's threads, so that they inherit it.
    hmc::process::rt::yield_to_tick_threads();
    let (session, router) =
        zenoh.open_watched(args.config.sources().zenoh_file()?, Listen::ZenohDefault)?;
    let summary = hmc::node::supervisor::supervise(
        &session,
        router,
        &zenoh,
        &config,
        &args.trial.settings(),
    )?;
    if args.trial.json {
        hmc::outln!("{}", serde_json::to_string_pretty(&summary)?)?;
    } else {
        print_human(&config, &summary)?;
    }
    hmc::cli::SafetyStop::of(&summary.safety)
}
