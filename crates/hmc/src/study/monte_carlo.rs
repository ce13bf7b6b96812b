//! One Monte Carlo study of the experiments (`hmc experiment monte-carlo`,
//! each size of `sweep`): its learning trials in process or across the
//! processes, resumed from its journal, with its baseline and summary.

use super::journal::TrialJournal;
use super::restart::Restartable;
use crate::output::terminal::progress_bar;
use anyhow::Context;
use hmc_config::Config;
use hmc_experiments::experiments;
use hmc_experiments::{run_trial, StudySummary, TrialOutcome, TrialSummary};
use std::collections::BTreeMap;

/// One Monte Carlo study (or the slice `range` of its seeds): the learning
/// trials, their summary and the baseline they are judged by.
pub fn run(
    config: &Config,
    range: std::ops::Range<u64>,
    label: &str,
    distributed: Option<&Restartable>,
    resumed: Option<(&TrialJournal, BTreeMap<u64, TrialOutcome>)>,
) -> anyhow::Result<(Vec<TrialOutcome>, StudySummary, TrialSummary)> {
    let baseline =
        run_trial(&experiments::baseline(config), |_| {}).context("the baseline trial stopped")?;
    let (journal, mut done) = match resumed {
        Some((journal, done)) => (Some(journal), done),
        None => (None, BTreeMap::new()),
    };
    let trials = range.end - range.start;
    let seeds: Vec<u64> = range.clone().filter(|s| !done.contains_key(s)).collect();
    if !done.is_empty() {
        tracing::info!(done = done.len(), left = seeds.len(), "resuming the study");
    }
    let bar = progress_bar(trials, label);
    bar.set_position(trials - seeds.len() as u64);
    let learning = experiments::learning_throughout(config);
    let journal_error = std::sync::Mutex::new(None);
    let on_done = |outcome: &TrialOutcome| {
        if let Err(error) = &outcome.result {
            tracing::warn!(seed = outcome.seed, %error, "trial stopped");
        }
        if let Some(journal) = journal {
            if let Err(error) = journal.record(outcome) {
                journal_error.lock().expect("lock").get_or_insert(error);
            }
        }
        bar.inc(1);
    };
    let outcomes = match distributed {
        Some(runner) => seeds
            .iter()
            .map(|&seed| {
                let mut trial = learning.clone();
                trial.trial.seed = seed;
                let summary = runner.run(&trial, seed)?;
                let outcome = TrialOutcome {
                    seed,
                    result: Ok(summary),
                };
                on_done(&outcome);
                Ok(outcome)
            })
            .collect::<anyhow::Result<Vec<_>>>()?,
        None => experiments::run_seeds(&learning, &seeds, &on_done),
    };
    if let Some(error) = journal_error.into_inner().expect("lock") {
        return Err(error.context("cannot write the study's journal"));
    }
    for outcome in outcomes {
        done.insert(outcome.seed, outcome);
    }
    let outcomes: Vec<TrialOutcome> = done.into_values().collect();
    bar.finish_and_clear();
    let summary = StudySummary::new(config.agent.hidden_units, &outcomes, &baseline);
    Ok((outcomes, summary, baseline))
}
