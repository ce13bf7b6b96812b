//! The page of `hmc report` (report.md): every number of the paper beside
//! ours, the safety margins, the figures, and the reasons where they differ.

use hmc_config::Config;
use hmc_experiments::experiments::safety_total;
use hmc_experiments::paper;
use hmc_experiments::robustness::RobustnessReport;
use hmc_experiments::{Distribution, StudySummary};
use hmc_safety::Margins;
use serde::Serialize;
use std::fmt::Write as _;

/// Medians over the typical trials, before learning (the first phase, RLNNs
/// off) and after it (the last phase).
#[derive(Clone, Copy)]
pub struct TypicalMedians {
    /// Peak `max(|F1|, |F2|)` (N).
    pub peak_force_before_n: f64,
    pub peak_force_after_n: f64,
    /// Peak-to-peak interaction force after learning, the larger of F1 and F2 (N).
    pub peak_to_peak_after_n: f64,
    /// Peak internal force (N).
    pub peak_internal_before_n: f64,
    pub peak_internal_after_n: f64,
    /// Largest position error (mm).
    pub max_position_error_before_mm: f64,
    pub max_position_error_after_mm: f64,
}

/// What the page reports.
pub struct Page<'a> {
    pub config: &'a Config,
    /// The baseline trial's figures (RLNNs off).
    pub baseline: &'a hmc_experiments::WindowMetrics,
    pub study: &'a StudySummary,
    /// Fig. 4's RMS interaction force after learning; `None` if no trial finished.
    pub monte_carlo: Option<Distribution>,
    /// The sweep's hidden size of the lowest mean RMS, and that mean (N).
    pub best_hidden: Option<(usize, f64)>,
    /// The sweep's mean RMS with 2 and with 10 hidden units (N; NaN if none finished).
    pub sweep_mean_2_hidden_n: f64,
    pub sweep_mean_10_hidden_n: f64,
    pub typical: TypicalMedians,
    pub typical_trials: u64,
    pub generalization: &'a paper::GeneralizationReport,
    pub robustness: &'a RobustnessReport,
    pub safety: &'a SafetySection,
    pub wall: f64,
}

/// One experiment's safety record in the report.
#[derive(Debug, Clone, Serialize)]
struct SafetyRow {
    /// The experiment.
    experiment: String,
    /// Its finished trials, baselines included.
    trials: usize,
    /// Those the safety layer tripped.
    tripped: usize,
    /// What each limit saw, per agent, beside the limit; `None` if no trial finished.
    margins: Option<Margins>,
}

/// The report's "Safety margins": every experiment of the page with the
/// configured limits, and the trips over all of them (0 with the defaults).
#[derive(Debug, Clone, Serialize)]
pub struct SafetySection {
    /// Whether crossed limits trip (`[safety] enabled`).
    enabled: bool,
    /// Trials of all the experiments that tripped.
    pub tripped: usize,
    /// Per experiment.
    experiments: Vec<SafetyRow>,
}

