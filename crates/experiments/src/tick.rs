//! The order of a control tick, written once for every loop that runs one:
//! the trial loop ([`crate::run_trial`]), the lanes of a batch, the
//! environments and the plant process of `hmc`.
//!
//! 1. [`TickSequence::enter`]: the plant stands at tick `k`; the object change
//!    that acts at `k` is applied, before anything reads the tick's forces;
//! 2. [`TickSequence::modes`]: the phase of tick `k` and each agent's mode;
//! 3. the agents answer the tick's forces (the caller's business);
//! 4. [`TickSequence::leave`] (or [`TickSequence::leave_lanes`]): one control
//!    period integrated with the tick's corrections held constant; the plant
//!    then stands at tick `k + 1`.

use hmc_agent::Mode;
use hmc_config::{Config, ScheduledObjectChange};
use hmc_lanes::{Lane, Lanes};
use hmc_plant::{ObjectParams, Plant, PlantError};

/// The phase and the agents' modes of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickModes {
    /// The trial's phase (what the tick records).
    pub phase: Mode,
    /// Each agent's mode: the phase's, or off for a switched-off agent.
    pub agents: [Mode; 2],
}

/// The schedule of a trial's ticks: how many, their modes, and the object
/// change that acts at one of them.
#[derive(Debug, Clone, PartialEq)]
pub struct TickSequence {
    ticks: u64,
    object_change: Option<ScheduledObjectChange>,
    /// Each phase's first tick and mode, in the configuration's order (as
    /// `TrialConfig::mode_at_tick` rounds them).
    phases: Vec<(u64, Mode)>,
    /// Which agents are switched off whatever the phase.
    off: [bool; 2],
}

impl TickSequence {
    /// The ticks of the trial of `config`.
    pub fn of(config: &Config) -> Self {
        let rate_hz = config.plant.control_rate_hz;
        let trial = &config.trial;
        Self {
            ticks: trial.ticks(rate_hz),
            object_change: config.scheduled_object_change(),
            phases: trial
                .phases
                .iter()
                .map(|phase| ((phase.start_s * rate_hz).round() as u64, phase.mode))
                .collect(),
            off: hmc_agent::AgentId::BOTH.map(|id| trial.switched_off.contains(&id)),
        }
    }

    /// Ticks of the trial.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// The phase and the agents' modes of tick `tick`.
    #[inline]
    pub fn modes(&self, tick: u64) -> TickModes {
        // The last phase begun by `tick` (as `TrialConfig::mode_at_tick`).
        let phase = self
            .phases
            .iter()
            .rev()
            .find(|(start, _)| *start <= tick)
            .map_or(Mode::Off, |(_, mode)| *mode);
        TickModes {
            phase,
            agents: self.off.map(|off| if off { Mode::Off } else { phase }),
        }
    }

    /// Step 1: enters the tick the plant stands at, applying the object
    /// change that acts at it; the new object, if one did.
    #[inline]
    pub fn enter<L: Lane>(&self, plant: &mut Plant<L>) -> Option<&ObjectParams> {
        let tick = plant.tick();
        let change = self.object_change.as_ref().filter(|c| c.tick == tick)?;
        plant.set_object(&change.object);
        Some(&change.object)
    }

    /// Step 4: integrates one control period of `plant` with the tick's
    /// corrections `dx_mm` held constant.
    #[inline]
    pub fn leave(&self, plant: &mut Plant, dx_mm: [f64; 2]) -> Result<(), PlantError> {
        plant.advance_tick(dx_mm)
    }

    /// Step 4 in lanes: as [`Self::leave`], a lane that leaves its physical
    /// range getting its error in `stopped`.
    #[inline(always)]
    pub fn leave_lanes<const N: usize>(
        &self,
        plant: &mut Plant<Lanes<N>>,
        dx_mm: [Lanes<N>; 2],
        stopped: &mut [Option<PlantError>; N],
    ) {
        plant.advance_tick(dx_mm, stopped);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hmc_config::ObjectChange;

    #[test]
    fn the_object_changes_on_entering_its_tick_only() {
        let mut config = Config::paper();
        config.trial.object_change = Some(ObjectChange {
            at_s: 0.02,
            mass_kg: None,
            stiffness_n_per_m: Some(6004.0),
            damping_n_s_per_m: None,
        });
        let sequence = TickSequence::of(&config);
        let mut plant = Plant::new(&config.plant, config.trajectory.clone()).unwrap();
        let mut changed = Vec::new();
        for _ in 0..4 {
            changed.push(sequence.enter(&mut plant).is_some());
            sequence.leave(&mut plant, [0.0; 2]).unwrap();
        }
        assert_eq!(changed, [false, false, true, false]);
        assert_eq!(sequence.ticks(), 12_000);
    }

    #[test]
    fn modes_follow_the_phases_and_the_switched_off_agents() {
        let mut config = Config::paper();
        config.trial.switched_off = vec![hmc_agent::AgentId::Two];
        let sequence = TickSequence::of(&config);
        let modes = |tick| sequence.modes(tick);
        // The typical trial: off 0-10 s, learning 10-110 s, frozen after.
        assert_eq!(modes(999).phase, Mode::Off);
        assert_eq!(modes(1000).phase, Mode::Learning);
        assert_eq!(modes(1000).agents, [Mode::Learning, Mode::Off]);
        assert_eq!(modes(11_000).phase, Mode::Frozen);
        // The same as the configuration's own reading, tick for tick.
        for tick in (0..12_100).step_by(7) {
            let rate = config.plant.control_rate_hz;
            assert_eq!(modes(tick).phase, config.trial.mode_at_tick(tick, rate));
            assert_eq!(modes(tick).agents, config.trial.modes_at_tick(tick, rate));
        }
    }
}
