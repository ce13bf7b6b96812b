//! Flat rows for CSV files (one column per figure; no nesting).

use hmc_experiments::{Distribution, StudySummary, TrialOutcome};
pub use hmc_recording::TraceRow;
use hmc_safety::Margins;
use serde::{Deserialize, Serialize};

/// One trial of a study, as a `trials.csv` row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRow {
    /// Seed of the trial.
    pub seed: u64,
    /// Empty when the trial finished; the plant's error otherwise.
    pub error: String,
    /// RMS of F1 over the window (N).
    pub rms_f1_n: Option<f64>,
    /// RMS of F2 over the window (N).
    pub rms_f2_n: Option<f64>,
    /// Mean of the two RMS forces (N).
    pub rms_interaction_n: Option<f64>,
    /// Peak |F1| (N).
    pub peak_f1_n: Option<f64>,
    /// Peak |F2| (N).
    pub peak_f2_n: Option<f64>,
    /// Peak-to-peak F1 (N).
    pub peak_to_peak_f1_n: Option<f64>,
    /// Peak-to-peak F2 (N).
    pub peak_to_peak_f2_n: Option<f64>,
    /// RMS internal force (N).
    pub rms_internal_n: Option<f64>,
    /// Peak internal force (N).
    pub peak_internal_n: Option<f64>,
    /// Largest object position error (mm).
    pub max_position_error_mm: Option<f64>,
    /// Start of the metrics window (s).
    pub window_start_s: Option<f64>,
    /// End of the metrics window (s).
    pub window_end_s: Option<f64>,
    /// Control ticks in the window.
    pub samples: Option<u64>,
    /// Corrections cut to the envelope.
    pub envelope_hits: Option<u64>,
    /// Integration steps against an end stop.
    pub end_stop_steps: Option<u64>,
    /// The trial's safety record (its safety.json, on one line).
    pub safety: Option<String>,
}

impl From<&TrialOutcome> for TrialRow {
    fn from(outcome: &TrialOutcome) -> Self {
        let ok = outcome.result.as_ref().ok();
        let m = ok.map(|s| s.metrics);
        Self {
            seed: outcome.seed,
            error: outcome.result.as_ref().err().cloned().unwrap_or_default(),
            rms_f1_n: m.map(|m| m.rms_f1_n),
            rms_f2_n: m.map(|m| m.rms_f2_n),
            rms_interaction_n: m.map(|m| m.rms_interaction_n),
            peak_f1_n: m.map(|m| m.peak_f1_n),
            peak_f2_n: m.map(|m| m.peak_f2_n),
            peak_to_peak_f1_n: m.map(|m| m.peak_to_peak_f1_n),
            peak_to_peak_f2_n: m.map(|m| m.peak_to_peak_f2_n),
            rms_internal_n: m.map(|m| m.rms_internal_n),
            peak_internal_n: m.map(|m| m.peak_internal_n),
            max_position_error_mm: m.map(|m| m.max_position_error_mm),
            window_start_s: m.map(|m| m.window_s[0]),
            window_end_s: m.map(|m| m.window_s[1]),
            samples: m.map(|m| m.samples),
            envelope_hits: ok.map(|s| s.envelope_hits),
            end_stop_steps: ok.map(|s| s.end_stop_steps),
            safety: ok.and_then(|s| serde_json::to_string(&s.safety).ok()),
        }
    }
}

impl TrialRow {
    /// The outcome this row was written from; `None` if a figure is missing.
    pub fn outcome(&self) -> Option<TrialOutcome> {
        if !self.error.is_empty() {
            return Some(TrialOutcome {
                seed: self.seed,
                result: Err(self.error.clone()),
            });
        }
        let metrics = hmc_experiments::WindowMetrics {
            rms_f1_n: self.rms_f1_n?,
            rms_f2_n: self.rms_f2_n?,
            rms_interaction_n: self.rms_interaction_n?,
            peak_f1_n: self.peak_f1_n?,
            peak_f2_n: self.peak_f2_n?,
            peak_to_peak_f1_n: self.peak_to_peak_f1_n?,
            peak_to_peak_f2_n: self.peak_to_peak_f2_n?,
            rms_internal_n: self.rms_internal_n?,
            peak_internal_n: self.peak_internal_n?,
            max_position_error_mm: self.max_position_error_mm?,
            window_s: [self.window_start_s?, self.window_end_s?],
            samples: self.samples?,
        };
        Some(TrialOutcome {
            seed: self.seed,
            result: Ok(hmc_experiments::TrialSummary {
                seed: self.seed,
                metrics,
                envelope_hits: self.envelope_hits?,
                end_stop_steps: self.end_stop_steps?,
                safety: serde_json::from_str(self.safety.as_deref()?).ok()?,
            }),
        })
    }
}

