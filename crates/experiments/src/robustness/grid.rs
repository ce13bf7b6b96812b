//! The grid study: objects of other characteristics.

use super::plan::{ObjectParameter, RobustnessError, RobustnessPlan};
use super::study::{Case, CaseResults, Measure, Study};
use crate::experiments::{safety_of, Distribution};
use crate::trial::{TickRecord, TrialSummary};
use hmc_plant::ObjectParams;
use hmc_safety::Margins;
use serde::{Deserialize, Serialize};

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
    /// Finished trials the safety layer tripped, the baseline's included.
    pub tripped: usize,
    /// The largest value each limit saw, per agent, over the finished trials
    /// and the baseline, beside the limit; `None` if none finished.
    pub margins: Option<Margins>,
}

/// A grid trial is judged by its summary alone.
#[derive(Clone)]
struct Summary;

impl Measure for Summary {
    type Trial = TrialSummary;
    fn record(&mut self, _: &TickRecord) {}
    fn finish(&self, summary: TrialSummary) -> TrialSummary {
        summary
    }
}

/// The grid's cells, mass slowest, damping fastest.
pub(super) fn run(study: &Study) -> Result<Vec<GridCell>, RobustnessError> {
    let factors = study.plan.grid_factors();
    let nominal = &study.config.plant.object;
    let cases = factors
        .iter()
        .map(|&[m, k, d]| {
            let object = [m, k, d]
                .into_iter()
                .zip(ObjectParameter::ALL)
                .fold(nominal.clone(), |o, (f, p)| p.scaled(&o, f));
            Case::new(study.config, object, None, || {
                format!("grid cell mass x{m}, stiffness x{k}, damping x{d}")
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let results = study.run_cases(&cases, |_| Summary);
    Ok(factors
        .iter()
        .zip(&cases)
        .zip(&results)
        .map(|((&factors, case), results)| {
            cell(factors, &case.baseline.plant.object, results, study.plan)
        })
        .collect())
}

/// The cell of `factors` from its results.
fn cell(
    [mass_factor, stiffness_factor, damping_factor]: [f64; 3],
    object: &ObjectParams,
    results: &CaseResults<TrialSummary>,
    plan: &RobustnessPlan,
) -> GridCell {
    let (base, trials) = (&results.baseline, &results.learning);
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
    let (tripped, margins) = safety_of(finished.iter().copied().chain(base.as_ref().ok()));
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
        tripped,
        margins,
    }
}
