//! Tests of the environments: against the trial loop, bit for bit, and the
//! vector's autoreset, seeds and threads.

use super::*;
use crate::{fresh_agents, run_trial};
use hmc_agent::Mode;
use hmc_config::TrialConfig;

/// The learning trial of `seconds` s.
fn learning(seconds: f64) -> Config {
    let mut config = Config::paper();
    config.trial.duration_s = seconds;
    config.trial.metrics_window_s = seconds.min(5.0);
    config.trial.phases = TrialConfig::constant_phases(Mode::Learning);
    config
}

fn with_seed(config: &Config, seed: u64) -> Config {
    let mut config = config.clone();
    config.trial.seed = seed;
    config
}

/// Runs lanes of `episodes` to their end with external agents played by
/// `agents[lane]`; each lane's end.
fn drive<const N: usize>(episodes: &mut Episodes<N>, agents: &mut [[Agent; 2]; N]) -> Vec<End> {
    let config = episodes.config().clone();
    let mut ends: Vec<Option<End>> = vec![None; N];
    let mut observations: [[[f64; 2]; 2]; N] = std::array::from_fn(|l| episodes.observations(l));
    while ends.iter().any(Option::is_none) {
        let modes = config
            .trial
            .modes_at_tick(episodes.tick(), config.plant.control_rate_hz);
        let actions: [[f64; 2]; N] = std::array::from_fn(|lane| {
            std::array::from_fn(|i| {
                agents[lane][i]
                    .step(observations[lane][i][0], modes[i])
                    .dx_mm
            })
        });
        for (lane, t) in episodes.step(&actions).unwrap().into_iter().enumerate() {
            let t = t.expect("no lane ends early here");
            observations[lane] = t.observations;
            ends[lane] = t.end;
        }
    }
    ends.into_iter().flatten().collect()
}

#[test]
fn the_rlnn_in_both_seats_or_driven_from_outside_is_the_trial_bit_for_bit() {
    let config = learning(20.0);
    let seeds = [0, 1, 2, 3, 4, 5, 6, 7];
    let expected: Vec<TrialSummary> = seeds
        .iter()
        .map(|&s| run_trial(&with_seed(&config, s), |_| {}).unwrap())
        .collect();
    // Inside: both seats the RLNN, in 8 lanes and one at a time.
    let mut inside = Episodes::new(&config, [Seat::Rlnn; 2], seeds).unwrap();
    let actions = [[f64::NAN; 2]; LANES]; // ignored: no external seat
    let mut ends = vec![None; LANES];
    while ends.iter().any(Option::is_none) {
        for (lane, t) in inside.step(&actions).unwrap().into_iter().enumerate() {
            if let Some(end) = t.and_then(|t| t.end) {
                ends[lane] = Some(end);
            }
        }
    }
    for (end, want) in ends.into_iter().zip(&expected) {
        assert_eq!(end, Some(End::Truncated(Box::new(want.clone()))));
    }
    // Outside: the caller plays both agents with the one-trial RLNN.
    let mut one = Episodes::new(&config, [Seat::External; 2], [3]).unwrap();
    let mut agents = [fresh_agents(&with_seed(&config, 3))];
    assert_eq!(
        drive(&mut one, &mut agents),
        [End::Truncated(Box::new(expected[3].clone()))]
    );
    assert!(expected[3].metrics.rms_interaction_n < 8.0, "it learned");
    assert_eq!(one.step(&[[0.0; 2]]), Err(StepError::Ended));
}

#[test]
fn a_trial_that_hits_the_envelope_counts_the_same_hits_from_outside() {
    let mut config = learning(20.0);
    config.agent.dx_max_mm = 0.5; // the RLNN's draws are cut often
    let seeds: [u64; 8] = std::array::from_fn(|i| i as u64 + 10);
    let mut episodes = Episodes::new(&config, [Seat::External; 2], seeds).unwrap();
    let mut agents = seeds.map(|s| fresh_agents(&with_seed(&config, s)));
    for (end, seed) in drive(&mut episodes, &mut agents).into_iter().zip(seeds) {
        let want = run_trial(&with_seed(&config, seed), |_| {}).unwrap();
        assert!(want.envelope_hits > 100, "{}", want.envelope_hits);
        assert_eq!(end, End::Truncated(Box::new(want)));
    }
}

