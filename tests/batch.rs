//! The studies' batched trials (one trial per SIMD lane) write the trials.csv
//! rows of the one-trial path, byte for byte.

use hmc::output::rows::TrialRow;
use hmc_config::Config;
use hmc_supervisor::experiments::{learning_throughout, run_seeds, trial_outcome};
use hmc_supervisor::TrialOutcome;

/// The bytes of trials.csv for `outcomes`, as `hmc experiment monte-carlo` writes them.
fn trials_csv(outcomes: &[TrialOutcome]) -> String {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for outcome in outcomes {
        writer.serialize(TrialRow::from(outcome)).unwrap();
    }
    String::from_utf8(writer.into_inner().unwrap()).unwrap()
}

/// Runs the seeds both ways, checks the rows are the same bytes, returns the outcomes.
fn same_rows(config: &Config, seeds: std::ops::Range<u64>) -> Vec<TrialOutcome> {
    let seeds: Vec<u64> = seeds.collect();
    let batched = trials_csv(&run_seeds(config, &seeds, &|_| {}));
    let single: Vec<TrialOutcome> = seeds.iter().map(|&s| trial_outcome(config, s)).collect();
    let expected = trials_csv(&single);
    for (line, (b, s)) in batched.lines().zip(expected.lines()).enumerate() {
        assert_eq!(b, s, "trials.csv line {line}: batched vs one trial");
    }
    assert_eq!(batched, expected);
    single
}

/// A short study of 6 hidden units on a stroke just long enough for the path
/// and the envelope, so that actuators overshoot into the end stops.
fn short_study() -> Config {
    let mut config = learning_throughout(&Config::paper());
    config.trial.duration_s = 30.0;
    config.trial.metrics_window_s = 10.0;
    config.agent.hidden_units = 6;
    config.plant.actuator.stroke_m = 0.45;
    config.validate().unwrap();
    config
}

#[test]
fn batched_trials_write_the_rows_of_single_trials() {
    // 27 seeds: three full batches of 8 and a short one.
    let outcomes = same_rows(&short_study(), 0..27);
    let finished: Vec<_> = outcomes
        .iter()
        .filter_map(|o| o.result.as_ref().ok())
        .collect();
    assert_eq!(finished.len(), outcomes.len());
    assert!(
        finished.iter().any(|s| s.envelope_hits > 0),
        "no trial hit the envelope"
    );
}
