//! `hmc bench`: the simulator's speed, printed (a benchmark, not a test).

use clap::Args;
use hmc::cli::ConfigArgs;
use hmc_plant::Plant;
use hmc_supervisor::experiments::{learning_throughout, run_trials};
use hmc_supervisor::run_trial;
use std::time::Instant;

/// Arguments of `hmc bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Repetitions of the single-trial measurements (the best is reported).
    #[arg(long, default_value_t = 10)]
    pub repeat: u32,
    /// Trials of the Monte Carlo measurement (0 skips it).
    #[arg(long, default_value_t = 500)]
    pub trials: u64,
    #[command(flatten)]
    pub config: ConfigArgs,
}

fn best_of<T>(repeat: u32, mut f: impl FnMut() -> T) -> f64 {
    (0..repeat.max(1))
        .map(|_| {
            let started = Instant::now();
            std::hint::black_box(f());
            started.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Runs `hmc bench`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    args.config.refuse_zenoh_file("hmc bench")?;
    let config = learning_throughout(&args.config.load()?);
    let ticks = config.trial.ticks(config.plant.control_rate_hz);

    let plant_only = best_of(args.repeat, || -> anyhow::Result<()> {
        let mut plant = Plant::new(&config.plant, config.trajectory.clone())?;
        for _ in 0..ticks {
            plant.advance_tick([0.0, 0.0])?;
        }
        Ok(())
    });
    let steps = ticks * u64::from(config.plant.steps_per_tick().unwrap_or(1));
    hmc::outln!(
        "plant alone: {:.1} ms per {} s trial, {:.0} ns per RK4 step ({steps} steps)",
        plant_only * 1e3,
        config.trial.duration_s,
        plant_only / steps as f64 * 1e9
    )?;

    let trial = best_of(args.repeat, || run_trial(&config, |_| {}));
    hmc::outln!(
        "learning trial: {:.1} ms per {} s trial (plant and both RLNNs, {ticks} ticks)",
        trial * 1e3,
        config.trial.duration_s
    )?;

    if args.trials > 0 {
        let started = Instant::now();
        let outcomes = run_trials(&config, 0..args.trials, &|_| {});
        let wall = started.elapsed().as_secs_f64();
        hmc::outln!(
            "monte carlo: {} trials in {wall:.2} s on {} threads ({:.1} ms per trial per thread; {} stopped)",
            args.trials,
            rayon::current_num_threads(),
            wall * 1e3 * rayon::current_num_threads() as f64 / args.trials as f64,
            outcomes.iter().filter(|o| o.result.is_err()).count()
        )?;
    }
    Ok(())
}
