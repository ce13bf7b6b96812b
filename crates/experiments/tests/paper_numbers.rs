//! The plant and the learner against the figures of an independent reference implementation (docs/model.md).

use hmc_agent::Mode;
use hmc_config::{Config, TrialConfig};
use hmc_experiments::{experiments, run_trial};

fn within_percent(value: f64, reference: f64, percent: f64) -> bool {
    (value - reference).abs() <= reference.abs() * percent / 100.0
}

/// Reference figures (docs/model.md): with the RLNNs off, the last 10 s of a 120 s run.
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

/// Fig. 4: 500 trials of 120 s of learning; the paper's mean is 1.2 N, the reference implementation's
/// faithful learner about 1.3 N. No trial may stop or end worse than the baseline.
#[test]
fn monte_carlo_of_fig_4_reaches_the_paper_mean() {
    let config = Config::paper();
    let baseline = run_trial(&experiments::baseline(&config), |_| {}).unwrap();
    let outcomes =
        experiments::run_trials(&experiments::learning_throughout(&config), 0..500, &|_| {});
    let summary = hmc_experiments::StudySummary::new(10, &outcomes, &baseline);
    println!("monte carlo: {summary:?}");
    let d = summary.rms_interaction_n.unwrap();
    assert_eq!(summary.failed, 0);
    assert_eq!(summary.hit_end_stops, 0);
    assert_eq!(summary.worse_than_baseline, 0);
    assert!(d.mean <= 1.3, "mean {}", d.mean);
    assert!((1.1..=1.5).contains(&d.median), "median {}", d.median);
    assert!(
        d.max < 0.5 * summary.baseline_rms_interaction_n,
        "max {}",
        d.max
    );
}

/// The hidden-size sweep: 2 hidden units are clearly worse than 10.
#[test]
fn two_hidden_units_are_clearly_worse_than_ten() {
    let mean = |hidden| {
        let mut config = experiments::learning_throughout(&Config::paper());
        config.agent.hidden_units = hidden;
        let outcomes = experiments::run_trials(&config, 0..60, &|_| {});
        let rms: Vec<f64> = outcomes
            .iter()
            .map(|o| o.result.as_ref().unwrap().metrics.rms_interaction_n)
            .collect();
        hmc_experiments::Distribution::of(&rms).unwrap().mean
    };
    let (two, ten) = (mean(2), mean(10));
    println!("mean RMS: 2 hidden {two:.3} N, 10 hidden {ten:.3} N");
    assert!(two > 1.25 * ten, "2 hidden {two} vs 10 hidden {ten}");
}

/// The same seeds give the same numbers whatever the thread count.
#[test]
fn studies_do_not_depend_on_the_thread_count() {
    let mut config = experiments::learning_throughout(&Config::paper());
    config.trial.duration_s = 20.0;
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| experiments::run_trials(&config, 0..8, &|_| {}))
    };
    let one = run(1);
    assert_eq!(one, run(3));
    assert_ne!(one[0].result, one[1].result, "seeds must differ");
}

/// Figs. 5 and 6: the typical trial (off 0-10 s, learning 10-110 s, frozen
/// 110-120 s). Paper: peak-to-peak after learning < 3.5 N (-70 %), internal force
/// 12 N -> < 3 N, position error unchanged. Medians over 40 seeds (the reference implementation gives
/// medians of 100 for the faithful learner: peak 2.6 N, internal peak 2.6 N,
/// position error 31 mm against 28 mm).
#[test]
fn typical_trial_of_figs_5_and_6() {
    let reports: Vec<_> = (0..40)
        .map(|seed| {
            let mut config = Config::paper();
            config.trial.seed = seed;
            hmc_experiments::paper::typical(&config).unwrap().0
        })
        .collect();
    let median = |f: &dyn Fn(&hmc_experiments::paper::TypicalReport) -> f64| {
        let values: Vec<f64> = reports.iter().map(f).collect();
        hmc_experiments::Distribution::of(&values).unwrap().median
    };
    let peak_ratio = median(&|r| r.peak_ratio_after_to_before);
    let internal_after = median(&|r| r.phases[2].metrics.peak_internal_n);
    let error_ratio = median(&|r| r.position_error_ratio_after_to_before);
    let peak_to_peak = median(&|r| {
        r.phases[2]
            .metrics
            .peak_to_peak_f1_n
            .max(r.phases[2].metrics.peak_to_peak_f2_n)
    });
    println!(
        "typical, medians of 40: peak ratio after/before {peak_ratio:.3}, internal peak after {internal_after:.2} N, \
         position error ratio {error_ratio:.3}, peak-to-peak after {peak_to_peak:.2} N"
    );
    let modes: Vec<Mode> = reports[0].phases.iter().map(|p| p.mode).collect();
    assert_eq!(modes, [Mode::Off, Mode::Learning, Mode::Frozen]);
    assert!(within_percent(
        reports[0].phases[0].peak_force_n(),
        12.36,
        1.0
    ));
    assert!(peak_ratio <= 0.3, "peak ratio {peak_ratio}");
    assert!(
        internal_after < 3.0,
        "internal peak after learning {internal_after}"
    );
    assert!(error_ratio <= 1.1, "position error ratio {error_ratio}");
}

/// Figs. 7 and 8: pre-trained 30 s on eq. (8), frozen on the start-stop path,
/// the peak forces fall by over 60 % without further training.
#[test]
fn generalization_of_figs_7_and_8() {
    let plan = hmc_experiments::paper::GeneralizationPlan::default();
    let (report, records, _) =
        hmc_experiments::paper::generalization(&Config::paper(), &plan).unwrap();
    assert_eq!(records.len(), 6_000);
    println!(
        "generalization: peaks off {:.2} N, frozen {:.2} N, learning {:.2} N; reduction frozen {:.1} %, learning {:.1} %",
        report.phases[0].peak_force_n(),
        report.phases[1].peak_force_n(),
        report.phases[2].peak_force_n(),
        100.0 * report.peak_reduction_frozen,
        100.0 * report.peak_reduction_learning
    );
    assert!(report.peak_reduction_frozen >= 0.6, "{report:?}");
}

