//! `hmc report`'s work: the paper's experiments run in process, their figures,
//! and the page with every number of the paper beside ours
//! ([`crate::output::report_page`]).

use crate::output::paper_figures;
use crate::output::report_page::{write_page, Page, SafetySection, TypicalMedians};
use crate::output::terminal::progress_bar;
use hmc_config::Config;
use hmc_experiments::experiments::{baseline, learning_throughout, run_trials, safety_of};
use hmc_experiments::paper::{self, GeneralizationPlan};
use hmc_experiments::robustness::{run_robustness, RobustnessPlan};
use hmc_experiments::{run_trial, Distribution, StudySummary, TrialSummary};
use hmc_safety::Margins;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How many trials each experiment of the report runs.
#[derive(Debug, Clone, Copy)]
pub struct ReportPlan {
    /// Trials of the Monte Carlo study (Fig. 4).
    pub trials: u64,
    /// Trials per hidden size of the sweep.
    pub sweep_trials: u64,
    /// Typical trials whose medians are reported (seeds 0..N-1).
    pub typical_trials: u64,
    /// Trials per object and per change of the robustness study.
    pub robustness_trials: u64,
}

/// What [`write`] wrote.
#[derive(Debug, Clone)]
pub struct Written {
    /// The page (report.md).
    pub path: PathBuf,
    /// How long the report took (s).
    pub wall_s: f64,
    /// Trials of all the experiments that tripped the safety layer.
    pub tripped: usize,
}

fn median(values: impl Iterator<Item = f64>) -> f64 {
    Distribution::of(&values.collect::<Vec<_>>()).map_or(f64::NAN, |d| d.median)
}

/// Runs every experiment of the report with `config` and writes report.md,
/// report.json and the figures to `out`.
pub fn write(config: &Config, plan: &ReportPlan, out: &Path) -> anyhow::Result<Written> {
    let started = Instant::now();
    let mut md = String::new();

    let baseline_summary = run_trial(&baseline(config), |_| {})?;
    let base = baseline_summary.metrics;
    let study = fig4(config, plan.trials, &baseline_summary, out)?;
    let sweep = sweep(config, plan.sweep_trials, &baseline_summary, out)?;
    let best_hidden = sweep
        .iter()
        .filter_map(|s| s.rms_interaction_n.map(|d| (s.hidden_units, d.mean)))
        .min_by(|a, b| a.1.total_cmp(&b.1));
    let mean_of = |h: usize| {
        sweep
            .iter()
            .find(|s| s.hidden_units == h)
            .and_then(|s| s.rms_interaction_n)
            .map_or(f64::NAN, |d| d.mean)
    };
    let (typical0, typical_medians, typical_safety) = typical(config, plan.typical_trials, out)?;

    // Generalization.
    let phases = GeneralizationPlan::default();
    let (generalization, records, _) = paper::generalization(config, &phases)?;
    paper_figures::generalization(
        out,
        &records,
        &[0.0, phases.frozen_from_s, phases.learning_from_s],
    )?;

    // Robustness.
    let robustness_plan = RobustnessPlan {
        trials: plan.robustness_trials,
        ..RobustnessPlan::default()
    };
    let bar = progress_bar(
        robustness_plan.grid_trials() + robustness_plan.change_trials(),
        "robustness",
    );
    let robustness = run_robustness(config, &robustness_plan, None, &|| bar.inc(1))?;
    bar.finish_and_clear();
    paper_figures::robustness(out, &robustness)?;

    let safety = SafetySection::new(
        config,
        &study,
        &sweep,
        plan.typical_trials,
        typical_safety,
        &generalization,
        &robustness,
    );
    if safety.tripped > 0 {
        tracing::warn!(
            tripped = safety.tripped,
            "trials of the paper's experiments tripped the safety layer: its limits change \
             a paper figure (docs/safety.md)"
        );
    }

    let wall = started.elapsed().as_secs_f64();
    write_page(
        &mut md,
        &Page {
            config,
            baseline: &base,
            study: &study,
            monte_carlo: study.rms_interaction_n,
            best_hidden,
            sweep_mean_2_hidden_n: mean_of(2),
            sweep_mean_10_hidden_n: mean_of(10),
            typical: typical_medians,
            typical_trials: plan.typical_trials,
            generalization: &generalization,
            robustness: &robustness,
            safety: &safety,
            wall,
        },
    )?;
    let path = out.join("report.md");
    crate::output::files::write_atomically(&path, |w| Ok(w.write_all(md.as_bytes())?))?;
    crate::output::files::write_json(
        &out.join("report.json"),
        &serde_json::json!({
            "monte_carlo": study, "sweep": sweep, "typical_seed_0": typical0,
            "generalization": generalization, "robustness": robustness, "safety": safety,
            "wall_s": wall,
        }),
    )?;
    Ok(Written {
        path,
        wall_s: wall,
        tripped: safety.tripped,
    })
}

