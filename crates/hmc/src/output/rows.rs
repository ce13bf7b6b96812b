//! Flat rows for CSV files (one column per figure; no nesting).

use hmc_experiments::robustness::{ChangeResult, GridCell};
use hmc_experiments::{Distribution, StudySummary, TrialOutcome};
pub use hmc_recording::TraceRow;
use hmc_safety::Margins;
use serde::{Deserialize, Serialize};

/// [`TrialRow`] with the window's figures of these names (those of
/// [`WindowMetrics`](hmc_experiments::WindowMetrics), in its order), each
/// written once: the row's column, its value, and the figure read back.
macro_rules! trial_row {
    ($($figure:ident),+ $(,)?) => {
        /// One trial of a study, as a `trials.csv` row.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        pub struct TrialRow {
            /// Seed of the trial.
            pub seed: u64,
            /// Empty when the trial finished; the plant's error otherwise.
            pub error: String,
            $(
                /// The window's figure of this name.
                pub $figure: Option<f64>,
            )+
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
                    $($figure: m.map(|m| m.$figure),)+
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
                    $($figure: self.$figure?,)+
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
    };
}

trial_row!(
    rms_f1_n,
    rms_f2_n,
    rms_interaction_n,
    peak_f1_n,
    peak_f2_n,
    peak_to_peak_f1_n,
    peak_to_peak_f2_n,
    rms_internal_n,
    peak_internal_n,
    max_position_error_mm,
);

// A row is a tuple of column groups: the csv crate writes their columns one
// after another, headers included, so that a group shared by several files is
// written once.