impl SafetySection {
    /// The section of the experiments' results.
    pub fn new(
        config: &Config,
        study: &StudySummary,
        sweep: &[StudySummary],
        typical_trials: u64,
        typical: (usize, Margins),
        generalization: &paper::GeneralizationReport,
        robustness: &RobustnessReport,
    ) -> Self {
        let finished = |s: &StudySummary| s.trials - s.failed + 1;
        let (sweep_tripped, sweep_margins) =
            safety_total(sweep.iter().map(|s| (s.tripped, Some(s.margins))));
        let (generalization_tripped, generalization_margins) = generalization.safety();
        let (robustness_tripped, robustness_margins) = robustness.safety();
        // Trials and baselines run, less those stopped and the baselines that failed.
        let finished_of = |cells: usize, stopped: usize, baseline_failed: usize| {
            cells * (robustness.plan.trials as usize + 1) - stopped - baseline_failed
        };
        let grid = &robustness.grid;
        let grid_finished = finished_of(
            grid.len(),
            grid.iter().map(|c| c.stopped).sum(),
            grid.iter().filter(|c| c.baseline_error.is_some()).count(),
        );
        let changes = &robustness.changes;
        let changes_finished = finished_of(
            changes.len(),
            changes.iter().map(|c| c.stopped).sum(),
            changes
                .iter()
                .filter(|c| c.baseline_error.is_some())
                .count(),
        );
        let row =
            |experiment: String, trials: usize, (tripped, margins): (usize, Option<Margins>)| {
                SafetyRow {
                    experiment,
                    trials,
                    tripped,
                    margins,
                }
            };
        let experiments = vec![
            row(
                format!(
                    "Monte Carlo (Fig. 4), {} trials and the baseline",
                    study.trials
                ),
                finished(study),
                (study.tripped, Some(study.margins)),
            ),
            row(
                format!("hidden-size sweep, {} sizes", sweep.len()),
                sweep.iter().map(finished).sum(),
                (sweep_tripped, sweep_margins),
            ),
            row(
                format!("typical trial, seeds 0..{}", typical_trials.max(1) - 1),
                typical_trials.max(1) as usize,
                (typical.0, Some(typical.1)),
            ),
            row(
                "generalization (pre-training and test)".to_string(),
                2,
                (generalization_tripped, Some(generalization_margins)),
            ),
            row(
                format!(
                    "robustness, {} objects and {} changes, baselines included",
                    robustness.grid.len(),
                    robustness.changes.len()
                ),
                grid_finished + changes_finished,
                (robustness_tripped, robustness_margins),
            ),
        ];
        Self {
            enabled: config.safety.enabled,
            tripped: experiments.iter().map(|e| e.tripped).sum(),
            experiments,
        }
    }
}

/// The page: the table of every number beside the paper's, the figures, and
/// why ours differ.
pub fn write_page(md: &mut String, p: &Page) -> std::fmt::Result {
    write_table(md, p)?;
    write_safety(md, p.safety)?;
    write_figures(md)?;
    write_differences(md, p)
}

/// The Monte Carlo distribution, NaN where no trial finished.
fn monte_carlo_or_nan(p: &Page) -> Distribution {
    p.monte_carlo.unwrap_or(Distribution {
        mean: f64::NAN,
        median: f64::NAN,
        p10: f64::NAN,
        p90: f64::NAN,
        min: f64::NAN,
        max: f64::NAN,
    })
}

