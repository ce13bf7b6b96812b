//! The paper's statistical experiments: the Monte Carlo study of Fig. 4 and the
//! hidden-size sweep, run in parallel over seeds (rayon). Results come back in
//! seed order, so the numbers do not depend on the thread count.

use crate::batch::{run_batched, LANES};
use crate::trial::{run_trial, TrialSummary};
use hmc_agent::Mode;
use hmc_config::{Config, TrialConfig};
use hmc_safety::Margins;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// One trial of a study: its seed and its summary, or why it stopped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialOutcome {
    /// Seed of the trial.
    pub seed: u64,
    /// The summary, or the plant's error.
    pub result: Result<TrialSummary, String>,
}

/// `config` with learning on for the whole trial (the Monte Carlo and sweep setting).
pub fn learning_throughout(config: &Config) -> Config {
    let mut config = config.clone();
    config.trial.phases = TrialConfig::constant_phases(Mode::Learning);
    config
}

/// `config` with the RLNNs off for the whole trial (the baseline).
pub fn baseline(config: &Config) -> Config {
    let mut config = config.clone();
    config.trial.phases = TrialConfig::constant_phases(Mode::Off);
    config
}

/// Runs the trials of `config` (its phases as given) for every seed in `seeds`
/// in parallel, calling `on_done` after each.
pub fn run_trials(
    config: &Config,
    seeds: Range<u64>,
    on_done: &(dyn Fn(&TrialOutcome) + Sync),
) -> Vec<TrialOutcome> {
    run_seeds(config, &seeds.collect::<Vec<_>>(), on_done)
}

/// [`run_trials`] for any set of seeds (e.g. those a killed study had not
/// finished); outcomes in the order of `seeds`. The trials run
/// [`LANES`](crate::batch::LANES) at a time in SIMD lanes, with the outcomes of
/// [`trial_outcome`] bit for bit.
pub fn run_seeds(
    config: &Config,
    seeds: &[u64],
    on_done: &(dyn Fn(&TrialOutcome) + Sync),
) -> Vec<TrialOutcome> {
    seeds
        .par_chunks(LANES)
        .flat_map_iter(|chunk| {
            let outcomes: Vec<TrialOutcome> = run_batched(config, chunk)
                .into_iter()
                .zip(chunk)
                .map(|(result, &seed)| TrialOutcome {
                    seed,
                    result: result.map_err(|e| e.to_string()),
                })
                .collect();
            outcomes.iter().for_each(on_done);
            outcomes
        })
        .collect()
}

/// The trial of `config` (its phases as given) with seed `seed`: what
/// [`run_trials`] computes for that seed, for runners that hand out seeds
/// themselves (the `hmc worker` processes).
pub fn trial_outcome(config: &Config, seed: u64) -> TrialOutcome {
    let mut trial = config.clone();
    trial.trial.seed = seed;
    TrialOutcome {
        seed,
        result: run_trial(&trial, |_| {}).map_err(|e| e.to_string()),
    }
}

/// Mean, median, 10th and 90th percentile, min and max of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    /// Arithmetic mean.
    pub mean: f64,
    /// 50th percentile.
    pub median: f64,
    /// 10th percentile.
    pub p10: f64,
    /// 90th percentile.
    pub p90: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Distribution {
    /// The figures of `values` (percentiles by linear interpolation between
    /// order statistics, as numpy's default); `None` for an empty sample.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let percentile = |q: f64| quantile(&sorted, q);
        Some(Self {
            mean: sorted.iter().sum::<f64>() / sorted.len() as f64,
            median: percentile(0.5),
            p10: percentile(0.1),
            p90: percentile(0.9),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
        })
    }
}

/// The `q` quantile (0 to 1) of `sorted` (ascending, not empty), by linear
/// interpolation between order statistics as numpy's default: the one
/// percentile of every figure and benchmark of hmc.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let rank = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (low, high) = (rank.floor() as usize, rank.ceil() as usize);
    sorted[low] + (sorted[high] - sorted[low]) * (rank - low as f64)
}

/// What a Monte Carlo study found (written as `summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudySummary {
    /// Hidden units of each net.
    pub hidden_units: usize,
    /// Trials run.
    pub trials: usize,
    /// RMS interaction force over the metrics window, over the finished trials (N).
    pub rms_interaction_n: Option<Distribution>,
    /// RMS interaction force with the RLNNs off (N).
    pub baseline_rms_interaction_n: f64,
    /// Finished trials whose RMS interaction force exceeds the baseline.
    pub worse_than_baseline: usize,
    /// Trials in which a correction was cut to the envelope.
    pub hit_envelope: usize,
    /// Trials in which an actuator reached an end stop.
    pub hit_end_stops: usize,
    /// Trials the plant stopped (left its physical range).
    pub failed: usize,
    /// Finished trials the safety layer tripped, the baseline's included (0
    /// with the default limits: docs/safety.md).
    pub tripped: usize,
    /// The largest value each limit saw, per agent, over the finished trials
    /// and the baseline, beside the limit.
    pub margins: Margins,
}

/// Trips and margins of several parts (e.g. a study's cells) added up: the
/// trips summed, the margins merged.
pub fn safety_total(
    parts: impl IntoIterator<Item = (usize, Option<Margins>)>,
) -> (usize, Option<Margins>) {
    parts
        .into_iter()
        .fold((0, None), |(tripped, total), (n, margins)| {
            let total = match (total, margins) {
                (Some(mut t), Some(m)) => {
                    t.merge(&m);
                    Some(t)
                }
                (t, m) => t.or(m),
            };
            (tripped + n, total)
        })
}

/// How many of `summaries` tripped the safety layer, and their margins merged
/// (the larger of each figure); `None` for no summary.
pub fn safety_of<'a>(
    summaries: impl IntoIterator<Item = &'a TrialSummary>,
) -> (usize, Option<Margins>) {
    safety_total(
        summaries
            .into_iter()
            .map(|s| (usize::from(s.safety.tripped), Some(s.safety.margins))),
    )
}

impl StudySummary {
    /// Summarises `outcomes` against the baseline trial.
    pub fn new(hidden_units: usize, outcomes: &[TrialOutcome], baseline: &TrialSummary) -> Self {
        let finished: Vec<&TrialSummary> = outcomes
            .iter()
            .filter_map(|o| o.result.as_ref().ok())
            .collect();
        let rms: Vec<f64> = finished
            .iter()
            .map(|s| s.metrics.rms_interaction_n)
            .collect();
        let base = baseline.metrics.rms_interaction_n;
        let (tripped, margins) = safety_of(finished.iter().copied().chain([baseline]));
        Self {
            hidden_units,
            trials: outcomes.len(),
            rms_interaction_n: Distribution::of(&rms),
            baseline_rms_interaction_n: base,
            worse_than_baseline: rms.iter().filter(|&&r| r > base).count(),
            hit_envelope: finished.iter().filter(|s| s.envelope_hits > 0).count(),
            hit_end_stops: finished.iter().filter(|s| s.end_stop_steps > 0).count(),
            failed: outcomes.len() - finished.len(),
            tripped,
            margins: margins.expect("the baseline at least"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distribution_matches_numpy_linear_percentiles() {
        let d = Distribution::of(&[4.0, 1.0, 3.0, 2.0, 5.0]).unwrap();
        assert_eq!((d.min, d.max, d.median, d.mean), (1.0, 5.0, 3.0, 3.0));
        assert!((d.p10 - 1.4).abs() < 1e-12);
        assert!((d.p90 - 4.6).abs() < 1e-12);
        assert!(Distribution::of(&[]).is_none());
    }
}
