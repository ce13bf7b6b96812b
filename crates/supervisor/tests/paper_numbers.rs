//! The plant and the learner against the reference numbers of SPEC sections 4-6.

use hmc_agent::Mode;
use hmc_config::{Config, TrialConfig};
use hmc_supervisor::{experiments, run_trial};

fn within_percent(value: f64, reference: f64, percent: f64) -> bool {
    (value - reference).abs() <= reference.abs() * percent / 100.0
}

/// SPEC section 4: with the RLNNs off, the last 10 s of a 120 s run.
#[test]
fn baseline_reproduces_spec_section_4_within_one_percent() {
    let config = experiments::baseline(&Config::paper());
    let summary = run_trial(&config, |_| {}).unwrap();
    let m = summary.metrics;
    println!("baseline: {m:?}");
    let checks = [
        ("RMS F1", m.rms_f1_n, 8.708),
        ("RMS F2", m.rms_f2_n, 8.695),
        ("peak |F1|", m.peak_f1_n, 12.36),
        ("peak internal", m.peak_internal_n, 12.35),
        ("max position error (mm)", m.max_position_error_mm, 28.1),
    ];
    for (name, value, reference) in checks {
        assert!(
            within_percent(value, reference, 1.0),
            "{name}: {value} vs {reference}"
        );
    }
    assert_eq!(m.window_s, [110.0, 120.0]);
    assert_eq!(m.samples, 1000);
    assert_eq!(summary.envelope_hits, 0);
    assert_eq!(summary.end_stop_steps, 0);
}

/// The baseline does not depend on the mount distance between 0.60 and 0.65 m.
#[test]
fn baseline_is_independent_of_the_mount_distance() {
    let mut config = experiments::baseline(&Config::paper());
    let near = run_trial(&config, |_| {}).unwrap().metrics;
    config.plant.mount_distance_m = 0.65;
    let far = run_trial(&config, |_| {}).unwrap().metrics;
    assert!(within_percent(
        far.rms_interaction_n,
        near.rms_interaction_n,
        0.5
    ));
}

/// A seeded learning trial brings the RMS interaction force below 3 N.
#[test]
fn a_learning_trial_brings_the_rms_force_below_3_n() {
    let mut config = Config::paper();
    config.trial.phases = TrialConfig::constant_phases(Mode::Learning);
    config.trial.seed = 1;
    let summary = run_trial(&config, |_| {}).unwrap();
    println!("learning: {:?}", summary.metrics);
    assert!(
        summary.metrics.rms_interaction_n < 3.0,
        "{:?}",
        summary.metrics
    );
}
