//! The order of a control tick, written once for every loop that runs one:
//! the trial loop ([`crate::run_trial`]), the lanes of a batch, the
//! environments and the plant process of `hmc`.
//!
//! 1. [`TickSequence::enter`]: the plant stands at tick `k`; the object change
//!    that acts at `k` is applied, before anything reads the tick's forces;
//! 2. [`Guard::sense`]: the sensors' readings of the tick (a force fault acts
//!    here), which the agents and the record see; [`TickSequence::modes`]:
//!    the phase of tick `k` and each agent's mode;
//! 3. the agents answer the tick's forces (the caller's business), and
//!    [`Guard::receive`] gives their corrections as the plant receives them;
//! 4. [`Guard::gate`]: the safety check, before the integrator takes the
//!    corrections (0 in the safe hold);
//! 5. [`TickSequence::leave`] (or [`TickSequence::leave_lanes`]): one control
//!    period integrated with the tick's corrections held constant; the plant
//!    then stands at tick `k + 1`. The run ends at [`Guard::end_tick`].

use hmc_agent::Mode;
use hmc_config::{Config, ScheduledObjectChange};
use hmc_lanes::{Lane, Lanes};
use hmc_plant::{ObjectParams, Plant, PlantError};
use hmc_safety::{Check, FaultInjector, Monitor, Sample};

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

/// The safety layer of one trial as the simulated plant takes it: the faults
/// it injects into what it measures and receives, and the safety monitor.
#[derive(Debug, Clone)]
pub struct Guard {
    faults: FaultInjector,
    monitor: Monitor,
}

impl Guard {
    /// The faults and limits of `config`.
    pub fn of(config: &Config) -> Self {
        let rate_hz = config.plant.control_rate_hz;
        Self {
            faults: FaultInjector::new(&config.faults, rate_hz),
            monitor: Monitor::new(&config.safety, rate_hz),
        }
    }

    /// Step 2: the sensors' readings at `tick` of the true forces `forces_n`
    /// (once a tick, in order).
    #[inline]
    pub fn sense(&mut self, tick: u64, forces_n: [f64; 2]) -> [f64; 2] {
        self.faults.sense(tick, forces_n)
    }

    /// Step 3: the corrections `dx_mm` of `tick` as the plant receives them.
    #[inline]
    pub fn receive(&self, tick: u64, dx_mm: [f64; 2]) -> [f64; 2] {
        [0, 1].map(|i| self.faults.receive(tick, i, dx_mm[i]))
    }

    /// Step 4 of a lockstep tick of `plant`, whose sensors read `forces_n`:
    /// the corrections to integrate (`dx_mm`, or 0 in the safe hold, whose
    /// first tick stands the plant's reference still) and the check.
    #[inline]
    pub fn gate(
        &mut self,
        plant: &mut Plant,
        forces_n: [f64; 2],
        dx_mm: [f64; 2],
    ) -> ([f64; 2], Check) {
        let check = self.check(plant.tick(), plant.time_s(), forces_n, dx_mm);
        if check.tripped_now {
            plant.hold_reference();
        }
        (if check.hold { [0.0; 2] } else { dx_mm }, check)
    }

    /// The safety check of a lockstep tick (no deadlines to miss).
    #[inline]
    pub fn check(&mut self, tick: u64, time_s: f64, forces_n: [f64; 2], dx_mm: [f64; 2]) -> Check {
        let sample = Sample {
            forces_n,
            dx_mm,
            missed: [false; 2],
        };
        self.monitor.check(tick, time_s, &sample)
    }

    /// The monitor: its trip and margins.
    pub fn monitor(&self) -> &Monitor {
        &self.monitor
    }

    /// The tick at which a run of `ticks` ends (earlier after a trip).
    pub fn end_tick(&self, ticks: u64) -> u64 {
        self.monitor.end_tick(ticks)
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