/// One hidden size of the sweep, as a `sweep.csv` row.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// Hidden units per net.
    pub hidden_units: usize,
    /// Trials run.
    pub trials: usize,
    /// Mean RMS interaction force (N).
    pub mean_n: Option<f64>,
    /// Median (N).
    pub median_n: Option<f64>,
    /// 10th percentile (N).
    pub p10_n: Option<f64>,
    /// 90th percentile (N).
    pub p90_n: Option<f64>,
    /// Smallest (N).
    pub min_n: Option<f64>,
    /// Largest (N).
    pub max_n: Option<f64>,
    /// Baseline RMS interaction force (N).
    pub baseline_n: f64,
    /// Trials worse than the baseline.
    pub worse_than_baseline: usize,
    /// Trials that hit the envelope.
    pub hit_envelope: usize,
    /// Trials that hit an end stop.
    pub hit_end_stops: usize,
    /// Trials the plant stopped.
    pub failed: usize,
    /// Trials the safety layer tripped, the baseline's included.
    pub tripped: usize,
    /// Largest |F_i| either agent saw (N).
    pub max_force_seen_n: Option<f64>,
    /// Largest correction step either agent made (mm).
    pub max_dx_step_seen_mm: Option<f64>,
    /// Longest run of bit-identical force samples (ticks).
    pub stale_ticks_seen: Option<u64>,
    /// Longest streak of missed deadlines (ticks).
    pub missed_deadlines_seen: Option<u64>,
}

/// Each margin's largest value over both agents: force (N), correction step
/// (mm), stale run (ticks), missed-deadline streak (ticks); empty without
/// margins. What every row with margins flattens them to.
pub fn margin_columns(m: Option<&Margins>) -> (Option<f64>, Option<f64>, Option<u64>, Option<u64>) {
    match m {
        None => (None, None, None, None),
        Some(m) => {
            let [f1, f2] = m.max_force_n.seen;
            let [d1, d2] = m.max_dx_step_mm.seen;
            (
                Some(f1.max(f2)),
                Some(d1.max(d2)),
                m.stale_ticks.seen.into_iter().max(),
                m.max_missed_deadlines.seen.into_iter().max(),
            )
        }
    }
}

/// The six columns of a distribution (mean, median, p10, p90, min, max), empty
/// where there is none: what every row with a distribution flattens it to.
pub fn distribution_columns(d: Option<Distribution>) -> [Option<f64>; 6] {
    d.map_or([None; 6], |d| {
        [d.mean, d.median, d.p10, d.p90, d.min, d.max].map(Some)
    })
}

impl From<&StudySummary> for SweepRow {
    fn from(s: &StudySummary) -> Self {
        let [mean_n, median_n, p10_n, p90_n, min_n, max_n] =
            distribution_columns(s.rms_interaction_n);
        let (max_force_seen_n, max_dx_step_seen_mm, stale_ticks_seen, missed_deadlines_seen) =
            margin_columns(Some(&s.margins));
        Self {
            hidden_units: s.hidden_units,
            trials: s.trials,
            mean_n,
            median_n,
            p10_n,
            p90_n,
            min_n,
            max_n,
            baseline_n: s.baseline_rms_interaction_n,
            worse_than_baseline: s.worse_than_baseline,
            hit_envelope: s.hit_envelope,
            hit_end_stops: s.hit_end_stops,
            failed: s.failed,
            tripped: s.tripped,
            max_force_seen_n,
            max_dx_step_seen_mm,
            stale_ticks_seen,
            missed_deadlines_seen,
        }
    }
}