#[test]
fn a_refused_action_steps_nothing() {
    let config = learning(1.0);
    let mut episodes = Episodes::new(&config, [Seat::External, Seat::Off], [0]).unwrap();
    let before = episodes.observations(0);
    assert_eq!(
        episodes.step(&[[f64::INFINITY, 0.0]]),
        Err(StepError::NotFinite {
            agent: 1,
            value: f64::INFINITY
        })
    );
    assert_eq!(episodes.tick(), 0);
    // Agent 2 is nobody's: its action is not read.
    let t = episodes.step(&[[1.0, f64::NAN]]).unwrap()[0]
        .clone()
        .unwrap();
    assert_eq!(episodes.tick(), 1);
    assert_eq!(t.observations[0][1], before[0][0]);
    // Out of the envelope: cut to it, and counted.
    let mut config = learning(0.05);
    config.trial.metrics_window_s = 0.05;
    let mut episodes = Episodes::new(&config, [Seat::External, Seat::Off], [0]).unwrap();
    let mut last = None;
    for _ in 0..5 {
        last = episodes.step(&[[25.0, 0.0]]).unwrap()[0]
            .clone()
            .unwrap()
            .end;
    }
    match last {
        Some(End::Truncated(summary)) => assert_eq!(summary.envelope_hits, 5),
        other => panic!("{other:?}"),
    }
}

#[test]
fn the_vector_resets_each_environment_the_step_after_its_end_with_its_next_seed() {
    let config = learning(0.1); // 10 ticks
    let seats = [Seat::External, Seat::Rlnn];
    let count = 11; // a full batch and a short one
    let seeds: Vec<Option<u64>> = (0..count as u64).map(|i| Some(100 + i)).collect();
    let mut vec = VecEnv::from(VecEpisodes::new(&config, seats, count, &seeds).unwrap());
    let actions: Vec<[f64; 2]> = (0..count).map(|i| [i as f64 * 0.1, 0.0]).collect();
    // Environment 4 alone, as a one-environment vector would run it.
    let mut alone = Episodes::new(&config, seats, [104]).unwrap();
    let mut stream = SeedStream::new(104);
    for step in 0..25 {
        let steps = vec.step(&actions, None).unwrap();
        let resets = steps.iter().filter(|s| s.reset).count();
        assert_eq!(
            resets,
            if step == 10 || step == 21 { count } else { 0 },
            "step {step}"
        );
        let s = &steps[4];
        if s.reset {
            alone = Episodes::new(&config, seats, [stream.next(None)]).unwrap();
            assert_eq!(s.observations, alone.observations(0));
            assert_eq!(s.rewards, [0.0; 2]);
        } else {
            let t = alone.step(&[actions[4]]).unwrap()[0].clone().unwrap();
            assert_eq!(
                (s.observations, s.rewards, &s.end),
                (t.observations, t.rewards, &t.end)
            );
            assert_eq!(s.end.is_some(), step == 9 || step == 20, "step {step}");
        }
    }
    assert_eq!(vec.episodes().seed(4), alone.seeds()[0]);
    assert_ne!(vec.episodes().seed(4), vec.episodes().seed(5));
    assert_eq!(vec.episodes().alone(), 0);

    // A reset of one environment mid-episode: it continues alone, and the
    // others of its batch are undisturbed.
    let mut twin = vec.clone();
    let mut mask = vec![false; count];
    mask[4] = true;
    vec.reset(&[], Some(&mask)).unwrap();
    assert_eq!(vec.episodes().alone(), 1);
    let mut fresh = Episodes::new(&config, seats, [vec.episodes().seed(4)]).unwrap();
    for _ in 0..3 {
        let (a, b) = (
            vec.step(&actions, None).unwrap(),
            twin.step(&actions, None).unwrap(),
        );
        let t = fresh.step(&[actions[4]]).unwrap()[0].clone().unwrap();
        assert_eq!(a[4].observations, t.observations);
        for env in (0..count).filter(|&e| e != 4) {
            assert_eq!(a[env], b[env], "environment {env}");
        }
    }
    // Two and three threads: the same steps.
    let (two, three) = (Helpers::new(2).unwrap(), Helpers::new(3).unwrap());
    assert_eq!((two.threads(), three.threads()), (2, 3));
    let mut threaded = vec.clone();
    for step in 0..24 {
        let helpers = if step % 2 == 0 { &two } else { &three };
        assert_eq!(
            vec.step(&actions, None),
            threaded.step(&actions, Some(helpers))
        );
    }
}

