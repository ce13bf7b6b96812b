//! Robustness of the learning coordination to the object: the tests that the
//! paper mentions at the end of section IV and leaves out "for the sake of
//! brevity".
//!
//! Two studies, both pure and in parallel over trials (rayon; results in a fixed
//! order, so the numbers do not depend on the thread count):
//!
//! - **Grid**: objects of other characteristics. Table II's mass, contact
//!   stiffness and contact damping are each scaled by a factor; every cell runs
//!   the baseline (RLNNs off) and `trials` learning trials (learning for the whole
//!   trial, seeds `0..trials`), judged over the configuration's metrics window
//!   (the last 10 s of 120 s), as the Monte Carlo study of Fig. 4 is.
//! - **Sudden changes**: learning throughout, and at `change_at_s` one parameter
//!   of the object jumps by a factor (the plant's state is kept). The RMS
//!   interaction force is taken just before the change, just after it (the
//!   transient) and at the end of the trial (re-adapted), each against the
//!   baseline run (RLNNs off) with the same change.
//!
//! What "stable" means is fixed in advance, in [`RobustnessPlan::stable_ratio`]
//! and the docs of [`GridCell::stable`] and [`ChangeResult::stable`].

mod changes;
mod grid;
#[cfg(test)]
mod tests;

pub use changes::{ChangeResult, ChangeWindow};
pub use grid::GridCell;

use crate::batch::{run_batched_observed, LANES};
use crate::experiments::{baseline, learning_throughout};
use crate::trial::{run_trial, TickRecord, TrialSummary};
use hmc_config::{Config, ConfigError, ObjectChange};
use hmc_plant::ObjectParams;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Why a study could not be run.
#[derive(Debug, thiserror::Error)]
pub enum RobustnessError {
    /// The plan itself is impossible.
    #[error("robustness plan: `{field}` = {found}: expected {expected}")]
    Plan {
        /// The field of [`RobustnessPlan`].
        field: &'static str,
        /// What was expected.
        expected: String,
        /// The value found.
        found: String,
    },
    /// A configuration derived from the base configuration is invalid (the
    /// base configuration names the key).
    #[error("{what}")]
    Config {
        /// Which cell or change.
        what: String,
        /// The validation error.
        #[source]
        source: ConfigError,
    },
}

/// One of the object's parameters that the studies scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectParameter {
    /// Mass `M`.
    Mass,
    /// Contact stiffness `k`.
    Stiffness,
    /// Contact damping `d`.
    Damping,
}

impl ObjectParameter {
    /// All three, in the order mass, stiffness, damping.
    pub const ALL: [Self; 3] = [Self::Mass, Self::Stiffness, Self::Damping];

    /// The parameter's name as written in the outputs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Mass => "mass",
            Self::Stiffness => "stiffness",
            Self::Damping => "damping",
        }
    }

    /// `object` with this parameter multiplied by `factor`.
    pub fn scaled(self, object: &ObjectParams, factor: f64) -> ObjectParams {
        let mut object = object.clone();
        match self {
            Self::Mass => object.mass_kg *= factor,
            Self::Stiffness => object.stiffness_n_per_m *= factor,
            Self::Damping => object.damping_n_s_per_m *= factor,
        }
        object
    }

    /// The change at `at_s` that multiplies this parameter of `object` by `factor`.
    pub fn change(self, object: &ObjectParams, at_s: f64, factor: f64) -> ObjectChange {
        let scaled = self.scaled(object, factor);
        ObjectChange {
            at_s,
            mass_kg: (self == Self::Mass).then_some(scaled.mass_kg),
            stiffness_n_per_m: (self == Self::Stiffness).then_some(scaled.stiffness_n_per_m),
            damping_n_s_per_m: (self == Self::Damping).then_some(scaled.damping_n_s_per_m),
        }
    }
}

/// What the robustness studies run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustnessPlan {
    /// Learning trials per grid cell and per change (seeds `0..trials`).
    pub trials: u64,
    /// Factors on Table II's mass for the grid.
    pub mass_factors: Vec<f64>,
    /// Factors on Table II's contact stiffness for the grid.
    pub stiffness_factors: Vec<f64>,
    /// Factors on Table II's contact damping for the grid.
    pub damping_factors: Vec<f64>,
    /// When the object changes in the sudden-change study (s).
    pub change_at_s: f64,
    /// Factors of the sudden changes, each applied to each parameter in turn.
    pub change_factors: Vec<f64>,
    /// Learning counts as stable only if the mean RMS interaction force after
    /// learning is below this fraction of the baseline's.
    pub stable_ratio: f64,
}

impl Default for RobustnessPlan {
    /// The study of the reproduction: mass x {0.25, 0.5, 1, 2, 4}, stiffness and
    /// damping x {0.5, 1, 2}; changes x {0.25, 0.5, 2, 4} at 60 s; 20 trials;
    /// stable below 50 % of the baseline.
    fn default() -> Self {
        Self {
            trials: 20,
            mass_factors: vec![0.25, 0.5, 1.0, 2.0, 4.0],
            stiffness_factors: vec![0.5, 1.0, 2.0],
            damping_factors: vec![0.5, 1.0, 2.0],
            change_at_s: 60.0,
            change_factors: vec![0.25, 0.5, 2.0, 4.0],
            stable_ratio: 0.5,
        }
    }
}

