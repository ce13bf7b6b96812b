use super::*;
use crate::experiments::{baseline, learning_throughout, Distribution};
use crate::trial::run_trial;

/// A short study: 20-s trials, metrics over 5 s, change at 10 s.
fn short() -> (Config, RobustnessPlan) {
    let mut config = Config::paper();
    config.trial.duration_s = 20.0;
    config.trial.metrics_window_s = 5.0;
    let plan = RobustnessPlan {
        trials: 3,
        mass_factors: vec![1.0, 4.0],
        stiffness_factors: vec![1.0],
        damping_factors: vec![0.5],
        change_at_s: 10.0,
        change_factors: vec![2.0],
        ..RobustnessPlan::default()
    };
    (config, plan)
}

#[test]
fn plans_are_checked() {
    let (config, plan) = short();
    plan.check(&config).unwrap();
    for (bad, field) in [
        (
            RobustnessPlan {
                trials: 0,
                ..plan.clone()
            },
            "trials",
        ),
        (
            RobustnessPlan {
                mass_factors: vec![1.0, 0.0],
                ..plan.clone()
            },
            "mass_factors",
        ),
        (
            RobustnessPlan {
                change_factors: vec![f64::NAN],
                ..plan.clone()
            },
            "change_factors",
        ),
        (
            RobustnessPlan {
                change_at_s: 16.0,
                ..plan.clone()
            },
            "change_at_s",
        ),
        (
            RobustnessPlan {
                change_at_s: 4.0,
                ..plan.clone()
            },
            "change_at_s",
        ),
    ] {
        match bad.check(&config) {
            Err(RobustnessError::Plan { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
        assert!(run_robustness(&config, &bad, None, &|| {}).is_err());
    }
}

#[test]
fn trials_in_lanes_equal_trials_one_by_one() {
    let (config, plan) = short();
    let lanes = run_robustness(&config, &plan, None, &|| {}).unwrap();
    let one_by_one = run_robustness(&config, &plan, Some(&in_process), &|| {}).unwrap();
    assert_eq!(lanes, one_by_one);
}

#[test]
fn a_short_study_matches_its_single_trials() {
    let (config, plan) = short();
    let done = std::sync::atomic::AtomicU64::new(0);
    let report = run_robustness(&config, &plan, None, &|| {
        done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(done.into_inner(), plan.grid_trials() + plan.change_trials());
    assert_eq!(report.grid.len(), 2);
    assert_eq!(report.changes.len(), 4, "control + 3 parameters x 1 factor");

    // A grid cell holds what run_trial gives for its object and seeds.
    let cell = &report.grid[1];
    assert_eq!((cell.mass_factor, cell.damping_factor), (4.0, 0.5));
    let mut c = config.clone();
    c.plant.object.mass_kg *= 4.0;
    c.plant.object.damping_n_s_per_m *= 0.5;
    let base = run_trial(&baseline(&c), |_| {}).unwrap();
    assert_eq!(
        cell.baseline_rms_interaction_n,
        Some(base.metrics.rms_interaction_n)
    );
    let mut learning = learning_throughout(&c);
    learning.trial.seed = 2;
    let third = run_trial(&learning, |_| {}).unwrap();
    assert_eq!(cell.rms_by_seed[2], Some(third.metrics.rms_interaction_n));
    assert_eq!(cell.trials, 3);
    assert_eq!(cell.stopped, 0);

    // A change's last window is the trial's own metrics window, and the
    // control's windows agree with an unchanged learning trial.
    let stiffer = &report.changes[2];
    assert_eq!(stiffer.parameter, Some(ObjectParameter::Stiffness));
    assert_eq!(stiffer.object_after.stiffness_n_per_m, 6004.0);
    assert_eq!(stiffer.readapted.window_s, [15.0, 20.0]);
    assert_eq!(stiffer.transient.window_s, [10.0, 15.0]);
    let mut c = learning_throughout(&config);
    c.trial.object_change =
        Some(ObjectParameter::Stiffness.change(&config.plant.object, 10.0, 2.0));
    let runs: Vec<f64> = (0..3)
        .map(|seed| {
            c.trial.seed = seed;
            run_trial(&c, |_| {}).unwrap().metrics.rms_interaction_n
        })
        .collect();
    assert_eq!(
        stiffer.readapted.rms_n,
        Distribution::of(&runs),
        "re-adapted window = the trial's metrics window"
    );
    // Before the change, a change and the control see the same trials.
    let control = &report.changes[0];
    assert_eq!(control.parameter, None);
    assert_eq!(control.before, stiffer.before);
    assert_ne!(control.transient.rms_n, stiffer.transient.rms_n);
    assert_eq!(control.rms_by_second_n.len(), 20);
    assert_eq!(control.rms_by_second_n[..10], stiffer.rms_by_second_n[..10]);
}
