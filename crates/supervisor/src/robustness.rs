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

use crate::batch::{run_batched, run_batched_observed, LANES};
use crate::experiments::{baseline, learning_throughout, Distribution};
use crate::metrics::{MetricsAccumulator, WindowMetrics};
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

/// One object of the grid and how learning fared with it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridCell {
    /// Factor on Table II's mass.
    pub mass_factor: f64,
    /// Factor on Table II's contact stiffness.
    pub stiffness_factor: f64,
    /// Factor on Table II's contact damping.
    pub damping_factor: f64,
    /// The object of the cell.
    pub object: ObjectParams,
    /// RMS interaction force of the baseline (RLNNs off) over the window (N);
    /// `None` if the baseline stopped.
    pub baseline_rms_interaction_n: Option<f64>,
    /// Why the baseline stopped, if it did.
    pub baseline_error: Option<String>,
    /// Learning trials run.
    pub trials: usize,
    /// RMS interaction force after learning, over the finished trials (N).
    pub rms_interaction_n: Option<Distribution>,
    /// Mean RMS after learning over the baseline's.
    pub mean_ratio: Option<f64>,
    /// Median RMS after learning over the baseline's.
    pub median_ratio: Option<f64>,
    /// 90th percentile of the RMS after learning over the baseline's.
    pub p90_ratio: Option<f64>,
    /// Finished trials whose RMS exceeds the baseline's.
    pub worse_than_baseline: usize,
    /// Trials in which a correction was cut to the envelope.
    pub hit_envelope: usize,
    /// Trials in which an actuator reached an end stop.
    pub hit_end_stops: usize,
    /// Trials the plant stopped (it left its physical range).
    pub stopped: usize,
    /// Learning stays stable: the baseline finished, no trial stopped, no trial
    /// ended worse than the baseline, and the mean RMS after learning is below
    /// [`RobustnessPlan::stable_ratio`] times the baseline's.
    pub stable: bool,
    /// RMS interaction force of each trial in seed order (`None`: it stopped) (N).
    pub rms_by_seed: Vec<Option<f64>>,
}

/// RMS figures of the learning trials and the baseline over one window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowFigures {
    /// The window `[start, end)` (s).
    pub window_s: [f64; 2],
    /// RMS interaction force of the baseline run (RLNNs off, same change) (N).
    pub baseline_rms_n: Option<f64>,
    /// Peak `max(|F1|, |F2|)` of the baseline run (N).
    pub baseline_peak_n: Option<f64>,
    /// RMS interaction force of the learning trials (N).
    pub rms_n: Option<Distribution>,
    /// Mean RMS of the learning trials over the baseline's.
    pub mean_ratio: Option<f64>,
    /// Peak `max(|F1|, |F2|)` of the learning trials (N).
    pub peak_n: Option<Distribution>,
    /// Finished learning trials whose RMS exceeds the baseline's in this window.
    pub worse_than_baseline: usize,
}

/// One sudden change of the object and how learning reacted to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChangeResult {
    /// The parameter that changes; `None` for the unchanged control.
    pub parameter: Option<ObjectParameter>,
    /// Its factor (1 for the control).
    pub factor: f64,
    /// When it changes (s).
    pub at_s: f64,
    /// The object after the change.
    pub object_after: ObjectParams,
    /// Learning trials run.
    pub trials: usize,
    /// Just before the change: `[at - window, at)`.
    pub before: WindowFigures,
    /// The transient: `[at, at + window)`.
    pub transient: WindowFigures,
    /// Re-adapted: the last window of the trial.
    pub readapted: WindowFigures,
    /// Why the baseline run stopped, if it did.
    pub baseline_error: Option<String>,
    /// Trials in which a correction was cut to the envelope.
    pub hit_envelope: usize,
    /// Trials in which an actuator reached an end stop.
    pub hit_end_stops: usize,
    /// Trials the plant stopped (it left its physical range).
    pub stopped: usize,
    /// Learning reacts stably: the baseline finished, no trial stopped, no trial
    /// ends (re-adapted window) worse than the baseline with the changed object,
    /// and the mean re-adapted RMS is below [`RobustnessPlan::stable_ratio`]
    /// times that baseline's.
    pub stable: bool,
    /// Mean over the finished trials of the RMS interaction force of each
    /// second of the trial (N): the course of re-adaptation.
    pub rms_by_second_n: Vec<f64>,
    /// The same for the baseline run (N).
    pub baseline_rms_by_second_n: Vec<f64>,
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
    let grid = match trial {
        Some(trial) => run_grid_with(config, plan, on_trial, trial)?,
        None => run_grid(config, plan, on_trial)?,
    };
    Ok(RobustnessReport {
        plan: plan.clone(),
        nominal_object: config.plant.object.clone(),
        duration_s: config.trial.duration_s,
        window_s: config.trial.metrics_window_s,
        grid,
        changes: run_changes(config, plan, on_trial, trial)?,
    })
}

