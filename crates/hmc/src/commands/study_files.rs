//! The files and the printed summary of one Monte Carlo study, as
//! `hmc experiment monte-carlo` writes them and `hmc experiment merge` writes
//! them again from the slices.

use hmc::output::files::{write_csv, write_json};
use hmc::output::rows::TrialRow;
use hmc_experiments::{StudySummary, TrialOutcome};
use std::path::Path;

/// Writes `trials.csv`, `summary.json` and `fig4.png` of a study into `out`.
pub fn write(out: &Path, outcomes: &[TrialOutcome], summary: &StudySummary) -> anyhow::Result<()> {
    let rows: Vec<TrialRow> = outcomes.iter().map(TrialRow::from).collect();
    write_csv(&out.join("trials.csv"), &rows)?;
    write_json(&out.join("summary.json"), summary)?;
    hmc::output::paper_figures::fig4(out, outcomes, summary.baseline_rms_interaction_n)?;
    Ok(())
}

/// Prints the study's figures, with the `seconds` it took.
pub fn print_summary(s: &StudySummary, seconds: f64) -> anyhow::Result<()> {
    match s.rms_interaction_n {
        Some(d) => hmc::outln!(
            "{} trials, {} hidden units, {seconds:.1} s: RMS interaction force mean {:.3} N, \
             median {:.3} N, p10-p90 {:.3}-{:.3} N, min {:.3} N, max {:.3} N (baseline {:.3} N)",
            s.trials,
            s.hidden_units,
            d.mean,
            d.median,
            d.p10,
            d.p90,
            d.min,
            d.max,
            s.baseline_rms_interaction_n
        )?,
        None => hmc::outln!(
            "{} trials, {} hidden units: none finished",
            s.trials,
            s.hidden_units
        )?,
    }
    hmc::outln!(
        "  worse than baseline {}, hit the envelope {}, hit the end stops {}, stopped {}",
        s.worse_than_baseline,
        s.hit_envelope,
        s.hit_end_stops,
        s.failed
    )?;
    hmc::outln!(
        "  {}",
        hmc::output::terminal::safety_line(s.tripped, Some(&s.margins))
    )?;
    Ok(())
}