fn write_table(md: &mut String, p: &Page) -> std::fmt::Result {
    let mc = monte_carlo_or_nan(p);
    let TypicalMedians {
        peak_force_before_n,
        peak_force_after_n,
        peak_to_peak_after_n,
        peak_internal_before_n,
        peak_internal_after_n,
        max_position_error_before_mm,
        max_position_error_after_mm,
    } = p.typical;
    let (g, r) = (p.generalization, p.robustness);
    writeln!(md, "# Reproduction report: Karpenko, Anderson & Sepehri, coordination of hydraulic manipulators by RL\n")?;
    writeln!(md, "Generated by `hmc report` in {:.0} s ({} Monte Carlo trials, seeds from 0). Every number below is recomputed by this command; \"reference\" is an independent reference implementation of the same model (docs/model.md).\n", p.wall, p.study.trials)?;
    writeln!(
        md,
        "| figure | paper | reference implementation | hmc | |\n|---|---|---|---|---|"
    )?;
    let b = p.baseline;
    writeln!(
        md,
        "| baseline RMS F1 / F2, last 10 s | 8.7 N | 8.708 / 8.695 N | {:.3} / {:.3} N | |",
        b.rms_f1_n, b.rms_f2_n
    )?;
    writeln!(
        md,
        "| baseline peak abs(F1) | nearly 13 N | 12.36 N | {:.2} N | |",
        b.peak_f1_n
    )?;
    writeln!(
        md,
        "| baseline peak internal force | 12 N | 12.35 N | {:.2} N | |",
        b.peak_internal_n
    )?;
    writeln!(
        md,
        "| baseline largest position error | (Fig. 6) | 28.1 mm | {:.1} mm | |",
        b.max_position_error_mm
    )?;
    writeln!(md, "| Fig. 4: mean RMS interaction force after learning | 1.2 N | about 1.3 N | {:.3} N | (1) |", mc.mean)?;
    writeln!(
        md,
        "| Fig. 4: median, p10-p90 | | 1.29, 1.09-1.53 N | {:.3}, {:.3}-{:.3} N | |",
        mc.median, mc.p10, mc.p90
    )?;
    writeln!(md, "| Fig. 4: trials worse than baseline / stopped | | 0.4 % leave the stroke | {} / {} | (2) |", p.study.worse_than_baseline, p.study.failed)?;
    match p.best_hidden {
        Some((h, m)) => writeln!(md, "| sweep: best hidden size (mean RMS) | 10 | | {h} ({m:.3} N); 2: {:.3} N, 10: {:.3} N | (3) |", p.sweep_mean_2_hidden_n, p.sweep_mean_10_hidden_n)?,
        None => writeln!(md, "| sweep | 10 | | no trial finished | |")?,
    }
    writeln!(md, "| typical: peak abs(F) before / after learning (medians of {}) | ~13 N / | / 2.6 N | {peak_force_before_n:.2} / {peak_force_after_n:.2} N | |", p.typical_trials)?;
    writeln!(md, "| typical: peak-to-peak after learning, and its improvement on the peak before | < 3.5 N, 70 % | 4.4 N | {peak_to_peak_after_n:.2} N, {:.0} % | (4) |", 100.0 * (1.0 - peak_to_peak_after_n / peak_force_before_n))?;
    writeln!(md, "| typical: internal force peak before / after | 12 N / < 3 N | / 2.6 N | {peak_internal_before_n:.2} / {peak_internal_after_n:.2} N | |")?;
    writeln!(md, "| typical: largest position error before / after | unchanged | 28 / 31 mm | {max_position_error_before_mm:.1} / {max_position_error_after_mm:.1} mm | (5) |")?;
    writeln!(md, "| generalization: peak force reduction, pre-trained and frozen | over 60 % | | {:.1} % | |", 100.0 * g.peak_reduction_frozen)?;
    let [frozen, early, late] = standstill(g);
    writeln!(md, "| generalization: mean abs(internal force) while the path stands still, frozen / learning again / end of learning | further refined to reduce the loading of the object when the motion is stopped | | {} / {} / {} | (6) |", load(frozen), load(early), load(late))?;
    let stable_cells = r.grid.iter().filter(|c| c.stable).count();
    let stable_changes = r.changes.iter().filter(|c| c.stable).count();
    writeln!(md, "| robustness: objects where learning is stable | \"accommodates various objects\" (omitted) | | {stable_cells} of {} | (7) |", r.grid.len())?;
    writeln!(md, "| robustness: sudden changes handled stably | \"reacts stably\" (omitted) | | {stable_changes} of {} | (7) |\n", r.changes.len())?;
    Ok(())
}

