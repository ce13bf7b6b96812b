//! `hmc simulate`: one trial in process.

use anyhow::Context;
use clap::{Args, ValueEnum};
use hmc::cli::ConfigArgs;
use hmc::rows::TraceRow;
use hmc_agent::Mode;
use hmc_config::{Config, TrialConfig};
use hmc_supervisor::{run_trial, TrialSummary};
use std::path::PathBuf;

/// Which learning schedule a trial follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Learning {
    /// RLNNs off for the whole trial (the baseline).
    Off,
    /// Learning for the whole trial (the Monte Carlo setting).
    On,
    /// The paper's typical trial: off 0-10 s, learning 10-110 s, frozen after.
    Typical,
}

/// Arguments of `hmc simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Learning schedule; default: the configuration's phases (the typical trial).
    #[arg(long, value_enum)]
    pub learning: Option<Learning>,
    /// Simulated duration (s); default: the configuration's (120 s).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Seed of the trial; default: the configuration's (0).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Print the figures as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write the 100 Hz time series to this CSV file.
    #[arg(long, value_name = "FILE.csv")]
    pub trace: Option<PathBuf>,
    #[command(flatten)]
    pub config: ConfigArgs,
}

/// `config` with the schedule, duration and seed that the arguments ask for.
pub fn trial_config(
    mut config: Config,
    learning: Option<Learning>,
    duration: Option<f64>,
    seed: Option<u64>,
) -> anyhow::Result<Config> {
    if let Some(learning) = learning {
        config.trial.phases = match learning {
            Learning::Off => TrialConfig::constant_phases(Mode::Off),
            Learning::On => TrialConfig::constant_phases(Mode::Learning),
            Learning::Typical => TrialConfig::typical_phases(),
        };
    }
    if let Some(duration) = duration {
        config.trial.duration_s = duration;
        config.trial.metrics_window_s = config.trial.metrics_window_s.min(duration);
    }
    if let Some(seed) = seed {
        config.trial.seed = seed;
    }
    config.validate().context("invalid trial arguments")?;
    Ok(config)
}

/// Runs `hmc simulate`.
pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let config = trial_config(args.config.load()?, args.learning, args.duration, args.seed)?;
    let mut trace = Vec::new();
    let keep_trace = args.trace.is_some();
    let summary = run_trial(&config, |record| {
        if keep_trace {
            trace.push(TraceRow::from(record));
        }
    })
    .context("the trial stopped")?;
    if let Some(path) = &args.trace {
        hmc::files::write_csv(path, &trace)?;
        tracing::info!(path = %path.display(), rows = trace.len(), "trace written");
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_human(&config, &summary);
    }
    Ok(())
}

/// The short summary `hmc simulate` prints without `--json`.
pub fn print_human(config: &Config, s: &TrialSummary) {
    let m = &s.metrics;
    let phases: Vec<String> = config
        .trial
        .phases
        .iter()
        .map(|p| format!("{} from {} s", p.mode.name(), p.start_s))
        .collect();
    println!(
        "trial seed {} ({} s; {}), window {}-{} s:",
        s.seed,
        config.trial.duration_s,
        phases.join(", "),
        m.window_s[0],
        m.window_s[1]
    );
    println!(
        "  RMS interaction force {:.3} N (F1 {:.3} N, F2 {:.3} N)",
        m.rms_interaction_n, m.rms_f1_n, m.rms_f2_n
    );
    println!(
        "  peak |F1| {:.3} N, |F2| {:.3} N; peak-to-peak {:.3} / {:.3} N",
        m.peak_f1_n, m.peak_f2_n, m.peak_to_peak_f1_n, m.peak_to_peak_f2_n
    );
    println!(
        "  internal force RMS {:.3} N, peak {:.3} N; largest position error {:.2} mm",
        m.rms_internal_n, m.peak_internal_n, m.max_position_error_mm
    );
    println!(
        "  envelope hits {}, end-stop steps {}",
        s.envelope_hits, s.end_stop_steps
    );
}
