//! `N` agents of `N` trials side by side, one trial per lane: the same SRV
//! unit as [`Agent`], each trial with its own weights and its own generator.

use crate::net::{forward_lanes, update_lanes, LaneNet, Net, INPUTS_WITH_BIAS};
use crate::{Agent, AgentParams, LaneOutput, Mode, PendingAction, Srv, TappedDelayLine};
use hmc_lanes::{Lane, Lanes};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// One net of `N` trials, weights lane by lane, with its last pass.
#[derive(Debug, Clone)]
struct NetBatch<const N: usize> {
    hidden_weights: Vec<Lanes<N>>,
    output_weights: Vec<Lanes<N>>,
    output_unit: crate::OutputUnit,
    inputs: [Lanes<N>; INPUTS_WITH_BIAS],
    hidden: Vec<Lanes<N>>,
}

/// Gathers element `k` of every lane's slice into one [`Lanes`] per element.
fn gather<const N: usize>(slices: &[&[f64]; N]) -> Vec<Lanes<N>> {
    (0..slices[0].len())
        .map(|k| Lanes(std::array::from_fn(|lane| slices[lane][k])))
        .collect()
}

impl<const N: usize> NetBatch<N> {
    fn of(nets: [&Net; N]) -> Self {
        let h = nets[0].hidden_units();
        let mut hidden = vec![Lanes::splat(0.0); h + 1];
        hidden[h] = Lanes::splat(1.0);
        Self {
            hidden_weights: gather(&nets.map(|n| n.hidden_weights().as_slice())),
            output_weights: gather(&nets.map(|n| n.output_weights().as_slice())),
            output_unit: nets[0].output_unit(),
            inputs: [Lanes::splat(0.0); INPUTS_WITH_BIAS],
            hidden,
        }
    }
}

impl<const N: usize> LaneNet<Lanes<N>> for NetBatch<N> {
    #[inline(always)]
    fn forward(&mut self, inputs: [Lanes<N>; INPUTS_WITH_BIAS]) -> Lanes<N> {
        self.inputs = inputs;
        forward_lanes(
            &self.hidden_weights,
            &self.output_weights,
            self.output_unit,
            &self.inputs,
            &mut self.hidden,
        )
    }

    #[inline(always)]
    fn update(
        &mut self,
        delta: Lanes<N>,
        output_rate: f64,
        hidden_rate: f64,
        apply: <Lanes<N> as Lane>::Mask,
    ) {
        update_lanes(
            &mut self.hidden_weights,
            &mut self.output_weights,
            &self.inputs,
            &self.hidden,
            delta,
            output_rate,
            hidden_rate,
            apply,
        );
    }
}

/// The agents of `N` trials (all with the same settings and the same mode at
/// every tick), lane `i` computing exactly what its own [`Agent`] would.
#[derive(Debug, Clone)]
pub struct AgentLanes<const N: usize> {
    params: AgentParams,
    control_net: NetBatch<N>,
    reinforcement_estimator: NetBatch<N>,
    rngs: [ChaCha8Rng; N],
    delay_line: TappedDelayLine<Lanes<N>>,
    pending: Option<PendingAction<Lanes<N>>>,
}

impl<const N: usize> AgentLanes<N> {
    /// Lane `i` continues `agents[i]`, which must be fresh (no tick taken yet)
    /// and share the settings of `agents[0]`.
    pub fn of(agents: [Agent; N]) -> Self {
        Self {
            params: agents[0].params.clone(),
            control_net: NetBatch::of(agents.each_ref().map(|a| &a.control_net)),
            reinforcement_estimator: NetBatch::of(
                agents.each_ref().map(|a| &a.reinforcement_estimator),
            ),
            rngs: agents.map(|a| a.rng),
            delay_line: TappedDelayLine::default(),
            pending: None,
        }
    }

