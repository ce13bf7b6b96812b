//! The paper's figures (and those of the results it omitted), composed from
//! experiment results with the drawing blocks of [`crate::output::figures`].

use crate::output::figures::{self, Panel, Phase, Series};
use crate::output::rows::TraceRow;
use hmc_experiments::robustness::RobustnessReport;
use hmc_experiments::{StudySummary, TickRecord, TrialOutcome};
use std::path::{Path, PathBuf};

fn phases(starts: &[f64], labels: &[&str]) -> Vec<Phase> {
    starts
        .iter()
        .zip(labels)
        .map(|(&s, &l)| Phase::new(s, l))
        .collect()
}

/// Fig. 4: histogram of the RMS interaction force after learning, the baseline dashed.
pub fn fig4(out: &Path, outcomes: &[TrialOutcome], baseline_n: f64) -> anyhow::Result<PathBuf> {
    let values: Vec<f64> = outcomes
        .iter()
        .filter_map(|o| o.result.as_ref().ok())
        .map(|s| s.metrics.rms_interaction_n)
        .collect();
    let path = out.join("fig4.png");
    figures::histogram(
        &path,
        &format!(
            "RMS interaction force after learning ({} trials)",
            outcomes.len()
        ),
        "RMS interaction force, last 10 s (N)",
        &values,
        40,
        Some(baseline_n),
    )?;
    Ok(path)
}

/// The hidden-size sweep: mean RMS interaction force with its p10-p90 band.
pub fn sweep(out: &Path, summaries: &[StudySummary]) -> anyhow::Result<PathBuf> {
    let points: Vec<(f64, f64, f64, f64)> = summaries
        .iter()
        .filter_map(|s| {
            s.rms_interaction_n
                .map(|d| (s.hidden_units as f64, d.p10, d.mean, d.p90))
        })
        .collect();
    let baseline = summaries.first().map(|s| s.baseline_rms_interaction_n);
    let path = out.join("sweep.png");
    figures::band_chart(
        &path,
        "RMS interaction force after learning against hidden-layer size",
        "hidden units per net",
        "RMS interaction force (N)",
        "mean",
        &points,
        baseline.map(|b| (b, "baseline (RLNNs off)")),
    )?;
    Ok(path)
}

/// Figs. 5 and 6 of the typical trial.
pub fn typical(out: &Path, records: &[TickRecord], starts: &[f64]) -> anyhow::Result<Vec<PathBuf>> {
    let trace: Vec<TraceRow> = records.iter().map(TraceRow::from).collect();
    figures::trace_figures(
        &trace,
        &phases(
            starts,
            &["before learning", "during learning", "after learning"],
        ),
        out,
    )
}

/// Figs. 7 (the start-stop test path) and 8 (forces and corrections) of the
/// generalization test.
pub fn generalization(
    out: &Path,
    records: &[TickRecord],
    starts: &[f64],
) -> anyhow::Result<Vec<PathBuf>> {
    let first_30_s: Vec<(f64, f64)> = records
        .iter()
        .take_while(|r| r.observation.time_s < 30.0)
        .map(|r| (r.observation.time_s, r.observation.desired_position_m * 1e3))
        .collect();
    let fig7 = out.join("fig7.png");
    figures::time_series_panels(
        &fig7,
        "Test trajectory for the trajectory-following test",
        &[Panel {
            caption: "desired object position",
            y_label: "x_M^d (mm)",
            series: vec![Series {
                label: "x_M^d",
                points: &first_30_s,
            }],
        }],
        &[],
    )?;
    let trace: Vec<TraceRow> = records.iter().map(TraceRow::from).collect();
    let fig8 = out.join("fig8.png");
    figures::forces_and_corrections(
        &fig8,
        "Typical performance on the trajectory-following test",
        &trace,
        &phases(
            starts,
            &[
                "before learning",
                "after pre-training on eq. (8), frozen",
                "additional learning",
            ],
        ),
    )?;
    Ok(vec![fig7, fig8])
}

fn factor_label(f: f64) -> String {
    format!("×{f}")
}

/// The robustness study: the ratio of the RMS force after learning to the
/// baseline over mass and stiffness (nominal damping), and the course of the
/// RMS force around each sudden change.
pub fn robustness(out: &Path, report: &RobustnessReport) -> anyhow::Result<Vec<PathBuf>> {
    Ok(vec![
        robustness_grid(out, report)?,
        robustness_changes(out, report)?,
    ])
}

/// The grid's ratio after learning / baseline over mass and stiffness, at the
/// damping factor nearest the nominal one.
fn robustness_grid(out: &Path, report: &RobustnessReport) -> anyhow::Result<PathBuf> {
    let plan = &report.plan;
    let damping = plan
        .damping_factors
        .iter()
        .copied()
        .min_by(|a, b| (a - 1.0).abs().total_cmp(&(b - 1.0).abs()))
        .unwrap_or(1.0);
    let values: Vec<Vec<f64>> = plan
        .stiffness_factors
        .iter()
        .map(|&k| {
            plan.mass_factors
                .iter()
                .map(|&m| {
                    report
                        .grid
                        .iter()
                        .find(|c| {
                            c.mass_factor == m
                                && c.stiffness_factor == k
                                && c.damping_factor == damping
                        })
                        .and_then(|c| c.mean_ratio)
                        .map_or(f64::NAN, |r| 100.0 * r)
                })
                .collect()
        })
        .collect();
    let grid = out.join("robustness-grid.png");
    let labels = |factors: &[f64]| factors.iter().map(|&f| factor_label(f)).collect::<Vec<_>>();
    figures::heatmap(
        &grid,
        &format!(
            "RMS force after learning / baseline (damping {})",
            factor_label(damping)
        ),
        &figures::Grid {
            x_label: "object mass (× Table II)",
            y_label: "contact stiffness (× Table II)",
            x_ticks: &labels(&plan.mass_factors),
            y_ticks: &labels(&plan.stiffness_factors),
            values: &values,
            unit: "%",
        },
    )?;
    Ok(grid)
}

/// The mean RMS force of each sudden change, second by second.
fn robustness_changes(out: &Path, report: &RobustnessReport) -> anyhow::Result<PathBuf> {
    let plan = &report.plan;
    let courses: Vec<(String, Vec<(f64, f64)>)> = report
        .changes
        .iter()
        .map(|c| {
            let label = match c.parameter {
                Some(p) => format!("{} {}", p.name(), factor_label(c.factor)),
                None => "no change".to_string(),
            };
            let points = c
                .rms_by_second_n
                .iter()
                .enumerate()
                .map(|(s, &v)| (s as f64 + 0.5, v))
                .collect();
            (label, points)
        })
        .collect();
    let changes = out.join("robustness-changes.png");
    figures::time_series_panels(
        &changes,
        &format!(
            "RMS interaction force around a sudden change of the object at {} s",
            plan.change_at_s
        ),
        &[Panel {
            caption: "mean over the trials, each second",
            y_label: "RMS force (N)",
            series: courses
                .iter()
                .map(|(l, p)| Series {
                    label: l,
                    points: p,
                })
                .collect(),
        }],
        &[
            Phase::new(0.0, "learning"),
            Phase::new(plan.change_at_s, "after the change"),
        ],
    )?;
    Ok(changes)
}