impl RobustnessPlan {
    /// The grid's cells as `(mass, stiffness, damping)` factors, damping fastest.
    pub fn grid_factors(&self) -> Vec<[f64; 3]> {
        let mut cells = Vec::new();
        for &m in &self.mass_factors {
            for &k in &self.stiffness_factors {
                for &d in &self.damping_factors {
                    cells.push([m, k, d]);
                }
            }
        }
        cells
    }

    /// The sudden changes: first the unchanged control (`None`, factor 1), then
    /// every factor for the mass, the stiffness and the damping in turn.
    pub fn changes(&self) -> Vec<(Option<ObjectParameter>, f64)> {
        let mut changes = vec![(None, 1.0)];
        for parameter in ObjectParameter::ALL {
            changes.extend(self.change_factors.iter().map(|&f| (Some(parameter), f)));
        }
        changes
    }

    /// Trials the grid runs, baselines included.
    pub fn grid_trials(&self) -> u64 {
        self.grid_factors().len() as u64 * (self.trials + 1)
    }

    /// Trials the sudden-change study runs, baselines included.
    pub fn change_trials(&self) -> u64 {
        self.changes().len() as u64 * (self.trials + 1)
    }

    /// Checks the plan against the base configuration.
    pub fn check(&self, config: &Config) -> Result<(), RobustnessError> {
        let fail = |field, expected: &str, found: String| RobustnessError::Plan {
            field,
            expected: expected.to_string(),
            found,
        };
        if self.trials == 0 {
            return Err(fail("trials", "at least 1", "0".into()));
        }
        for (field, factors) in [
            ("mass_factors", &self.mass_factors),
            ("stiffness_factors", &self.stiffness_factors),
            ("damping_factors", &self.damping_factors),
            ("change_factors", &self.change_factors),
        ] {
            if let Some(bad) = factors.iter().find(|f| !(f.is_finite() && **f > 0.0)) {
                return Err(fail(field, "finite factors > 0", bad.to_string()));
            }
        }
        if !(self.stable_ratio.is_finite() && self.stable_ratio > 0.0) {
            return Err(fail(
                "stable_ratio",
                "a finite number > 0",
                self.stable_ratio.to_string(),
            ));
        }
        let window = config.trial.metrics_window_s;
        let duration = config.trial.duration_s;
        let at = self.change_at_s;
        if !(at.is_finite() && at >= window && at + window <= duration) {
            return Err(fail(
                "change_at_s",
                &format!(
                    "a time with a whole metrics window ({window} s) before it and after it, \
                     within the {duration}-s trial"
                ),
                at.to_string(),
            ));
        }
        Ok(())
    }
}

/// Everything the robustness studies found (written as `robustness.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustnessReport {
    /// What was run.
    pub plan: RobustnessPlan,
    /// The nominal object (Table II, or the configuration's).
    pub nominal_object: ObjectParams,
    /// Duration of every trial (s).
    pub duration_s: f64,
    /// Length of the metrics windows (s).
    pub window_s: f64,
    /// The grid of objects, mass slowest, damping fastest.
    pub grid: Vec<GridCell>,
    /// The sudden changes, the unchanged control first.
    pub changes: Vec<ChangeResult>,
}

impl RobustnessReport {
    /// The grid cells where learning is not stable.
    pub fn unstable_cells(&self) -> impl Iterator<Item = &GridCell> {
        self.grid.iter().filter(|c| !c.stable)
    }

    /// The sudden changes after which learning did not settle stably.
    pub fn unstable_changes(&self) -> impl Iterator<Item = &ChangeResult> {
        self.changes.iter().filter(|c| !c.stable)
    }
}

/// Runs both studies on top of `config` (its plant, agents, trajectory,
/// duration and metrics window; its phases and object change are replaced),
/// calling `on_trial` after each trial. Every trial runs through `trial` if it is
/// given (the `hmc` binary's `--distributed`), in process otherwise (the
/// learning trials [`LANES`] at a time in SIMD lanes): the numbers are the same.
pub fn run_robustness(
    config: &Config,
    plan: &RobustnessPlan,
    trial: Option<&TrialFn>,
    on_trial: &(dyn Fn() + Sync),
) -> Result<RobustnessReport, RobustnessError> {
    plan.check(config)?;
    let study = Study {
        config,
        plan,
        trial,
        on_trial,
    };
    Ok(RobustnessReport {
        plan: plan.clone(),
        nominal_object: config.plant.object.clone(),
        duration_s: config.trial.duration_s,
        window_s: config.trial.metrics_window_s,
        grid: grid::run(&study)?,
        changes: changes::run(&study)?,
    })
}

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
struct Study<'a> {
    config: &'a Config,
    plan: &'a RobustnessPlan,
    trial: Option<&'a TrialFn<'a>>,
    on_trial: &'a (dyn Fn() + Sync),
}

/// One case of a study (a grid cell, a change): its baseline (RLNNs off) and
/// its learning configuration (learning throughout, seed to be set).
struct Case {
    baseline: Config,
    learning: Config,
}

impl Case {
    /// The case of `config` with `object` and `change`; `what` names it in an error.
    fn new(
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
    fn seeded(&self, seed: u64) -> Config {
        let mut c = self.learning.clone();
        c.trial.seed = seed;
        c
    }
}

/// The results of a case's trials (`Err`: why the trial stopped).
struct CaseResults<T> {
    /// The baseline run (RLNNs off).
    baseline: Result<T, String>,
    /// The learning trials, seeds in order.
    learning: Vec<Result<T, String>>,
}

/// What a study measures of each trial: fed every tick in order, then finished
/// with the trial's summary.
trait Measure: Clone {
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
    fn run_cases<M: Measure>(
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
