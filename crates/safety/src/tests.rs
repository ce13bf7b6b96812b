use crate::faults::{CorrectionStep, ForceSpike, SensorFreeze};
use crate::*;

fn limits() -> Limits {
    Limits {
        max_force_n: 100.0,
        max_dx_step_mm: 2.0,
        stale_ticks: 3,
        max_missed_deadlines: 2,
        hold_s: 0.05,
        enabled: true,
    }
}

/// Agent 1 reads `f1` and moves `dx1`; agent 2 reads `f1 / 2 - 3` and stays.
fn sample(f1: f64, dx1: f64) -> Sample {
    Sample {
        forces_n: [f1, 0.5 * f1 - 3.0],
        dx_mm: [dx1, 0.0],
        missed: [false; 2],
    }
}

/// Runs `samples` from tick 0 at 100 Hz; the ticks at which each check held.
fn run(monitor: &mut Monitor, samples: &[Sample]) -> Vec<bool> {
    (0u64..)
        .zip(samples)
        .map(|(k, s)| monitor.check(k, k as f64 * 0.01, s).hold)
        .collect()
}

#[test]
fn each_limit_trips_at_the_first_tick_it_is_crossed_and_the_trip_is_latched() {
    let cases: [(TripCause, Vec<Sample>, u64, f64); 4] = [
        (
            TripCause::MaxForceN,
            vec![
                sample(99.0, 0.0),
                sample(-100.0, 0.0),
                sample(-100.5, 0.0),
                sample(1.0, 0.0),
            ],
            2,
            -100.5,
        ),
        (
            TripCause::MaxDxStepMm,
            vec![
                sample(1.0, 2.0),
                sample(2.0, 0.0),
                sample(3.0, 2.5),
                sample(4.0, 0.0),
            ],
            2,
            2.5,
        ),
        (
            // Agent 1 reads 7 N from tick 0 on: it trips at its third sample.
            TripCause::StaleTicks,
            vec![
                sample(7.0, 0.0),
                sample(7.0, 0.0),
                sample(7.0, 0.0),
                sample(4.0, 0.0),
            ],
            2,
            3.0,
        ),
        (
            TripCause::MaxMissedDeadlines,
            vec![
                Sample {
                    missed: [true, false],
                    ..sample(1.0, 0.0)
                },
                Sample {
                    missed: [false, false],
                    ..sample(2.0, 0.0)
                },
                Sample {
                    missed: [true, false],
                    ..sample(3.0, 0.0)
                },
                Sample {
                    missed: [true, false],
                    ..sample(4.0, 0.0)
                },
            ],
            3,
            2.0,
        ),
    ];
    for (cause, samples, tick, value) in cases {
        let mut monitor = Monitor::new(&limits(), 100.0);
        let holds = run(&mut monitor, &samples);
        let first = holds.iter().position(|&h| h).map(|k| k as u64);
        assert_eq!(first, Some(tick), "{cause:?}");
        assert!(
            holds[tick as usize..].iter().all(|&h| h),
            "{cause:?}: latched"
        );
        let trip = monitor.trip().unwrap();
        assert_eq!(
            (trip.cause, trip.tick, trip.value),
            (cause, tick, Some(value))
        );
        assert_eq!(trip.agent, Some(1), "{cause:?}");
        assert_eq!(
            monitor.end_tick(12_000),
            tick + 5,
            "a hold of 0.05 s at 100 Hz"
        );
        assert_eq!(monitor.end_tick(tick + 2), tick + 2, "the trial ends first");
    }
}

#[test]
fn the_first_limit_crossed_in_the_check_order_is_named() {
    let mut monitor = Monitor::new(&limits(), 100.0);
    monitor.check(0, 0.0, &sample(1.0, 0.0));
    // A force and a step at once: the force is named.
    monitor.check(1, 0.01, &sample(500.0, 9.0));
    assert_eq!(monitor.trip().unwrap().cause, TripCause::MaxForceN);
    let line = monitor.trip().unwrap().to_string();
    assert_eq!(
        line,
        "safety stop at tick 1 (t = 0.010 s): force above max_force_n (agent 1, value 500, limit 100)"
    );
}

#[test]
fn disabled_limits_count_and_never_trip_but_an_estop_does() {
    let mut limits = limits();
    limits.enabled = false;
    let mut monitor = Monitor::new(&limits, 100.0);
    let check = monitor.check(0, 0.0, &sample(500.0, 0.0));
    assert_eq!(
        (check.hold, check.crossed),
        (false, true),
        "a cost, no trip"
    );
    assert_eq!(monitor.margins().max_force_n.seen, [500.0, 247.0]);
    monitor.estop("session 7".into());
    let check = monitor.check(1, 0.01, &sample(1.0, 0.0));
    assert!(check.hold && check.tripped_now);
    let trip = monitor.trip().unwrap();
    assert_eq!(
        (trip.cause, trip.agent, trip.value),
        (TripCause::OperatorEstop, None, None)
    );
    assert_eq!(
        trip.to_string(),
        "safety stop at tick 1 (t = 0.010 s): operator e-stop from session 7"
    );
}