/// A trial to run: the baseline of a case (`None`) or a learning trial's seed.
type Job = (usize, Option<u64>);

/// Every job of `cases` cases of `trials` seeds each, baselines first.
fn jobs(cases: usize, trials: u64) -> Vec<Job> {
    (0..cases)
        .flat_map(|case| {
            std::iter::once((case, None)).chain((0..trials).map(move |s| (case, Some(s))))
        })
        .collect()
}

/// The trials of [`jobs`], in process: per case its baseline
/// (`configs[case][0]`) alone by `alone`, then its learning trials
/// (`configs[case][1]`) [`LANES`] seeds at a time by `batch`, the batches in
/// parallel; results in the order of [`jobs`], `on_trial` after each.
fn run_in_batches<T: Send>(
    configs: &[[Config; 2]],
    trials: u64,
    on_trial: &(dyn Fn() + Sync),
    alone: impl Fn(&Config) -> T + Sync,
    batch: impl Fn(&Config, &[u64]) -> Vec<T> + Sync,
) -> Vec<T> {
    let seeds: Vec<u64> = (0..trials).collect();
    let work: Vec<(usize, Option<&[u64]>)> = (0..configs.len())
        .flat_map(|case| {
            let batches = seeds.chunks(LANES).map(move |c| (case, Some(c)));
            std::iter::once((case, None)).chain(batches)
        })
        .collect();
    work.into_par_iter()
        .flat_map_iter(|(case, seeds)| {
            let results = match seeds {
                None => vec![alone(&configs[case][0])],
                Some(seeds) => batch(&configs[case][1], seeds),
            };
            results.iter().for_each(|_| on_trial());
            results
        })
        .collect()
}

/// The configuration of one case, with the seed of `job`.
fn seeded(configs: &[[Config; 2]], job: Job) -> Config {
    let (case, seed) = job;
    match seed {
        None => configs[case][0].clone(),
        Some(seed) => {
            let mut c = configs[case][1].clone();
            c.trial.seed = seed;
            c
        }
    }
}

