//! What a trial runs, as the command line says it: schedule, duration, seed;
//! and the short human summary of its outcome.

use anyhow::Context;
use clap::{Args, ValueEnum};
use hmc_agent::Mode;
use hmc_config::{Config, TrialConfig};
use hmc_experiments::TrialSummary;

/// Which learning schedule a trial follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Learning {
    /// RLNNs off for the whole trial (the baseline).
    Off,
    /// Learning for the whole trial (the Monte Carlo setting).
    On,
    /// The paper's typical trial: off 0-10 s, learning 10-110 s, frozen after.
    Typical,
    /// Weights fixed for the whole trial (with `--load-weights`: a trained controller).
    Frozen,
}

impl Learning {
    /// The value's name on the command line.
    pub fn name(self) -> String {
        self.to_possible_value()
            .map(|v| v.get_name().to_string())
            .unwrap_or_default()
    }
}

/// The schedule, duration and seed of a trial, as `hmc simulate`, `hmc
/// supervise` and `hmc launch` take them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Args)]
pub struct ScheduleArgs {
    /// Learning schedule; default: the configuration's phases (the typical trial).
    #[arg(long, value_enum)]
    pub learning: Option<Learning>,
    /// Simulated duration (s); default: the configuration's (120 s).
    #[arg(long, value_name = "S", value_parser = crate::cli::seconds)]
    pub duration: Option<f64>,
    /// Seed of the trial; default: the configuration's (0).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
}

impl crate::cli::ToArgs for ScheduleArgs {
    fn to_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(learning) = self.learning {
            args.push(format!("--learning={}", learning.name()));
        }
        if let Some(duration) = self.duration {
            args.push(format!("--duration={duration}"));
        }
        if let Some(seed) = self.seed {
            args.push(format!("--seed={seed}"));
        }
        args
    }
}

impl ScheduleArgs {
    /// `config` with the schedule, duration and seed asked for.
    pub fn apply(&self, mut config: Config) -> anyhow::Result<Config> {
        if let Some(learning) = self.learning {
            config.trial.phases = match learning {
                Learning::Off => TrialConfig::constant_phases(Mode::Off),
                Learning::On => TrialConfig::constant_phases(Mode::Learning),
                Learning::Typical => TrialConfig::typical_phases(),
                Learning::Frozen => TrialConfig::constant_phases(Mode::Frozen),
            };
        }
        if let Some(duration) = self.duration {
            config.trial.duration_s = duration;
            config.trial.metrics_window_s = config.trial.metrics_window_s.min(duration);
        }
        if let Some(seed) = self.seed {
            config.trial.seed = seed;
        }
        config.validate().context("invalid trial arguments")?;
        Ok(config)
    }
}

/// The short summary `hmc simulate` prints without `--json`.
pub fn print_human(config: &Config, s: &TrialSummary) -> anyhow::Result<()> {
    let m = &s.metrics;
    let phases: Vec<String> = config
        .trial
        .phases
        .iter()
        .map(|p| format!("{} from {} s", p.mode.name(), p.start_s))
        .collect();
    crate::outln!(
        "trial seed {} ({} s; {}), window {}-{} s:",
        s.seed,
        config.trial.duration_s,
        phases.join(", "),
        m.window_s[0],
        m.window_s[1]
    )?;
    crate::outln!(
        "  RMS interaction force {:.3} N (F1 {:.3} N, F2 {:.3} N)",
        m.rms_interaction_n,
        m.rms_f1_n,
        m.rms_f2_n
    )?;
    crate::outln!(
        "  peak |F1| {:.3} N, |F2| {:.3} N; peak-to-peak {:.3} / {:.3} N",
        m.peak_f1_n,
        m.peak_f2_n,
        m.peak_to_peak_f1_n,
        m.peak_to_peak_f2_n
    )?;
    crate::outln!(
        "  internal force RMS {:.3} N, peak {:.3} N; largest position error {:.2} mm",
        m.rms_internal_n,
        m.peak_internal_n,
        m.max_position_error_mm
    )?;
    crate::outln!(
        "  envelope hits {}, end-stop steps {}",
        s.envelope_hits,
        s.end_stop_steps
    )
}
