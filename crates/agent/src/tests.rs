//! Tests of the learner: SRV update direction, exploration bounds, modes,
//! determinism and bit-exact checkpoints.

use super::*;

fn paper_agent(seed: u64, id: AgentId) -> Agent {
    Agent::for_trial(&AgentParams::default(), seed, id)
}

/// A force signal like the baseline's: 12 |cos| plus a little ripple.
fn force_at(tick: u64) -> f64 {
    let t = tick as f64 * 0.01;
    12.0 * (0.5 * std::f64::consts::PI * t).cos().abs() + 0.3 * (7.0 * t).sin()
}

fn run(agent: &mut Agent, ticks: std::ops::Range<u64>, mode: Mode) -> Vec<AgentOutput> {
    ticks.map(|k| agent.step(force_at(k), mode)).collect()
}

#[test]
fn sigma_stays_within_zero_and_one_mm() {
    let mut agent = paper_agent(3, AgentId::One);
    for out in run(&mut agent, 0..20_000, Mode::Learning) {
        assert!(
            (0.0..=1.0).contains(&out.sigma_mm),
            "sigma {}",
            out.sigma_mm
        );
        assert!((0.0..=1.0).contains(&out.reward_estimate));
        assert!(out.dx_mm.abs() <= agent.params().dx_max_mm);
    }
}

/// Eq. (7): when the reward beats the estimate, `mu` moves towards the action
/// taken; when it falls short, away from it.
#[test]
fn srv_update_moves_mu_towards_rewarded_actions_and_away_from_punished_ones() {
    // Reward 1 at 0 N beats every estimate; reward 0 at 200 N falls short of every one.
    for (force_now, force_next, better) in [(12.0, 0.0, true), (1.0, 200.0, false)] {
        for seed in 0..20 {
            let mut agent = paper_agent(seed, AgentId::One);
            let taken = agent.step(force_now, Mode::Learning);
            let before = agent.control_net().clone();
            let mut probe = before.new_pass();
            let inputs = agent.control_pass.inputs;
            let mu_before = before.forward(inputs, &mut probe);
            let reward_next = reward(force_next);
            assert_ne!(taken.dx_mm, taken.mu_mm, "learning explores");
            agent.step(force_next, Mode::Learning);
            let mu_after = agent.control_net().forward(inputs, &mut probe);
            let towards = (mu_after - mu_before) * (taken.dx_mm - mu_before);
            let rewarded = reward_next > taken.reward_estimate;
            assert_eq!(rewarded, better, "seed {seed}: the test's premise");
            if rewarded {
                assert!(
                    towards > 0.0,
                    "seed {seed}: mu moved away from a rewarded action"
                );
            } else {
                assert!(
                    towards < 0.0,
                    "seed {seed}: mu moved towards a punished action"
                );
            }
        }
    }
}

/// The estimator's update reduces `(r - r_hat)^2` for the same inputs.
#[test]
fn estimator_moves_towards_the_reward() {
    for seed in 0..20 {
        let mut agent = paper_agent(seed, AgentId::Two);
        let first = agent.step(5.0, Mode::Learning);
        let inputs = agent.estimator_pass.inputs;
        let r = reward(5.0);
        agent.step(5.0, Mode::Learning);
        let mut pass = agent.reinforcement_estimator().new_pass();
        let after = agent.reinforcement_estimator().forward(inputs, &mut pass);
        assert!(
            (r - after).abs() < (r - first.reward_estimate).abs(),
            "seed {seed}: {} -> {after}, target {r}",
            first.reward_estimate
        );
    }
}

#[test]
fn off_acts_zero_and_frozen_acts_mu_without_learning() {
    let mut agent = paper_agent(1, AgentId::One);
    let start = agent.clone();
    for out in run(&mut agent, 0..50, Mode::Off) {
        assert_eq!(out.dx_mm, 0.0);
    }
    run(&mut agent, 50..300, Mode::Learning);
    let learned = agent.control_net().clone();
    assert_ne!(&learned, start.control_net(), "learning changed nothing");
    for out in run(&mut agent, 300..400, Mode::Frozen) {
        assert_eq!(out.dx_mm, out.mu_mm.clamp(-10.0, 10.0));
    }
    assert_eq!(agent.control_net(), &learned, "frozen weights moved");
}

#[test]
fn same_seed_same_run_other_seed_or_agent_other_run() {
    let outputs = |seed, id| run(&mut paper_agent(seed, id), 0..500, Mode::Learning);
    assert_eq!(outputs(5, AgentId::One), outputs(5, AgentId::One));
    assert_ne!(outputs(5, AgentId::One), outputs(6, AgentId::One));
    assert_ne!(outputs(5, AgentId::One), outputs(5, AgentId::Two));
}

#[test]
fn delay_line_holds_the_previous_sample() {
    let mut line = TappedDelayLine::default();
    assert_eq!(line.push(3.0), (3.0, 3.0));
    assert_eq!(line.push(4.0), (4.0, 3.0));
    assert_eq!(line.push(-1.0), (-1.0, 4.0));
}

#[test]
fn envelope_cuts_and_counts() {
    let params = AgentParams {
        dx_max_mm: 0.1,
        ..AgentParams::default()
    };
    let mut agent = Agent::for_trial(&params, 2, AgentId::One);
    let outputs: Vec<_> = (0..1000)
        .map(|k| agent.step(force_at(k), Mode::Learning))
        .collect();
    assert!(outputs.iter().all(|o| o.dx_mm.abs() <= 0.1));
    let cut = outputs.iter().filter(|o| o.clipped).count() as u64;
    assert!(cut > 0);
    assert_eq!(agent.envelope_hits(), cut);
}

/// Anti-windup: once `mu` lies beyond the envelope, no update moves it further
/// out in its own direction; without it, some do (so the test can fail).
#[test]
fn anti_windup_never_pushes_mu_further_beyond_the_envelope() {
    let moved_out = |anti_windup: bool| {
        let params = AgentParams {
            dx_max_mm: 1e-9,
            anti_windup,
            ..AgentParams::default()
        };
        let mut outward = 0;
        for seed in 0..40 {
            for next_force in [0.0, 200.0] {
                let mut agent = Agent::for_trial(&params, seed, AgentId::One);
                agent.step(7.0, Mode::Learning);
                let inputs = agent.control_pass.inputs;
                let mut probe = agent.control_net().new_pass();
                let before = agent.control_net().forward(inputs, &mut probe);
                agent.step(next_force, Mode::Learning);
                let after = agent.control_net().forward(inputs, &mut probe);
                if (after - before) * before.signum() > 1e-12 {
                    outward += 1;
                }
            }
        }
        outward
    };
    assert_eq!(moved_out(true), 0);
    assert!(
        moved_out(false) > 10,
        "the premise: plain SRV updates do wind up"
    );
}
