//! The studies' batched trials (one trial per SIMD lane) write the trials.csv
//! rows of the one-trial path, byte for byte.

use hmc::output::rows::TrialRow;
use hmc_config::Config;
use hmc_experiments::experiments::{learning_throughout, run_seeds, trial_outcome};
use hmc_experiments::TrialOutcome;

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
/// and the envelope, with ten times the position gain, so that corrections
/// are cut and some actuators overshoot into the end stops.
fn short_study() -> Config {
    let mut config = learning_throughout(&Config::paper());
    config.trial.duration_s = 30.0;
    config.trial.metrics_window_s = 10.0;
    config.agent.hidden_units = 6;
    config.plant.actuator.stroke_m = 0.45;
    config.plant.actuator.position_gain_v_per_m = 2500.0;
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
    let envelope = finished.iter().filter(|s| s.envelope_hits > 0).count();
    let end_stops = finished.iter().filter(|s| s.end_stop_steps > 0).count();
    assert!(envelope > 0, "no trial hit the envelope");
    assert!(end_stops > 0, "no trial reached an end stop");
    assert!(
        end_stops < finished.len(),
        "every trial reached an end stop"
    );
}

#[test]
fn a_trial_that_stops_leaves_its_batch_mates_as_they_run_alone() {
    // End stops damped too hard for the 1-ms RK4 step: some trials that reach
    // one leave the physical range there (of seeds 16 to 31: 17, 21, 26, 28
    // and 31), the others run to the end.
    let mut config = short_study();
    config.plant.end_stop.damping_n_s_per_m = 1e6;
    // The force limit would stop them first (tests/safety.rs): here the plant does.
    config.safety.enabled = false;
    config.validate().unwrap();
    let outcomes = same_rows(&config, 16..32);
    for batch in outcomes.chunks(8) {
        let stopped = batch.iter().filter(|o| o.result.is_err()).count();
        assert!(stopped > 0, "no trial of the batch stopped early");
        assert!(stopped < batch.len(), "every trial of the batch stopped");
    }
}

#[test]
fn an_agent_switched_off_is_off_in_every_lane() {
    let mut config = short_study();
    config.trial.switched_off = vec![hmc_agent::AgentId::Two];
    config.validate().unwrap();
    let off = same_rows(&config, 0..8);
    let both: Vec<TrialOutcome> = (0..8).map(|s| trial_outcome(&short_study(), s)).collect();
    assert_ne!(trials_csv(&off), trials_csv(&both));
}