/// A group of columns: its struct, and `of`, which reads every column from
/// its source (each column's name, type and value in one place).
macro_rules! columns {
    ($(#[$doc:meta])* $name:ident of $c:ident: $from:ty {
        $($(#[$field_doc:meta])* $field:ident: $ty:ty = $value:expr),+ $(,)?
    }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Serialize)]
        struct $name {
            $($(#[$field_doc])* $field: $ty),+
        }

        impl $name {
            fn of($c: $from) -> Self {
                Self { $($field: $value),+ }
            }
        }
    };
}

/// One hidden size of the sweep, as a `sweep.csv` row.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow(SweepSize, DistributionColumns, SweepCounts, MarginColumns);

impl From<&StudySummary> for SweepRow {
    fn from(s: &StudySummary) -> Self {
        Self(
            SweepSize::of(s),
            DistributionColumns::of(s.rms_interaction_n),
            SweepCounts::of(s),
            MarginColumns::of(Some(&s.margins)),
        )
    }
}

columns! {
    /// The size of one sweep row.
    SweepSize of s: &StudySummary {
        /// Hidden units per net.
        hidden_units: usize = s.hidden_units,
        /// Trials run.
        trials: usize = s.trials,
    }
}

columns! {
    /// The counts of one sweep row.
    SweepCounts of s: &StudySummary {
        /// Baseline RMS interaction force (N).
        baseline_n: f64 = s.baseline_rms_interaction_n,
        /// Trials worse than the baseline.
        worse_than_baseline: usize = s.worse_than_baseline,
        /// Trials that hit the envelope.
        hit_envelope: usize = s.hit_envelope,
        /// Trials that hit an end stop.
        hit_end_stops: usize = s.hit_end_stops,
        /// Trials the plant stopped.
        failed: usize = s.failed,
        /// Trials the safety layer tripped, the baseline's included.
        tripped: usize = s.tripped,
    }
}

columns! {
    /// A distribution of RMS interaction forces (N), empty where there is none.
    DistributionColumns of d: Option<Distribution> {
        mean_n: Option<f64> = d.map(|d| d.mean),
        median_n: Option<f64> = d.map(|d| d.median),
        p10_n: Option<f64> = d.map(|d| d.p10),
        p90_n: Option<f64> = d.map(|d| d.p90),
        min_n: Option<f64> = d.map(|d| d.min),
        max_n: Option<f64> = d.map(|d| d.max),
    }
}

columns! {
    /// Each safety margin's largest value over both agents, empty without margins.
    MarginColumns of m: Option<&Margins> {
        /// Largest |F_i| either agent saw (N).
        max_force_seen_n: Option<f64> = m.map(|m| m.max_force_n.seen[0].max(m.max_force_n.seen[1])),
        /// Largest correction step either agent made (mm).
        max_dx_step_seen_mm: Option<f64> =
            m.map(|m| m.max_dx_step_mm.seen[0].max(m.max_dx_step_mm.seen[1])),
        /// Longest run of bit-identical force samples (ticks).
        stale_ticks_seen: Option<u64> = m.and_then(|m| m.stale_ticks.seen.into_iter().max()),
        /// Longest streak of missed deadlines (ticks).
        missed_deadlines_seen: Option<u64> =
            m.and_then(|m| m.max_missed_deadlines.seen.into_iter().max()),
    }
}

/// How the trials of a robustness row ended, what the safety layer saw, and
/// why the baseline stopped (empty if it finished): the last columns of
/// `grid.csv` and `changes.csv`, read from a grid cell or a change (the same
/// fields in both).
#[derive(Debug, Clone, Serialize)]
struct EndColumns(EndCounts, MarginColumns, BaselineError);

#[derive(Debug, Clone, Serialize)]
struct EndCounts {
    hit_envelope: usize,
    hit_end_stops: usize,
    stopped: usize,
    stable: bool,
    tripped: usize,
}

#[derive(Debug, Clone, Serialize)]
struct BaselineError {
    baseline_error: String,
}

macro_rules! end_columns {
    ($c:expr) => {{
        let c = $c;
        let counts = EndCounts {
            hit_envelope: c.hit_envelope,
            hit_end_stops: c.hit_end_stops,
            stopped: c.stopped,
            stable: c.stable,
            tripped: c.tripped,
        };
        let error = BaselineError {
            baseline_error: c.baseline_error.clone().unwrap_or_default(),
        };
        EndColumns(counts, MarginColumns::of(c.margins.as_ref()), error)
    }};
}

/// One object of the grid, as a `grid.csv` row.
#[derive(Debug, Clone, Serialize)]
pub struct GridRow(GridObject, DistributionColumns, GridRatios, EndColumns);

impl From<&GridCell> for GridRow {
    fn from(c: &GridCell) -> Self {
        Self(
            GridObject::of(c),
            DistributionColumns::of(c.rms_interaction_n),
            GridRatios::of(c),
            end_columns!(c),
        )
    }
}

columns! {
    /// The object of a grid row and its baseline.
    GridObject of c: &GridCell {
        mass_factor: f64 = c.mass_factor,
        stiffness_factor: f64 = c.stiffness_factor,
        damping_factor: f64 = c.damping_factor,
        mass_kg: f64 = c.object.mass_kg,
        stiffness_n_per_m: f64 = c.object.stiffness_n_per_m,
        damping_n_s_per_m: f64 = c.object.damping_n_s_per_m,
        trials: usize = c.trials,
        baseline_n: Option<f64> = c.baseline_rms_interaction_n,
    }
}

columns! {
    /// A grid row's figures against its baseline.
    GridRatios of c: &GridCell {
        mean_ratio: Option<f64> = c.mean_ratio,
        median_ratio: Option<f64> = c.median_ratio,
        p90_ratio: Option<f64> = c.p90_ratio,
        worse_than_baseline: usize = c.worse_than_baseline,
    }
}

/// One sudden change, as a `changes.csv` row.
#[derive(Debug, Clone, Serialize)]
pub struct ChangeRow(ChangeColumns, EndColumns);

impl From<&ChangeResult> for ChangeRow {
    fn from(c: &ChangeResult) -> Self {
        Self(ChangeColumns::of(c), end_columns!(c))
    }
}

columns! {
    /// The figures of one sudden change, in its three windows.
    ChangeColumns of c: &ChangeResult {
        parameter: String = c.parameter.map_or("none", |p| p.name()).to_string(),
        factor: f64 = c.factor,
        at_s: f64 = c.at_s,
        mass_kg_after: f64 = c.object_after.mass_kg,
        stiffness_n_per_m_after: f64 = c.object_after.stiffness_n_per_m,
        damping_n_s_per_m_after: f64 = c.object_after.damping_n_s_per_m,
        trials: usize = c.trials,
        before_baseline_n: Option<f64> = c.before.baseline_rms_n,
        before_mean_n: Option<f64> = c.before.rms_n.map(|d| d.mean),
        before_median_n: Option<f64> = c.before.rms_n.map(|d| d.median),
        before_p90_n: Option<f64> = c.before.rms_n.map(|d| d.p90),
        before_mean_ratio: Option<f64> = c.before.mean_ratio,
        transient_baseline_n: Option<f64> = c.transient.baseline_rms_n,
        transient_mean_n: Option<f64> = c.transient.rms_n.map(|d| d.mean),
        transient_median_n: Option<f64> = c.transient.rms_n.map(|d| d.median),
        transient_p90_n: Option<f64> = c.transient.rms_n.map(|d| d.p90),
        transient_mean_ratio: Option<f64> = c.transient.mean_ratio,
        transient_baseline_peak_n: Option<f64> = c.transient.baseline_peak_n,
        transient_mean_peak_n: Option<f64> = c.transient.peak_n.map(|d| d.mean),
        transient_max_peak_n: Option<f64> = c.transient.peak_n.map(|d| d.max),
        readapted_baseline_n: Option<f64> = c.readapted.baseline_rms_n,
        readapted_mean_n: Option<f64> = c.readapted.rms_n.map(|d| d.mean),
        readapted_median_n: Option<f64> = c.readapted.rms_n.map(|d| d.median),
        readapted_p90_n: Option<f64> = c.readapted.rms_n.map(|d| d.p90),
        readapted_mean_ratio: Option<f64> = c.readapted.mean_ratio,
        readapted_worse_than_baseline: usize = c.readapted.worse_than_baseline,
    }
}