fn write_safety(md: &mut String, s: &SafetySection) -> std::fmt::Result {
    writeln!(md, "## Safety margins\n")?;
    writeln!(md, "Every trial above ran with the configured safety limits (`[safety]`, docs/safety.md; {}). Per experiment: its finished trials, how many tripped, and the largest value each limit saw over them and both agents, beside the limit. With the defaults no trial may trip: a trip changes a paper figure.\n",
        if s.enabled { "enabled" } else { "**disabled**: limits only counted, nothing trips" })?;
    if s.tripped > 0 {
        writeln!(md, "> **WARNING: {} trial(s) tripped the safety layer.** With the default limits this is a failure of the defaults (docs/safety.md, Defaults from measurements): the figures above are not the paper's experiments.\n", s.tripped)?;
    } else {
        writeln!(md, "Trips over all the experiments: **0**.\n")?;
    }
    writeln!(md, "| experiment | trials | tripped | largest abs(F) (limit) | largest correction step (limit) | longest stale run (limit) | missed deadlines in a row (limit) |\n|---|---|---|---|---|---|---|")?;
    for e in &s.experiments {
        let tripped = if e.tripped > 0 {
            format!("**{} (!)**", e.tripped)
        } else {
            "0".to_string()
        };
        match &e.margins {
            Some(m) => {
                let f = m.max_force_n.seen[0].max(m.max_force_n.seen[1]);
                let d = m.max_dx_step_mm.seen[0].max(m.max_dx_step_mm.seen[1]);
                let st = m.stale_ticks.seen[0].max(m.stale_ticks.seen[1]);
                let mi = m.max_missed_deadlines.seen[0].max(m.max_missed_deadlines.seen[1]);
                writeln!(md, "| {} | {} | {tripped} | {f:.2} N ({} N) | {d:.3} mm ({} mm) | {st} ticks ({} ticks) | {mi} ({}) |",
                    e.experiment, e.trials, m.max_force_n.limit, m.max_dx_step_mm.limit, m.stale_ticks.limit, m.max_missed_deadlines.limit)?
            }
            None => writeln!(
                md,
                "| {} | {} | {tripped} | no trial finished | | | |",
                e.experiment, e.trials
            )?,
        }
    }
    writeln!(md, "\nIn process, no deadline can be missed: real time is measured by `hmc launch --clock realtime` (docs/safety.md).\n")
}

fn write_figures(md: &mut String) -> std::fmt::Result {
    writeln!(md, "## Figures\n")?;
    for (file, caption) in [
        (
            "fig4.png",
            "Fig. 4: RMS interaction force after learning; dashed: baseline",
        ),
        ("sweep.png", "Hidden-size sweep: mean and p10-p90 band"),
        (
            "fig5.png",
            "Fig. 5: typical trial (seed 0), interaction forces and corrections",
        ),
        (
            "fig6.png",
            "Fig. 6: typical trial (seed 0), internal force and position error",
        ),
        ("fig7.png", "Fig. 7: the start-stop test path (first 30 s)"),
        ("fig8.png", "Fig. 8: generalization test (seed 0)"),
        (
            "robustness-grid.png",
            "Robustness: RMS after learning over baseline, nominal damping",
        ),
        (
            "robustness-changes.png",
            "Robustness: RMS force around a sudden change of the object",
        ),
    ] {
        writeln!(md, "### {caption}\n\n![{caption}]({file})\n")?;
    }
    Ok(())
}