    /// One control tick of every lane (see [`Agent::step`]).
    #[inline(always)]
    pub fn step(&mut self, force_n: Lanes<N>, mode: Mode) -> LaneOutput<Lanes<N>> {
        let rngs = &mut self.rngs;
        Srv {
            params: &self.params,
            control_net: &mut self.control_net,
            reinforcement_estimator: &mut self.reinforcement_estimator,
            delay_line: &mut self.delay_line,
            pending: &mut self.pending,
        }
        .step(force_n, mode, || {
            let mut noise = Lanes([0.0; N]);
            for (value, rng) in noise.0.iter_mut().zip(rngs.iter_mut()) {
                *value = StandardNormal.sample(rng);
            }
            noise
        })
    }
}

impl<L: Lane, T: LaneNet<L>> LaneNet<L> for &mut T {
    #[inline(always)]
    fn forward(&mut self, inputs: [L; INPUTS_WITH_BIAS]) -> L {
        (**self).forward(inputs)
    }
    #[inline(always)]
    fn update(&mut self, delta: L, output_rate: f64, hidden_rate: f64, apply: L::Mask) {
        (**self).update(delta, output_rate, hidden_rate, apply);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::AgentId;

    /// A force for lane `lane` at `tick`: smooth, with bursts past 50 and 100 N.
    fn force(lane: usize, tick: u64) -> f64 {
        let t = tick as f64 * 0.01;
        let burst = if tick % 97 < 5 {
            120.0 * (lane as f64 - 1.5)
        } else {
            0.0
        };
        (3.0 + lane as f64) * (t * (1.0 + 0.3 * lane as f64)).sin() + burst
    }

    fn mode(tick: u64) -> Mode {
        match tick {
            0..40 => Mode::Off,
            40..700 => Mode::Learning,
            700..760 => Mode::Frozen,
            _ => Mode::Learning,
        }
    }

    /// Lane `i` of a batch does bit for bit what agent `i` does alone, through
    /// every mode, envelope cuts and anti-windup, for nets shorter and longer
    /// than eight hidden units (both paths of the dot product).
    fn lanes_match_single_agents(params: AgentParams) {
        let seeds = [3, 4, 5, 6];
        let single = seeds.map(|s| Agent::for_trial(&params, s, AgentId::Two));
        let mut lanes = AgentLanes::of(single.clone());
        let mut single = single;
        let mut clipped = 0;
        for tick in 0..1000 {
            let forces = Lanes(std::array::from_fn(|lane| force(lane, tick)));
            let batch = lanes.step(forces, mode(tick));
            for (lane, agent) in single.iter_mut().enumerate() {
                let one = agent.step(forces.0[lane], mode(tick));
                let bits = |v: f64| v.to_bits();
                let pairs = [
                    (one.dx_mm, batch.dx_mm.0[lane]),
                    (one.mu_mm, batch.mu_mm.0[lane]),
                    (one.sigma_mm, batch.sigma_mm.0[lane]),
                    (one.reward, batch.reward.0[lane]),
                    (one.reward_estimate, batch.reward_estimate.0[lane]),
                ];
                for (k, (a, b)) in pairs.into_iter().enumerate() {
                    assert_eq!(bits(a), bits(b), "tick {tick} lane {lane} field {k}");
                }
                assert_eq!(
                    one.clipped, batch.clipped.0[lane],
                    "tick {tick} lane {lane}"
                );
                clipped += u64::from(one.clipped);
            }
        }
        assert!(
            clipped > 0,
            "no correction was cut: the envelope path is untested"
        );
    }

    #[test]
    fn lanes_match_single_agents_of_three_hidden_units() {
        lanes_match_single_agents(AgentParams {
            hidden_units: 3,
            dx_max_mm: 0.5,
            frozen_exploration: true,
            ..AgentParams::default()
        });
    }

    #[test]
    fn lanes_match_single_agents_of_twelve_hidden_units() {
        lanes_match_single_agents(AgentParams {
            hidden_units: 12,
            dx_max_mm: 1.0,
            input_scale: 0.5,
            ..AgentParams::default()
        });
    }
}