/// The Monte Carlo study of Fig. 4 (its figure written to `out`).
fn fig4(
    config: &Config,
    trials: u64,
    baseline: &TrialSummary,
    out: &Path,
) -> anyhow::Result<StudySummary> {
    let bar = progress_bar(trials, "Fig. 4 monte carlo");
    let outcomes = run_trials(&learning_throughout(config), 0..trials, &|_| bar.inc(1));
    bar.finish_and_clear();
    let study = StudySummary::new(config.agent.hidden_units, &outcomes, baseline);
    paper_figures::fig4(out, &outcomes, study.baseline_rms_interaction_n)?;
    Ok(study)
}

/// The hidden-size sweep, 2 to 24 units (its figure written to `out`).
fn sweep(
    config: &Config,
    trials: u64,
    baseline: &TrialSummary,
    out: &Path,
) -> anyhow::Result<Vec<StudySummary>> {
    let sizes: Vec<usize> = (1..=12).map(|i| 2 * i).collect();
    let bar = progress_bar(trials * sizes.len() as u64, "hidden-size sweep");
    let mut sweep = Vec::new();
    for &hidden in &sizes {
        let mut sized = config.clone();
        sized.agent.hidden_units = hidden;
        let outcomes = run_trials(&learning_throughout(&sized), 0..trials, &|_| bar.inc(1));
        sweep.push(StudySummary::new(hidden, &outcomes, baseline));
    }
    bar.finish_and_clear();
    paper_figures::sweep(out, &sweep)?;
    Ok(sweep)
}

/// The typical trial: seed 0's report and figures, and the medians over
/// `trials` seeds.
fn typical(
    config: &Config,
    trials: u64,
    out: &Path,
) -> anyhow::Result<(paper::TypicalReport, TypicalMedians, (usize, Margins))> {
    let (typical0, records) = paper::typical(config)?;
    let starts: Vec<f64> = config.trial.phases.iter().map(|p| p.start_s).collect();
    paper_figures::typical(out, &records, &starts)?;
    let seeds: Vec<u64> = (0..trials).collect();
    let typicals: Vec<_> = paper::typicals(config, &seeds)
        .into_iter()
        .collect::<Result<_, _>>()?;
    let first = |r: &paper::TypicalReport| r.phases[0].metrics;
    let after = |r: &paper::TypicalReport| r.phases.last().expect("phases").metrics;
    let of = |figure: &dyn Fn(&paper::TypicalReport) -> f64| median(typicals.iter().map(figure));
    let medians = TypicalMedians {
        peak_force_before_n: of(&|r| r.phases[0].peak_force_n()),
        peak_force_after_n: of(&|r| r.phases.last().expect("phases").peak_force_n()),
        peak_to_peak_after_n: of(&|r| after(r).peak_to_peak_f1_n.max(after(r).peak_to_peak_f2_n)),
        peak_internal_before_n: of(&|r| first(r).peak_internal_n),
        peak_internal_after_n: of(&|r| after(r).peak_internal_n),
        max_position_error_before_mm: of(&|r| first(r).max_position_error_mm),
        max_position_error_after_mm: of(&|r| after(r).max_position_error_mm),
    };
    // Seed 0 is one of the typicals (unless there are none).
    let (tripped, margins) = match typicals.is_empty() {
        true => safety_of([&typical0.summary]),
        false => safety_of(typicals.iter().map(|r| &r.summary)),
    };
    let margins = margins.expect("the typical trial at least");
    Ok((typical0, medians, (tripped, margins)))
}