fn write_differences(md: &mut String, p: &Page) -> std::fmt::Result {
    let mc = monte_carlo_or_nan(p);
    let typical = p.typical;
    let (g, r) = (p.generalization, p.robustness);
    writeln!(md, "## Where and why the numbers differ\n")?;
    writeln!(md, "1. **Mean after learning** {:.3} N against the paper's 1.2 N; the reference implementation's faithful learner gives about 1.3 N. The paper leaves the input scaling, the exact gradient conventions and the handling of the correction envelope open; the model we follow takes the forces in newtons, unscaled (docs/model.md). Our learner departs from the literal one in two places, both needed for a bounded run (README): the SRV unit learns from its own drawn perturbation, and an anti-windup rule keeps `mu` from winding up beyond the 10-mm envelope.", mc.mean)?;
    writeln!(md, "2. **No trial is lost**: without bounds about 0.4 % of trials drift out of the stroke (reference implementation); here the envelope, the end stops and the anti-windup rule keep every trial ({} of {} trials touched the envelope at least once).", p.study.hit_envelope, p.study.trials)?;
    writeln!(md, "3. **The sweep's optimum**: the paper found 10 hidden units ideal. Here 2 units are clearly worse than 10, as in the paper, but the mean keeps falling beyond 10 (best: {} hidden units). The paper does not say how it chose, nor whether it weighed cost.", p.best_hidden.map_or("none".to_string(), |b| b.0.to_string()))?;
    writeln!(md, "4. **Peak-to-peak after learning** stays above the paper's 3.5 N, as the reference implementation's faithful learner (4.4 N) does (the paper's \"70% improvement\" sets its 3.5 N against the peaks of nearly 13 N before learning, and so does the table: {:.2} N against {:.2} N); the paper's learner evidently differs in something it does not state (scaling the inputs changes the result a lot). Part of the residual is needed to accelerate the object (`M x_M''`), which no correction can remove.", typical.peak_to_peak_after_n, typical.peak_force_before_n)?;
    writeln!(md, "5. **Position error** grows by about 10 % ({:.1} -> {:.1} mm), as with the reference implementation (28 -> 31 mm); the paper says it is unchanged. A likely cause: the difference of the two corrections shifts the object without changing the squeeze, so the forces (all that the agents see) do not penalise it.", typical.max_position_error_before_mm, typical.max_position_error_after_mm)?;
    let [frozen, early, late] = standstill(g);
    let verdict = if late.mean_abs_internal_n < frozen.mean_abs_internal_n {
        "reproduced"
    } else {
        "not reproduced"
    };
    writeln!(md, "6. **Learning again after the frozen phase** (seed 0): the paper says that the weights are \"further refined to reduce the loading of the object when the motion is stopped\", so the figure is the internal force while the path stands still (its rests of {} ticks in each interval), not the peak over the whole interval: mean abs(internal force) at rest {} with the frozen pre-trained weights ({}), {} in the first half of learning ({}) and {} at its end ({}): {verdict}. The peak interaction force over each phase, moves included, is what the paper's \"over 60 %\" compares: {:.2} N (off), {:.2} N (frozen), {:.2} N (learning again, {:.1} % below off); exploration restarts with learning, so the peaks of the moves grow at first.",
        frozen.ticks, load(frozen), span(frozen), load(early), span(early), load(late), span(late),
        g.phases[0].peak_force_n(), g.phases[1].peak_force_n(), g.phases[2].peak_force_n(), 100.0 * g.peak_reduction_learning)?;
    writeln!(md, "7. **Robustness** (the paper omitted its results): mass x{:?}, stiffness x{:?}, damping x{:?}, {} trials each; \"stable\" = the mean RMS after learning below {:.0} % of that object's baseline, no trial stopped, none worse than its baseline. Unstable objects: {}. Unstable changes: {}. Beyond the grid (measured once with `hmc experiment robustness --stiffness ... --damping ...`, not recomputed by this report) learning breaks down for very soft objects (stiffness x0.1: the reward of eq. 6 is flat below 1 N), very stiff ones (x32: the baseline exceeds 100 N where eq. 6 gives no reward) and high damping (x8 and more); RK4 at 1 ms itself becomes unstable near 2d/M = 2.8 per ms (mass x1/16, damping x16).",
        r.plan.mass_factors, r.plan.stiffness_factors, r.plan.damping_factors, r.plan.trials, 100.0 * r.plan.stable_ratio,
        list(r.unstable_cells().map(|c| format!("m x{} k x{} d x{}", c.mass_factor, c.stiffness_factor, c.damping_factor))),
        list(r.unstable_changes().map(|c| format!("{:?} x{}", c.parameter, c.factor))))?;
    writeln!(md, "\nConfiguration: the paper's (`launch/paper.toml`), hidden units {}, dt {} s, control rate {} Hz.", p.config.agent.hidden_units, p.config.plant.dt_s, p.config.plant.control_rate_hz)?;
    Ok(())
}

/// The generalization test's loads at rest: frozen, first and second half of
/// learning again (its three standstill windows).
fn standstill(g: &paper::GeneralizationReport) -> [&paper::Standstill; 3] {
    [0, 1, 2].map(|i| &g.standstill[i])
}

/// A load at rest: "mean N (peak N)".
fn load(rest: &paper::Standstill) -> String {
    format!(
        "{:.2} N (peak {:.2} N)",
        rest.mean_abs_internal_n, rest.peak_abs_internal_n
    )
}

/// A window of the test: "15-30 s".
fn span(rest: &paper::Standstill) -> String {
    format!("{:.0}-{:.0} s", rest.window_s[0], rest.window_s[1])
}

fn list(items: impl Iterator<Item = String>) -> String {
    let items: Vec<String> = items.collect();
    if items.is_empty() {
        "none".to_string()
    } else {
        items.join(", ")
    }
}
