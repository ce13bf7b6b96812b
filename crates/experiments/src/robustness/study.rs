//! How a robustness study runs its cases: each case's baseline and learning
//! trials, in process (in SIMD lanes) or through a given trial function.

use super::plan::{RobustnessError, RobustnessPlan};
use crate::batch::{run_batched_observed, LANES};
use crate::experiments::{baseline, learning_throughout};
use crate::trial::{run_trial, TickRecord, TrialSummary};
use hmc_config::{Config, ObjectChange};
use hmc_plant::ObjectParams;
use rayon::prelude::*;

/// Runs one trial of a configuration, calling the closure at every tick: in
/// process ([`in_process`]) or across the real processes (the `hmc` binary's
/// `--distributed`). It must give the same numbers either way.
pub type TrialFn<'a> =
    dyn Fn(&Config, &mut dyn FnMut(&TickRecord)) -> Result<TrialSummary, String> + Sync + 'a;

/// The in-process [`TrialFn`].
pub fn in_process(
    config: &Config,
    on_tick: &mut dyn FnMut(&TickRecord),
) -> Result<TrialSummary, String> {
    run_trial(config, on_tick).map_err(|e| e.to_string())
}

/// One study's run: the base configuration, the checked plan, how a trial runs
/// and what to call after each.
pub(super) struct Study<'a> {
    pub(super) config: &'a Config,
    pub(super) plan: &'a RobustnessPlan,
    pub(super) trial: Option<&'a TrialFn<'a>>,
    pub(super) on_trial: &'a (dyn Fn() + Sync),
}

/// One case of a study (a grid cell, a change): its baseline (RLNNs off) and
/// its learning configuration (learning throughout, seed to be set).
pub(super) struct Case {
    pub(super) baseline: Config,
    pub(super) learning: Config,
}

impl Case {
    /// The case of `config` with `object` and `change`; `what` names it in an error.
    pub(super) fn new(
        config: &Config,
        object: ObjectParams,
        change: Option<ObjectChange>,
        what: impl Fn() -> String,
    ) -> Result<Self, RobustnessError> {
        let mut c = config.clone();
        c.plant.object = object;
        c.trial.object_change = change;
        c.trial.seed = 0;
        let case = Self {
            baseline: baseline(&c),
            learning: learning_throughout(&c),
        };
        for c in [&case.baseline, &case.learning] {
            c.validate().map_err(|source| RobustnessError::Config {
                what: what(),
                source,
            })?;
        }
        Ok(case)
    }

    /// The learning configuration with `seed`.
    pub(super) fn seeded(&self, seed: u64) -> Config {
        let mut c = self.learning.clone();
        c.trial.seed = seed;
        c
    }
}

/// The results of a case's trials (`Err`: why the trial stopped).
pub(super) struct CaseResults<T> {
    /// The baseline run (RLNNs off).
    pub(super) baseline: Result<T, String>,
    /// The learning trials, seeds in order.
    pub(super) learning: Vec<Result<T, String>>,
}

/// What a study measures of each trial: fed every tick in order, then finished
/// with the trial's summary.
pub(super) trait Measure: Clone {
    /// The figures of one trial.
    type Trial: Send;
    /// Adds one tick.
    fn record(&mut self, record: &TickRecord);
    /// The trial's figures, given its summary.
    fn finish(&self, summary: TrialSummary) -> Self::Trial;
}

impl<'a> Study<'a> {
    /// Every case's baseline and `plan.trials` learning trials (seeds
    /// `0..trials`), each measured by a fresh `measure(config)`: results per
    /// case; `on_trial` after each.
    ///
    /// Through `trial` if given, every trial on its own (in parallel); in
    /// process otherwise, the baselines alone and the learning trials
    /// [`LANES`] at a time in SIMD lanes.
    pub(super) fn run_cases<M: Measure>(
        &self,
        cases: &[Case],
        measure: impl Fn(&Config) -> M + Sync,
    ) -> Vec<CaseResults<M::Trial>> {
        let one = |config: &Config| {
            let mut m = measure(config);
            let summary = match self.trial {
                Some(trial) => trial(config, &mut |r| m.record(r)),
                None => in_process(config, &mut |r| m.record(r)),
            };
            summary.map(|s| m.finish(s))
        };
        let lanes = |config: &Config, seeds: &[u64]| {
            let mut measures = vec![measure(config); seeds.len()];
            run_batched_observed(config, seeds, |i, r| measures[i].record(r))
                .into_iter()
                .zip(&measures)
                .map(|(result, m)| result.map(|s| m.finish(s)).map_err(|e| e.to_string()))
                .collect()
        };
        let seeds: Vec<u64> = (0..self.plan.trials).collect();
        let chunk = if self.trial.is_some() { 1 } else { LANES };
        let work: Vec<(usize, &[u64])> = (0..cases.len())
            .flat_map(|case| seeds.chunks(chunk).map(move |c| (case, c)))
            .collect();
        let (baselines, batches) = rayon::join(
            || {
                cases
                    .par_iter()
                    .map(|case| {
                        let result = one(&case.baseline);
                        (self.on_trial)();
                        result
                    })
                    .collect::<Vec<_>>()
            },
            || {
                work.into_par_iter()
                    .map(|(case, seeds)| {
                        let trials = match seeds {
                            [seed] if self.trial.is_some() => vec![one(&cases[case].seeded(*seed))],
                            seeds => lanes(&cases[case].learning, seeds),
                        };
                        trials.iter().for_each(|_| (self.on_trial)());
                        (case, trials)
                    })
                    .collect::<Vec<_>>()
            },
        );
        let mut results: Vec<CaseResults<M::Trial>> = baselines
            .into_iter()
            .map(|baseline| CaseResults {
                baseline,
                learning: Vec::new(),
            })
            .collect();
        for (case, trials) in batches {
            results[case].learning.extend(trials);
        }
        results
    }
}