#[test]
fn a_vector_restored_from_its_state_steps_on_as_the_original_bit_for_bit() {
    let config = learning(0.2); // 20 ticks
    let seats = [Seat::Rlnn, Seat::External];
    let count = 11;
    let mut vec = VecEnv::from(VecEpisodes::new(&config, seats, count, &[Some(7)]).unwrap());
    let actions = |step: usize| -> Vec<[f64; 2]> {
        (0..count)
            .map(|i| [0.0, ((step * 7 + i * 3) % 13) as f64 - 6.0])
            .collect()
    };
    for step in 0..47 {
        if step == 13 {
            let mut mask = vec![false; count];
            mask[2] = true;
            mask[9] = true;
            vec.reset(&[], Some(&mask)).unwrap();
        }
        vec.step(&actions(step), None).unwrap();
        if step % 9 == 4 {
            let state = vec.state();
            let mut copy = VecEnv::restored(&config, seats, &state).unwrap();
            assert_eq!(copy.state(), state);
            assert_eq!(copy.episodes().alone(), vec.episodes().alone());
            let mut original = vec.clone();
            for later in step + 1..step + 30 {
                let (a, b) = (
                    original.step(&actions(later), None).unwrap(),
                    copy.step(&actions(later), None).unwrap(),
                );
                assert_eq!(a, b, "step {later} of the copy taken at {step}");
            }
        }
    }
    // A state whose parts do not fit is refused, naming what.
    let mut state = vec.state();
    state.pending.pop();
    assert!(VecEnv::restored(&config, seats, &state).is_err());
    let mut state = vec.state();
    state.units[0].0[0] = Some(99);
    let error = VecEnv::restored(&config, seats, &state).unwrap_err();
    assert!(error.to_string().contains("environment 99"), "{error}");
    let mut state = vec.state();
    state.units[0].1.actions.push([0.0; 2]);
    assert!(VecEnv::restored(&config, seats, &state).is_err());
}

#[test]
fn helpers_run_every_share_and_pass_a_panic_on_after_all_ended() {
    let helpers = Helpers::new(3).unwrap();
    for round in 0..200u64 {
        let parts: Vec<u64> = (0..3).map(|i| round * 10 + i).collect();
        assert_eq!(
            helpers.map(parts.clone(), &|x| x * 2),
            parts.iter().map(|x| x * 2).collect::<Vec<_>>()
        );
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        helpers.map(vec![0, 1, 2], &|i| {
            std::thread::sleep(std::time::Duration::from_millis(5 * i));
            done.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            assert!(i != 1, "part 1 fails");
            i
        })
    }));
    assert!(outcome.is_err());
    assert_eq!(
        done.load(std::sync::atomic::Ordering::SeqCst),
        3,
        "every part ended first"
    );
    // Still usable after a panic.
    assert_eq!(helpers.map(vec![1, 2], &|x| x + 1), vec![2, 3]);
}

#[test]
fn helpers_share_every_item_once_in_order_alone_or_shared() {
    let helpers = Helpers::new(2).unwrap();
    // Enough steps for tries of both ways.
    for round in 0..3000u64 {
        let mut items: Vec<u64> = (0..9).map(|i| round * 100 + i).collect();
        let shares = helpers.shares(&mut items, &|share: &mut [u64]| {
            share.iter_mut().for_each(|x| *x *= 2);
            share.to_vec()
        });
        assert!(shares.len() == 1 || shares.len() == 2, "{}", shares.len());
        let flat: Vec<u64> = shares.into_iter().flatten().collect();
        assert_eq!(
            flat,
            (0..9).map(|i| (round * 100 + i) * 2).collect::<Vec<_>>()
        );
        assert_eq!(items, flat);
    }
}