#[test]
fn margins_hold_the_largest_values_seen_up_to_the_trip() {
    let mut monitor = Monitor::new(&limits(), 100.0);
    run(
        &mut monitor,
        &[
            sample(10.0, 1.0),
            sample(-40.0, -0.5),
            sample(20.0, 0.0),
            sample(1e6, 0.0),
        ],
    );
    let m = monitor.margins();
    assert_eq!(
        m.max_force_n.seen,
        [1e6, 0.5e6 - 3.0],
        "the tripping tick included"
    );
    assert_eq!(m.max_dx_step_mm.seen, [1.5, 0.0]);
    assert_eq!(m.stale_ticks.seen, [1, 1]);
    assert_eq!(m.max_force_n.limit, 100.0);
    let mut study = Margins::new(&limits());
    study.merge(m);
    assert_eq!(study, *m);
}

#[test]
fn the_safety_report_is_flat_when_tripped_and_reads_back() {
    let mut monitor = Monitor::new(&limits(), 100.0);
    run(&mut monitor, &[sample(1.0, 0.0)]);
    let untripped = monitor.report();
    let json = serde_json::to_value(&untripped).unwrap();
    assert_eq!(json["tripped"], false);
    assert_eq!(
        json["cause"],
        serde_json::Value::Null,
        "fields of a trip: null"
    );
    run(&mut monitor, &[sample(1.0, 0.0), sample(500.0, 0.0)]);
    let report = monitor.report();
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["tripped"], true);
    assert_eq!(json["cause"], "max_force_n");
    assert_eq!(json["agent"], 1);
    assert_eq!(json["limit"], 100.0);
    assert_eq!(json["margins"]["max_force_n"]["limit"], 100.0);
    let back: SafetyReport = serde_json::from_value(json).unwrap();
    assert_eq!(back, report);
    let back: SafetyReport = serde_json::to_value(&untripped)
        .and_then(serde_json::from_value)
        .unwrap();
    assert_eq!(back, untripped);
}

#[test]
fn invalid_limits_name_their_key() {
    let bad = [
        Limits {
            max_force_n: f64::NAN,
            ..limits()
        },
        Limits {
            max_dx_step_mm: 0.0,
            ..limits()
        },
        Limits {
            stale_ticks: 1,
            ..limits()
        },
        Limits {
            max_missed_deadlines: 0,
            ..limits()
        },
        Limits {
            hold_s: -1.0,
            ..limits()
        },
    ];
    let keys: Vec<_> = bad.iter().map(|l| l.invalid().unwrap().0).collect();
    assert_eq!(
        keys,
        [
            "max_force_n",
            "max_dx_step_mm",
            "stale_ticks",
            "max_missed_deadlines",
            "hold_s"
        ]
    );
    assert_eq!(Limits::default().invalid(), None);
}

#[test]
fn faults_act_at_the_tick_nearest_their_time() {
    let faults = Faults {
        force_spike: Some(ForceSpike {
            agent: 1,
            at_s: 0.021,
            force_n: 500.0,
        }),
        sensor_freeze: Some(SensorFreeze {
            agent: 2,
            at_s: 0.03,
        }),
        correction_step: Some(CorrectionStep {
            agent: 2,
            at_s: 0.014,
            dx_mm: 9.0,
        }),
    };
    let mut faults = FaultInjector::new(&faults, 100.0);
    let sensed: Vec<[f64; 2]> = (0..5)
        .map(|k| faults.sense(k, [k as f64, -(k as f64)]))
        .collect();
    assert_eq!(
        sensed,
        [
            [0.0, 0.0],
            [1.0, -1.0],
            [500.0, -2.0],
            [3.0, -2.0],
            [4.0, -2.0]
        ]
    );
    let received: Vec<f64> = (0..3).map(|k| faults.receive(k, 1, 1.0)).collect();
    assert_eq!(received, [1.0, 9.0, 9.0]);
    assert_eq!(faults.receive(2, 0, 1.0), 1.0, "agent 1 untouched");
    assert!(FaultInjector::new(&Faults::default(), 100.0).is_empty());
}

#[test]
fn a_sensor_frozen_from_tick_0_repeats_its_first_reading() {
    let faults = Faults {
        sensor_freeze: Some(SensorFreeze {
            agent: 1,
            at_s: 0.0,
        }),
        ..Faults::default()
    };
    let mut faults = FaultInjector::new(&faults, 100.0);
    let sensed: Vec<f64> = (0..3)
        .map(|k| faults.sense(k, [k as f64 + 5.0, 0.0])[0])
        .collect();
    assert_eq!(sensed, [5.0, 5.0, 5.0]);
}

#[test]
fn invalid_faults_name_their_key() {
    let spike = |agent, at_s, force_n| Faults {
        force_spike: Some(ForceSpike {
            agent,
            at_s,
            force_n,
        }),
        ..Faults::default()
    };
    assert_eq!(
        spike(3, 1.0, 1.0).invalid(10.0).unwrap().0,
        "force_spike.agent"
    );
    assert_eq!(
        spike(1, f64::NAN, 1.0).invalid(10.0).unwrap().0,
        "force_spike.at_s"
    );
    let step = Faults {
        correction_step: Some(CorrectionStep {
            agent: 1,
            at_s: 1.0,
            dx_mm: 11.0,
        }),
        ..Faults::default()
    };
    assert_eq!(step.invalid(10.0).unwrap().0, "correction_step.dx_mm");
    assert_eq!(Faults::default().invalid(10.0), None);
}