/// The factors of docs/safety.md ("Defaults from measurements") between the
/// largest value the paper's experiments give and the default limit.
const FORCE_FACTOR: f64 = 2.0;
/// For the paper's figures; the robustness study reaches the envelope itself.
const STEP_FACTOR: f64 = 2.0;
const STALE_FACTOR: u64 = 10;

/// The default safety limits (docs/safety.md, "Defaults from measurements")
/// never trip in the paper's experiments, at reduced sizes: the typical trial,
/// 16 Monte Carlo trials and the baseline, the generalization test and a
/// robustness plan of the grid's corners and the extreme changes. The margins
/// seen stay below each limit by its stated factor, and above what the physics
/// must give (so that a margin that stopped being counted fails here too).
#[test]
fn the_default_safety_limits_never_trip_in_the_paper_experiments() {
    use hmc_experiments::experiments::{safety_of, safety_total};
    use hmc_experiments::robustness::{run_robustness, RobustnessPlan};
    use hmc_safety::{Limits, Margins};

    let config = Config::paper();
    assert_eq!(config.safety, Limits::default());
    assert!(config.safety.enabled);

    let typical = hmc_experiments::paper::typical(&config).unwrap().0;
    let baseline = run_trial(&experiments::baseline(&config), |_| {}).unwrap();
    let outcomes =
        experiments::run_trials(&experiments::learning_throughout(&config), 0..16, &|_| {});
    let study = hmc_experiments::StudySummary::new(10, &outcomes, &baseline);
    assert_eq!(study.failed, 0);
    let plan = hmc_experiments::paper::GeneralizationPlan::default();
    let generalization = hmc_experiments::paper::generalization(&config, &plan)
        .unwrap()
        .0;
    let robustness_plan = RobustnessPlan {
        trials: 4,
        mass_factors: vec![0.25, 4.0],
        stiffness_factors: vec![0.5, 2.0],
        damping_factors: vec![0.5, 2.0],
        change_factors: vec![0.25, 4.0],
        ..RobustnessPlan::default()
    };
    let robustness = run_robustness(&config, &robustness_plan, None, &|| {}).unwrap();

    let (typical_tripped, typical_margins) = safety_of([&typical.summary]);
    let (generalization_tripped, generalization_margins) = generalization.safety();
    let parts = [
        ("typical", (typical_tripped, typical_margins)),
        ("monte carlo", (study.tripped, Some(study.margins))),
        (
            "generalization",
            (generalization_tripped, Some(generalization_margins)),
        ),
        ("robustness", robustness.safety()),
    ];
    for (name, (tripped, margins)) in &parts {
        println!("{name}: {tripped} tripped, {margins:?}");
        assert_eq!(*tripped, 0, "{name} tripped: {margins:?}");
    }
    let (tripped, margins) = safety_total(parts.map(|(_, part)| part));
    assert_eq!(tripped, 0);
    let m: Margins = margins.unwrap();
    let limits = Limits::default();
    let most = |seen: [f64; 2]| seen[0].max(seen[1]);
    let force = most(m.max_force_n.seen);
    let step = most(m.max_dx_step_mm.seen);
    let stale = m.stale_ticks.seen[0].max(m.stale_ticks.seen[1]);
    let missed = m.max_missed_deadlines.seen[0].max(m.max_missed_deadlines.seen[1]);
    println!(
        "over all: largest |F| {force} N, step {step} mm, stale run {stale} ticks, missed {missed}"
    );
    // The margins are those of the default limits.
    assert_eq!(m.max_force_n.limit, limits.max_force_n);
    assert_eq!(m.max_dx_step_mm.limit, limits.max_dx_step_mm);
    assert_eq!(m.stale_ticks.limit, limits.stale_ticks);
    // Physically plausible: the baseline alone squeezes the object with about
    // 12 N, learning moves the corrections, a force sample repeats at most
    // briefly (the object never rests under an exact force), and in process no
    // deadline is missed.
    assert!(force > 10.0, "largest force {force} N");
    assert!(step > 0.1, "largest correction step {step} mm");
    assert!(stale >= 1, "longest stale run {stale}");
    assert_eq!(missed, 0);
    // The stated factors of docs/safety.md: the limits stand that far above
    // what the experiments see.
    assert!(
        FORCE_FACTOR * force <= limits.max_force_n,
        "{force} N x{FORCE_FACTOR} above {}",
        limits.max_force_n
    );
    // The step limit is the envelope 2 * dx_max itself: the robustness
    // study's stiffness x4 change swings a correction across it (20 mm, which
    // does not trip: only a step above the limit does). The paper's own
    // figures (typical, Monte Carlo, generalization) keep a factor 2 below it.
    assert!(step <= limits.max_dx_step_mm, "{step} mm");
    let (_, paper) = safety_total(parts[..3].iter().map(|(_, part)| *part));
    let paper_step = most(paper.unwrap().max_dx_step_mm.seen);
    assert!(
        STEP_FACTOR * paper_step <= limits.max_dx_step_mm,
        "{paper_step} mm x{STEP_FACTOR} above {}",
        limits.max_dx_step_mm
    );
    assert!(
        STALE_FACTOR * stale <= limits.stale_ticks,
        "{stale} ticks x{STALE_FACTOR} above {}",
        limits.stale_ticks
    );
}