/// Steps `episodes` (no external seat) to every lane's end: each lane's end,
/// the step at which it came, and the costs of its steps.
fn run_out<const N: usize>(episodes: &mut Episodes<N>) -> Vec<(End, u64, Vec<f64>)> {
    let mut out: Vec<Option<(End, u64)>> = vec![None; N];
    let mut costs = vec![Vec::new(); N];
    let actions = [[f64::NAN; 2]; N]; // ignored: no external seat
    while out.iter().any(Option::is_none) {
        let tick = episodes.tick();
        for (lane, t) in episodes.step(&actions).unwrap().into_iter().enumerate() {
            let Some(t) = t else { continue };
            costs[lane].push(t.cost);
            if let Some(end) = t.end {
                out[lane] = Some((end, tick));
            }
        }
    }
    out.into_iter()
        .zip(costs)
        .map(|(o, c)| {
            let (end, tick) = o.unwrap();
            (end, tick, c)
        })
        .collect()
}

#[test]
fn each_fault_trips_the_environment_at_the_tick_of_the_trial_in_process() {
    use hmc_safety::faults::{CorrectionStep, ForceSpike, SensorFreeze};
    let base = learning(3.0);
    let faults = [
        hmc_safety::Faults {
            force_spike: Some(ForceSpike {
                agent: 2,
                at_s: 1.234,
                force_n: 500.0,
            }),
            ..Default::default()
        },
        hmc_safety::Faults {
            sensor_freeze: Some(SensorFreeze {
                agent: 1,
                at_s: 0.8,
            }),
            ..Default::default()
        },
        hmc_safety::Faults {
            correction_step: Some(CorrectionStep {
                agent: 1,
                at_s: 1.5,
                dx_mm: -base.agent.dx_max_mm,
            }),
            ..Default::default()
        },
    ];
    for fault in faults {
        let mut config = base.clone();
        config.faults = fault.clone();
        // The default step limit is the envelope's width, which no correction
        // within it crosses: a tighter one (docs/safety.md).
        config.safety.max_dx_step_mm = 10.0;
        // The trial in process, seed by seed: a correction step trips only a
        // trial whose correction was on the other side of 0 just before.
        let trial = |seed| run_trial(&with_seed(&config, seed), |_| {}).unwrap();
        let (tripping, calm): (Vec<u64>, Vec<u64>) =
            (0..32).partition(|&seed| trial(seed).safety.tripped);
        assert!(tripping.len() >= LANES, "{fault:?}: {tripping:?}");
        let seeds: [u64; LANES] = std::array::from_fn(|i| tripping[i]);
        let expected: Vec<End> = seeds
            .iter()
            .map(|&seed| End::Tripped(trial(seed).safety.trip().unwrap()))
            .collect();
        let check = |(end, tick, costs): &(End, u64, Vec<f64>), want: &End, seed: u64| {
            assert_eq!(end, want, "{fault:?}, seed {seed}");
            let End::Tripped(trip) = want else {
                unreachable!()
            };
            assert_eq!(
                *tick, trip.tick,
                "{fault:?}, seed {seed}: it ends at the trip"
            );
            assert_eq!(costs.len() as u64, trip.tick + 1);
            assert_eq!(costs.last(), Some(&1.0), "{fault:?}, seed {seed}");
            assert!(costs[..costs.len() - 1].iter().all(|&c| c == 0.0));
        };
        // In lanes, and alone.
        let mut lanes = Episodes::new(&config, [Seat::Rlnn; 2], seeds).unwrap();
        for ((got, want), seed) in run_out(&mut lanes).iter().zip(&expected).zip(seeds) {
            check(got, want, seed);
        }
        for (want, seed) in expected.iter().zip(seeds) {
            let mut alone = Episodes::new(&config, [Seat::Rlnn; 2], [seed]).unwrap();
            check(&run_out(&mut alone)[0], want, seed);
        }
        // A trial the fault does not trip runs to its end, as in process.
        if let Some(&seed) = calm.first() {
            let mut alone = Episodes::new(&config, [Seat::Rlnn; 2], [seed]).unwrap();
            let (end, ..) = &run_out(&mut alone)[0];
            assert_eq!(end, &End::Truncated(Box::new(trial(seed))), "seed {seed}");
        }
    }
}