/// The baseline and learning configurations of `config` with `object` and `change`.
fn case_configs(
    config: &Config,
    object: ObjectParams,
    change: Option<ObjectChange>,
    what: impl Fn() -> String,
) -> Result<[Config; 2], RobustnessError> {
    let mut c = config.clone();
    c.plant.object = object;
    c.trial.object_change = change;
    c.trial.seed = 0;
    let configs = [baseline(&c), learning_throughout(&c)];
    for c in &configs {
        c.validate().map_err(|source| RobustnessError::Config {
            what: what(),
            source,
        })?;
    }
    Ok(configs)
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

/// The objects of other characteristics, every trial in process (the
/// learning trials of a cell [`LANES`] at a time in SIMD lanes).
fn run_grid(
    config: &Config,
    plan: &RobustnessPlan,
    on_trial: &(dyn Fn() + Sync),
) -> Result<Vec<GridCell>, RobustnessError> {
    grid(config, plan, |configs| {
        run_in_batches(
            configs,
            plan.trials,
            on_trial,
            |config| in_process(config, &mut |_| {}),
            |config, seeds| {
                run_batched(config, seeds)
                    .into_iter()
                    .map(|r| r.map_err(|e| e.to_string()))
                    .collect()
            },
        )
    })
}

/// [`run_grid`] with every trial run by `trial`.
fn run_grid_with(
    config: &Config,
    plan: &RobustnessPlan,
    on_trial: &(dyn Fn() + Sync),
    trial: &TrialFn,
) -> Result<Vec<GridCell>, RobustnessError> {
    grid(config, plan, |configs| {
        jobs(configs.len(), plan.trials)
            .into_par_iter()
            .map(|job| {
                let result = trial(&seeded(configs, job), &mut |_| {});
                on_trial();
                result
            })
            .collect()
    })
}

/// The grid study, with `run` giving the results of every cell's
/// configurations (baseline and learning) in the order of [`jobs`].
fn grid(
    config: &Config,
    plan: &RobustnessPlan,
    run: impl FnOnce(&[[Config; 2]]) -> Vec<Result<TrialSummary, String>>,
) -> Result<Vec<GridCell>, RobustnessError> {
    plan.check(config)?;
    let cells = plan.grid_factors();
    let configs = cells
        .iter()
        .map(|&[m, k, d]| {
            let nominal = &config.plant.object;
            let object = ObjectParams {
                mass_kg: nominal.mass_kg * m,
                stiffness_n_per_m: nominal.stiffness_n_per_m * k,
                damping_n_s_per_m: nominal.damping_n_s_per_m * d,
                length_m: nominal.length_m,
            };
            case_configs(config, object, None, || {
                format!("grid cell mass x{m}, stiffness x{k}, damping x{d}")
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let results = run(&configs);
    let per_case = plan.trials as usize + 1;
    Ok(cells
        .iter()
        .zip(&configs)
        .zip(results.chunks(per_case))
        .map(|((&[m, k, d], configs), results)| {
            grid_cell([m, k, d], &configs[0].plant.object, results, plan)
        })
        .collect())
}

fn grid_cell(
    [mass_factor, stiffness_factor, damping_factor]: [f64; 3],
    object: &ObjectParams,
    results: &[Result<TrialSummary, String>],
    plan: &RobustnessPlan,
) -> GridCell {
    let (base, trials) = results.split_first().expect("a baseline and the trials");
    let base_rms = base.as_ref().ok().map(|s| s.metrics.rms_interaction_n);
    let finished: Vec<&TrialSummary> = trials.iter().filter_map(|r| r.as_ref().ok()).collect();
    let rms: Vec<f64> = finished
        .iter()
        .map(|s| s.metrics.rms_interaction_n)
        .collect();
    let distribution = Distribution::of(&rms);
    let ratio = |value: fn(&Distribution) -> f64| {
        distribution
            .as_ref()
            .zip(base_rms)
            .map(|(d, b)| value(d) / b)
    };
    let worse = base_rms.map_or(0, |b| rms.iter().filter(|&&r| r > b).count());
    let stopped = trials.len() - finished.len();
    let mean_ratio = ratio(|d| d.mean);
    GridCell {
        mass_factor,
        stiffness_factor,
        damping_factor,
        object: object.clone(),
        baseline_rms_interaction_n: base_rms,
        baseline_error: base.as_ref().err().cloned(),
        trials: trials.len(),
        rms_interaction_n: distribution,
        mean_ratio,
        median_ratio: ratio(|d| d.median),
        p90_ratio: ratio(|d| d.p90),
        worse_than_baseline: worse,
        hit_envelope: finished.iter().filter(|s| s.envelope_hits > 0).count(),
        hit_end_stops: finished.iter().filter(|s| s.end_stop_steps > 0).count(),
        stopped,
        stable: stopped == 0 && worse == 0 && mean_ratio.is_some_and(|r| r < plan.stable_ratio),
        rms_by_seed: trials
            .iter()
            .map(|r| r.as_ref().ok().map(|s| s.metrics.rms_interaction_n))
            .collect(),
    }
}

/// A trial of the sudden-change study: its summary, its figures over the three
/// windows and its RMS interaction force of every second.
#[derive(Debug, Clone)]
struct WindowedTrial {
    summary: TrialSummary,
    windows: [WindowMetrics; 3],
    rms_by_second_n: Vec<f64>,
}

/// Measures a trial's windows and every second, tick by tick.
#[derive(Debug, Clone)]
struct WindowRecorder {
    bounds: [[u64; 2]; 3],
    accumulators: [MetricsAccumulator; 3],
    per_second: u64,
    squares: Vec<[f64; 3]>,
}

impl WindowRecorder {
    /// A recorder of the windows `windows_s` of `config`'s trial.
    fn new(config: &Config, windows_s: [[f64; 2]; 3]) -> Self {
        let rate = config.plant.control_rate_hz;
        let to_tick = |t: f64| (t * rate).round() as u64;
        let per_second = to_tick(1.0).max(1);
        let seconds = config.trial.ticks(rate).div_ceil(per_second) as usize;
        Self {
            bounds: windows_s.map(|[a, b]| [to_tick(a), to_tick(b)]),
            accumulators: windows_s.map(|w| MetricsAccumulator::new(to_tick(w[0]), w)),
            per_second,
            squares: vec![[0.0f64; 3]; seconds],
        }
    }

    /// Adds one tick.
    fn record(&mut self, record: &TickRecord) {
        let o = &record.observation;
        let (f1, f2) = (o.forces.f1_n, o.forces.f2_n);
        for (acc, [_, end]) in self.accumulators.iter_mut().zip(self.bounds) {
            if o.tick < end {
                acc.add(o.tick, f1, f2, o.position_error_m());
            }
        }
        if let Some(bin) = self.squares.get_mut((o.tick / self.per_second) as usize) {
            *bin = [bin[0] + f1 * f1, bin[1] + f2 * f2, bin[2] + 1.0];
        }
    }

    /// The trial's figures, given its summary.
    fn finish(&self, summary: TrialSummary) -> WindowedTrial {
        WindowedTrial {
            summary,
            windows: self.accumulators.each_ref().map(|a| a.finish()),
            rms_by_second_n: self
                .squares
                .iter()
                .map(|&[s1, s2, n]| {
                    let n = n.max(1.0);
                    0.5 * ((s1 / n).sqrt() + (s2 / n).sqrt())
                })
                .collect(),
        }
    }
}

/// Runs `config`'s trial through `trial`, measuring the windows `windows_s`
/// and every second.
fn windowed_trial(
    config: &Config,
    windows_s: [[f64; 2]; 3],
    trial: &TrialFn,
) -> Result<WindowedTrial, String> {
    let mut recorder = WindowRecorder::new(config, windows_s);
    let summary = trial(config, &mut |r| recorder.record(r))?;
    Ok(recorder.finish(summary))
}

/// The learning trials of `seeds` of `config` in SIMD lanes, measured as
/// [`windowed_trial`] measures one.
fn windowed_batch(
    config: &Config,
    windows_s: [[f64; 2]; 3],
    seeds: &[u64],
) -> Vec<Result<WindowedTrial, String>> {
    let mut recorders = vec![WindowRecorder::new(config, windows_s); seeds.len()];
    run_batched_observed(config, seeds, |i, r| recorders[i].record(r))
        .into_iter()
        .zip(&recorders)
        .map(|(result, recorder)| {
            result
                .map(|s| recorder.finish(s))
                .map_err(|e| e.to_string())
        })
        .collect()
}

/// The sudden changes of the object, every trial run by `trial` if it is
/// given, in process otherwise (the learning trials of a change [`LANES`] at
/// a time in SIMD lanes).
fn run_changes(
    config: &Config,
    plan: &RobustnessPlan,
    on_trial: &(dyn Fn() + Sync),
    trial: Option<&TrialFn>,
) -> Result<Vec<ChangeResult>, RobustnessError> {
    plan.check(config)?;
    let at = plan.change_at_s;
    let window = config.trial.metrics_window_s;
    let duration = config.trial.duration_s;
    let windows_s = [
        [at - window, at],
        [at, at + window],
        [duration - window, duration],
    ];
    let nominal = &config.plant.object;
    let changes = plan.changes();
    let configs = changes
        .iter()
        .map(|&(parameter, factor)| {
            let change = parameter.map(|p| p.change(nominal, at, factor));
            case_configs(config, nominal.clone(), change, || match parameter {
                Some(p) => format!("change of the {} x{factor} at {at} s", p.name()),
                None => "unchanged control".to_string(),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let results: Vec<Result<WindowedTrial, String>> = match trial {
        Some(trial) => jobs(changes.len(), plan.trials)
            .into_par_iter()
            .map(|job| {
                let result = windowed_trial(&seeded(&configs, job), windows_s, trial);
                on_trial();
                result
            })
            .collect(),
        None => run_in_batches(
            &configs,
            plan.trials,
            on_trial,
            |config| windowed_trial(config, windows_s, &in_process),
            |config, seeds| windowed_batch(config, windows_s, seeds),
        ),
    };
    let per_case = plan.trials as usize + 1;
    Ok(changes
        .iter()
        .zip(results.chunks(per_case))
        .map(|(&(parameter, factor), results)| {
            let object_after = parameter.map_or(nominal.clone(), |p| p.scaled(nominal, factor));
            change_result(
                parameter,
                factor,
                at,
                object_after,
                windows_s,
                results,
                plan,
            )
        })
        .collect())
}

fn peak(m: &WindowMetrics) -> f64 {
    m.peak_f1_n.max(m.peak_f2_n)
}

fn window_figures(
    i: usize,
    window_s: [f64; 2],
    base: Option<&WindowedTrial>,
    finished: &[&WindowedTrial],
) -> WindowFigures {
    let baseline_rms_n = base.map(|b| b.windows[i].rms_interaction_n);
    let rms: Vec<f64> = finished
        .iter()
        .map(|t| t.windows[i].rms_interaction_n)
        .collect();
    let peaks: Vec<f64> = finished.iter().map(|t| peak(&t.windows[i])).collect();
    let rms_n = Distribution::of(&rms);
    WindowFigures {
        window_s,
        baseline_rms_n,
        baseline_peak_n: base.map(|b| peak(&b.windows[i])),
        mean_ratio: rms_n.as_ref().zip(baseline_rms_n).map(|(d, b)| d.mean / b),
        rms_n,
        peak_n: Distribution::of(&peaks),
        worse_than_baseline: baseline_rms_n.map_or(0, |b| rms.iter().filter(|&&r| r > b).count()),
    }
}

fn change_result(
    parameter: Option<ObjectParameter>,
    factor: f64,
    at_s: f64,
    object_after: ObjectParams,
    windows_s: [[f64; 2]; 3],
    results: &[Result<WindowedTrial, String>],
    plan: &RobustnessPlan,
) -> ChangeResult {
    let (base, trials) = results.split_first().expect("a baseline and the trials");
    let base_ok = base.as_ref().ok();
    let finished: Vec<&WindowedTrial> = trials.iter().filter_map(|r| r.as_ref().ok()).collect();
    let [before, transient, readapted] =
        [0, 1, 2].map(|i| window_figures(i, windows_s[i], base_ok, &finished));
    let stopped = trials.len() - finished.len();
    let seconds = finished.first().map_or(0, |t| t.rms_by_second_n.len());
    let rms_by_second_n = (0..seconds)
        .map(|s| finished.iter().map(|t| t.rms_by_second_n[s]).sum::<f64>() / finished.len() as f64)
        .collect();
    let stable = base_ok.is_some()
        && stopped == 0
        && readapted.worse_than_baseline == 0
        && readapted.mean_ratio.is_some_and(|r| r < plan.stable_ratio);
    ChangeResult {
        parameter,
        factor,
        at_s,
        object_after,
        trials: trials.len(),
        before,
        transient,
        readapted,
        baseline_error: base.as_ref().err().cloned(),
        hit_envelope: finished
            .iter()
            .filter(|t| t.summary.envelope_hits > 0)
            .count(),
        hit_end_stops: finished
            .iter()
            .filter(|t| t.summary.end_stop_steps > 0)
            .count(),
        stopped,
        stable,
        rms_by_second_n,
        baseline_rms_by_second_n: base_ok.map_or_else(Vec::new, |b| b.rms_by_second_n.clone()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A short study: 20-s trials, metrics over 5 s, change at 10 s.
    fn short() -> (Config, RobustnessPlan) {
        let mut config = Config::paper();
        config.trial.duration_s = 20.0;
        config.trial.metrics_window_s = 5.0;
        let plan = RobustnessPlan {
            trials: 3,
            mass_factors: vec![1.0, 4.0],
            stiffness_factors: vec![1.0],
            damping_factors: vec![0.5],
            change_at_s: 10.0,
            change_factors: vec![2.0],
            ..RobustnessPlan::default()
        };
        (config, plan)
    }

    #[test]
    fn plans_are_checked() {
        let (config, plan) = short();
        plan.check(&config).unwrap();
        for (bad, field) in [
            (
                RobustnessPlan {
                    trials: 0,
                    ..plan.clone()
                },
                "trials",
            ),
            (
                RobustnessPlan {
                    mass_factors: vec![1.0, 0.0],
                    ..plan.clone()
                },
                "mass_factors",
            ),
            (
                RobustnessPlan {
                    change_factors: vec![f64::NAN],
                    ..plan.clone()
                },
                "change_factors",
            ),
            (
                RobustnessPlan {
                    change_at_s: 16.0,
                    ..plan.clone()
                },
                "change_at_s",
            ),
            (
                RobustnessPlan {
                    change_at_s: 4.0,
                    ..plan.clone()
                },
                "change_at_s",
            ),
        ] {
            match bad.check(&config) {
                Err(RobustnessError::Plan { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
            assert!(run_robustness(&config, &bad, None, &|| {}).is_err());
        }
    }

    #[test]
    fn trials_in_lanes_equal_trials_one_by_one() {
        let (config, plan) = short();
        let lanes = run_robustness(&config, &plan, None, &|| {}).unwrap();
        let one_by_one = run_robustness(&config, &plan, Some(&in_process), &|| {}).unwrap();
        assert_eq!(lanes, one_by_one);
    }

    #[test]
    fn a_short_study_matches_its_single_trials() {
        let (config, plan) = short();
        let done = std::sync::atomic::AtomicU64::new(0);
        let report = run_robustness(&config, &plan, None, &|| {
            done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .unwrap();
        assert_eq!(done.into_inner(), plan.grid_trials() + plan.change_trials());
        assert_eq!(report.grid.len(), 2);
        assert_eq!(report.changes.len(), 4, "control + 3 parameters x 1 factor");

        // A grid cell holds what run_trial gives for its object and seeds.
        let cell = &report.grid[1];
        assert_eq!((cell.mass_factor, cell.damping_factor), (4.0, 0.5));
        let mut c = config.clone();
        c.plant.object.mass_kg *= 4.0;
        c.plant.object.damping_n_s_per_m *= 0.5;
        let base = run_trial(&baseline(&c), |_| {}).unwrap();
        assert_eq!(
            cell.baseline_rms_interaction_n,
            Some(base.metrics.rms_interaction_n)
        );
        let mut learning = learning_throughout(&c);
        learning.trial.seed = 2;
        let third = run_trial(&learning, |_| {}).unwrap();
        assert_eq!(cell.rms_by_seed[2], Some(third.metrics.rms_interaction_n));
        assert_eq!(cell.trials, 3);
        assert_eq!(cell.stopped, 0);

        // A change's last window is the trial's own metrics window, and the
        // control's windows agree with an unchanged learning trial.
        let stiffer = &report.changes[2];
        assert_eq!(stiffer.parameter, Some(ObjectParameter::Stiffness));
        assert_eq!(stiffer.object_after.stiffness_n_per_m, 6004.0);
        assert_eq!(stiffer.readapted.window_s, [15.0, 20.0]);
        assert_eq!(stiffer.transient.window_s, [10.0, 15.0]);
        let mut c = learning_throughout(&config);
        c.trial.object_change =
            Some(ObjectParameter::Stiffness.change(&config.plant.object, 10.0, 2.0));
        let runs: Vec<f64> = (0..3)
            .map(|seed| {
                c.trial.seed = seed;
                run_trial(&c, |_| {}).unwrap().metrics.rms_interaction_n
            })
            .collect();
        assert_eq!(
            stiffer.readapted.rms_n,
            Distribution::of(&runs),
            "re-adapted window = the trial's metrics window"
        );
        // Before the change, a change and the control see the same trials.
        let control = &report.changes[0];
        assert_eq!(control.parameter, None);
        assert_eq!(control.before, stiffer.before);
        assert_ne!(control.transient.rms_n, stiffer.transient.rms_n);
        assert_eq!(control.rms_by_second_n.len(), 20);
        assert_eq!(control.rms_by_second_n[..10], stiffer.rms_by_second_n[..10]);
    }
}
