//! The paper's task as an environment driven from outside, one control tick a
//! step: the loop of [`run_trial_with_agents`](crate::run_trial_with_agents)
//! with the caller in the seat of one agent or both. Each agent observes only
//! its own force sensor, `[F_i(t), F_i(t - dt)]` (N), acts with its correction
//! `dx_i` (mm, cut to the envelope) and earns the reward of eq. (6) for the
//! force its action leads to. An episode is the configured trial and ends
//! truncated after its last tick (or terminated, if the plant leaves its
//! physical range).
//!
//! [`Episodes<N>`] steps `N` episodes of one configuration in SIMD lanes, lane
//! `i` computing the bits its episode alone computes; [`VecEpisodes`] holds any
//! number of environments in such batches and resets each on its own, as the
//! vector environments of Gymnasium do. Pure logic: no I/O, no clock.

use crate::batch::{on_widest_unit, LANES};
use crate::trial::{TickRecord, TrialRecorder, TrialSummary, AGENT_IDS};
use hmc_agent::{reward, Agent, AgentLanes, AgentOutput};
use hmc_config::{Config, ScheduledObjectChange};
use hmc_lanes::{Lane, Lanes};
use hmc_plant::{Plant, PlantError};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Who plays an agent of the task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seat {
    /// The caller: its action arrives with each step.
    External,
    /// The paper's RLNN, seeded by the episode's seed, following the
    /// configuration's phases.
    Rlnn,
    /// Nobody: `dx = 0` (the baseline controller).
    Off,
}

/// Why a step was refused (nothing was stepped).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    /// An action is NaN or infinite.
    #[error("the action of agent_{agent} is {value}: expected a finite correction in mm")]
    NotFinite {
        /// The agent (1 or 2).
        agent: u8,
        /// The value given.
        value: f64,
    },
    /// The episode has ended: it must be reset first.
    #[error("the episode has ended: reset it before stepping again")]
    Ended,
}

/// How an episode ended.
#[derive(Debug, Clone, PartialEq)]
pub enum End {
    /// Its last tick was taken: the trial's figures.
    Truncated(TrialSummary),
    /// The plant left its physical range.
    Terminated(PlantError),
}

/// What one lane's step gives.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// Each agent's observation of the new tick, `[F_i(t), F_i(t - dt)]` (N).
    pub observations: [[f64; 2]; 2],
    /// Each agent's reward, eq. (6) of its force at the new tick.
    pub rewards: [f64; 2],
    /// Set when the episode ended with this step.
    pub end: Option<End>,
}

/// The seeds of one environment's episodes: the seed given to a reset, else
/// the next draw of a stream (ChaCha8 seeded with the last seed given; the
/// configuration's seed before any was given), below 2^63. One environment alone and the
/// same environment in a vector take the same seeds.
#[derive(Debug, Clone)]
pub struct SeedStream {
    stream: ChaCha8Rng,
}

impl SeedStream {
    /// A stream that starts from `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            stream: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The seed of the next episode: `given`, which restarts the stream, or
    /// the stream's next draw.
    pub fn next(&mut self, given: Option<u64>) -> u64 {
        match given {
            Some(seed) => {
                *self = Self::new(seed);
                seed
            }
            // Below 2^63: a draw fits numpy's default integer (Gymnasium's infos).
            None => self.stream.next_u64() >> 1,
        }
    }
}

/// `N` episodes of one configuration in lanes, all at the same tick.
#[derive(Debug, Clone)]
pub struct Episodes<const N: usize> {
    config: Config,
    seats: [Seat; 2],
    seeds: [u64; N],
    plant: Plant<Lanes<N>>,
    /// The RLNNs of the RLNN seats.
    rlnns: [Option<AgentLanes<N>>; 2],
    recorders: [TrialRecorder; N],
    /// Lanes whose episode ended, and how.
    ended: [Option<End>; N],
    /// Forces `[F1, F2]` of the tick before the current one, per lane.
    previous: [Lanes<N>; 2],
    ticks: u64,
    object_change: Option<ScheduledObjectChange>,
}

impl<const N: usize> Episodes<N> {
    /// Fresh episodes of `config` with `seeds`, the seats as given. The plant's
    /// settings were validated with the configuration, so it always builds.
    pub fn new(config: &Config, seats: [Seat; 2], seeds: [u64; N]) -> Result<Self, PlantError> {
        let mut plant = Plant::<Lanes<N>>::lanes(&config.plant, config.trajectory.clone())?;
        if let Some(table) = crate::batch::path_table(config) {
            plant = plant.with_path_table(table);
        }
        let rlnns = std::array::from_fn(|i| {
            (seats[i] == Seat::Rlnn).then(|| {
                AgentLanes::of(
                    seeds.map(|seed| Agent::for_trial(&config.agent, seed, AGENT_IDS[i])),
                )
            })
        });
        let mut episodes = Self {
            seats,
            seeds,
            rlnns,
            recorders: seeds.map(|seed| TrialRecorder::new(config, seed)),
            ended: std::array::from_fn(|_| None),
            previous: [Lanes([0.0; N]); 2],
            ticks: config.trial.ticks(config.plant.control_rate_hz),
            object_change: config.scheduled_object_change(),
            config: config.clone(),
            plant,
        };
        episodes.change_object();
        // The first reading is its own predecessor (the agents' delay line).
        episodes.previous = episodes.plant.lane_observer().0;
        Ok(episodes)
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Each lane's seed.
    pub fn seeds(&self) -> [u64; N] {
        self.seeds
    }

    /// The current control tick.
    pub fn tick(&self) -> u64 {
        self.plant.tick()
    }

    /// Lane `lane`'s observations of the current tick (agent 1 first).
    pub fn observations(&self, lane: usize) -> [[f64; 2]; 2] {
        let now = self.plant.lane_observer().0;
        std::array::from_fn(|i| [now[i].lane(lane), self.previous[i].lane(lane)])
    }

    /// Applies the configuration's object change if it acts at the current tick.
    fn change_object(&mut self) {
        let tick = self.plant.tick();
        if let Some(change) = self.object_change.as_ref().filter(|c| c.tick == tick) {
            self.plant.set_object(&change.object);
        }
    }

    /// One control tick of every lane not ended: `actions[lane]` are the
    /// corrections (mm) of the external seats (ignored for the others).
    /// Refused, with nothing stepped, if an external action is not finite or
    /// every lane has ended. Ended lanes give `None`.
    pub fn step(&mut self, actions: &[[f64; 2]; N]) -> Result<[Option<Transition>; N], StepError> {
        if self.ended.iter().all(Option::is_some) {
            return Err(StepError::Ended);
        }
        for (action, ended) in actions.iter().zip(&self.ended) {
            if ended.is_none() {
                check_actions(self.seats, action)?;
            }
        }
        Ok(if N == LANES {
            on_widest_unit(
                #[inline(always)]
                || self.tick_lanes(actions),
            )
        } else {
            self.tick_lanes(actions)
        })
    }

    /// [`Episodes::step`] after the checks.
    #[inline(always)]
    fn tick_lanes(&mut self, actions: &[[f64; 2]; N]) -> [Option<Transition>; N] {
        let rate = self.config.plant.control_rate_hz;
        let tick = self.plant.tick();
        let mode = self.config.trial.mode_at_tick(tick, rate);
        let modes = self.config.trial.modes_at_tick(tick, rate);
        let limit = self.config.agent.dx_max_mm;
        let (forces, outputs) = {
            let (forces, observe) = self.plant.lane_observer();
            let outputs: [[AgentOutput; 2]; N] = {
                let lane_outputs: [Option<_>; 2] = std::array::from_fn(|i| {
                    self.rlnns[i]
                        .as_mut()
                        .map(|rlnn| rlnn.step(forces[i], modes[i]))
                });
                std::array::from_fn(|lane| {
                    std::array::from_fn(|i| match (self.seats[i], &lane_outputs[i]) {
                        (Seat::Rlnn, Some(out)) => out.lane(lane),
                        (Seat::External, _) => {
                            external(actions[lane][i], forces[i].lane(lane), limit)
                        }
                        _ => AgentOutput {
                            reward: reward(forces[i].lane(lane)),
                            ..AgentOutput::default()
                        },
                    })
                })
            };
            for (lane, recorder) in self.recorders.iter_mut().enumerate() {
                if self.ended[lane].is_none() {
                    recorder.record(&TickRecord {
                        observation: observe(lane),
                        mode,
                        agents: outputs[lane],
                    });
                }
            }
            (forces, outputs)
        };
        let dx: [Lanes<N>; 2] =
            std::array::from_fn(|i| Lanes(std::array::from_fn(|lane| outputs[lane][i].dx_mm)));
        let mut stopped: [Option<PlantError>; N] = std::array::from_fn(|_| None);
        self.plant.advance_tick(dx, &mut stopped);
        self.previous = forces;
        self.change_object();
        let now = self.plant.lane_observer().0;
        let last = self.plant.tick() >= self.ticks;
        std::array::from_fn(|lane| {
            if self.ended[lane].is_some() {
                return None;
            }
            let end = match stopped[lane].take() {
                Some(error) => Some(End::Terminated(error)),
                None => last.then(|| {
                    End::Truncated(
                        self.recorders[lane].finish(self.plant.lane_end_stop_steps(lane)),
                    )
                }),
            };
            self.ended[lane] = end.clone();
            Some(Transition {
                observations: std::array::from_fn(|i| [now[i].lane(lane), forces[i].lane(lane)]),
                rewards: std::array::from_fn(|i| reward(now[i].lane(lane))),
                end,
            })
        })
    }
}

/// Refuses a non-finite action of an external seat.
fn check_actions(seats: [Seat; 2], actions: &[f64; 2]) -> Result<(), StepError> {
    for ((seat, value), id) in seats.iter().zip(actions).zip(AGENT_IDS) {
        if *seat == Seat::External && !value.is_finite() {
            return Err(StepError::NotFinite {
                agent: id.number(),
                value: *value,
            });
        }
    }
    Ok(())
}

/// What an external agent did: its action cut to the envelope `[-limit, limit]`,
/// counted as an envelope hit when it lies on or beyond it (an RLNN's action
/// lies on it exactly when its drawn correction was cut).
#[inline(always)]
fn external(action_mm: f64, force_n: f64, limit: f64) -> AgentOutput {
    AgentOutput {
        dx_mm: action_mm.clamp(-limit, limit),
        reward: reward(force_n),
        clipped: action_mm.abs() >= limit,
        ..AgentOutput::default()
    }
}

/// A group of environments that share a tick: [`LANES`] episodes in lanes, or
/// one environment reset out of step with its batch, on its own.
#[derive(Debug, Clone)]
enum Unit {
    /// Lane `i` serves environment `members[i]` (`None`: a copy that pads the
    /// batch, or an environment that left it).
    Batch(Box<Episodes<LANES>>, [Option<usize>; LANES]),
    /// One episode: environment `members[0]`.
    Alone(Box<Episodes<1>>, [Option<usize>; 1]),
}

impl Unit {
    /// Lane by lane, the environment it serves.
    fn members(&self) -> &[Option<usize>] {
        match self {
            Unit::Batch(_, members) => members,
            Unit::Alone(_, members) => members,
        }
    }

    /// Whether every lane's episode has ended.
    fn all_ended(&self) -> bool {
        match self {
            Unit::Batch(episodes, _) => episodes.ended.iter().all(Option::is_some),
            Unit::Alone(episodes, _) => episodes.ended.iter().all(Option::is_some),
        }
    }

    /// Steps the unit if it serves anyone; each served environment's transition.
    fn step(&mut self, actions: &[[f64; 2]]) -> Result<Vec<(usize, Transition)>, StepError> {
        fn run<const N: usize>(
            episodes: &mut Episodes<N>,
            members: &[Option<usize>; N],
            actions: &[[f64; 2]],
        ) -> Result<Vec<(usize, Transition)>, StepError> {
            if members.iter().all(Option::is_none) {
                return Ok(Vec::new());
            }
            let lanes = members.map(|m| m.map_or([0.0; 2], |env| actions[env]));
            let transitions = episodes.step(&lanes)?;
            Ok(members
                .iter()
                .zip(transitions)
                .filter_map(|(m, t)| Some(((*m)?, t?)))
                .collect())
        }
        match self {
            Unit::Batch(episodes, members) => run(episodes, members, actions),
            Unit::Alone(episodes, members) => run(episodes, members, actions),
        }
    }
}

/// Any number of environments of one configuration, stepped together in
/// batches of [`LANES`] that share a tick. Each environment is reset on its
/// own: one reset while the rest of its batch runs on continues alone, at
/// the cost of a batch lane.
#[derive(Debug, Clone)]
pub struct VecEpisodes {
    config: Config,
    seats: [Seat; 2],
    units: Vec<Unit>,
    /// Environment `i` is lane `places[i].1` of unit `places[i].0`.
    places: Vec<(usize, usize)>,
    streams: Vec<SeedStream>,
}

impl VecEpisodes {
    /// `count` environments of `config`, the seats as given, started with
    /// `seeds[i]` for environment `i` (`None`: its stream's next seed).
    pub fn new(
        config: &Config,
        seats: [Seat; 2],
        count: usize,
        seeds: &[Option<u64>],
    ) -> Result<Self, PlantError> {
        let mut envs = Self {
            config: config.clone(),
            seats,
            units: Vec::new(),
            places: Vec::new(),
            streams: vec![SeedStream::new(config.trial.seed); count],
        };
        envs.reset_all(seeds)?;
        Ok(envs)
    }

    /// How many environments.
    pub fn len(&self) -> usize {
        self.streams.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.streams.is_empty()
    }

    /// Resets every environment, all in batches again (`seeds[i]` for
    /// environment `i`; `None` or missing: its stream's next seed).
    pub fn reset_all(&mut self, seeds: &[Option<u64>]) -> Result<(), PlantError> {
        let seeds: Vec<u64> = (0..self.len())
            .map(|i| self.streams[i].next(seeds.get(i).copied().flatten()))
            .collect();
        self.units.clear();
        self.places.clear();
        for chunk in seeds.chunks(LANES) {
            let first = self.places.len();
            let members = std::array::from_fn(|lane| (lane < chunk.len()).then_some(first + lane));
            // A short last batch is padded with copies of its last seed.
            let lanes = std::array::from_fn(|lane| chunk[lane.min(chunk.len() - 1)]);
            let episodes = Episodes::new(&self.config, self.seats, lanes)?;
            self.places
                .extend((0..chunk.len()).map(|lane| (self.units.len(), lane)));
            self.units.push(Unit::Batch(Box::new(episodes), members));
        }
        Ok(())
    }

    /// Resets the environments `envs` (each with its seed, `None` for its
    /// stream's next): a batch all of whose environments are among them
    /// starts again as a batch, the others each alone.
    pub fn reset(&mut self, envs: &[(usize, Option<u64>)]) -> Result<(), PlantError> {
        let mut new_seed = vec![None; self.len()];
        for &(env, seed) in envs {
            new_seed[env] = Some(self.streams[env].next(seed));
        }
        for u in 0..self.units.len() {
            let Unit::Batch(episodes, members) = &mut self.units[u] else {
                continue;
            };
            let live: Vec<usize> = members.iter().flatten().copied().collect();
            if live.is_empty() || live.iter().any(|&env| new_seed[env].is_none()) {
                continue;
            }
            let pad = new_seed[live[0]].unwrap_or_default();
            let lanes = members.map(|m| m.and_then(|env| new_seed[env]).unwrap_or(pad));
            **episodes = Episodes::new(&self.config, self.seats, lanes)?;
            for env in live {
                new_seed[env] = None;
            }
        }
        for (env, seed) in new_seed.into_iter().enumerate() {
            let Some(seed) = seed else { continue };
            let episode = Episodes::new(&self.config, self.seats, [seed])?;
            let (u, lane) = self.places[env];
            match &mut self.units[u] {
                Unit::Alone(old, _) => **old = episode,
                Unit::Batch(_, members) => {
                    members[lane] = None;
                    self.places[env] = (self.units.len(), 0);
                    self.units.push(Unit::Alone(Box::new(episode), [Some(env)]));
                }
            }
        }
        Ok(())
    }

    /// Environment `env`'s observations of its current tick (agent 1 first).
    pub fn observations(&self, env: usize) -> [[f64; 2]; 2] {
        let (u, lane) = self.places[env];
        match &self.units[u] {
            Unit::Batch(episodes, _) => episodes.observations(lane),
            Unit::Alone(episode, _) => episode.observations(lane),
        }
    }

    /// Environment `env`'s current seed.
    pub fn seed(&self, env: usize) -> u64 {
        let (u, lane) = self.places[env];
        match &self.units[u] {
            Unit::Batch(episodes, _) => episodes.seeds()[lane],
            Unit::Alone(episode, _) => episode.seeds()[lane],
        }
    }

    /// How many environments run alone (reset out of step with their batch).
    pub fn alone(&self) -> usize {
        self.units
            .iter()
            .filter(|u| matches!(u, Unit::Alone(..)))
            .count()
    }

    /// One control tick of the environments `envs` (those not ended), with
    /// `actions[env]` for environment `env` (the external seats' corrections,
    /// mm). Every environment of a unit that is stepped must be in `envs`
    /// and not ended: the caller resets ended ones before. On `pool`, the
    /// units are stepped in parallel. Returns each stepped environment's
    /// transition, in any order.
    pub fn step(
        &mut self,
        actions: &[[f64; 2]],
        skip: &[bool],
        pool: Option<&rayon::ThreadPool>,
    ) -> Result<Vec<(usize, Transition)>, StepError> {
        assert_eq!(actions.len(), self.len(), "one action pair per environment");
        // Refused before anything is stepped, so that a refusal changes nothing.
        for unit in &self.units {
            let members: Vec<usize> = unit.members().iter().flatten().copied().collect();
            if members.is_empty() || members.iter().any(|&env| skip[env]) {
                continue;
            }
            if unit.all_ended() {
                return Err(StepError::Ended);
            }
            for env in members {
                check_actions(self.seats, &actions[env])?;
            }
        }
        let stepped = |unit: &mut Unit| {
            if unit.members().iter().flatten().any(|&env| skip[env]) {
                Ok(Vec::new())
            } else {
                unit.step(actions)
            }
        };
        let results: Vec<_> = match pool {
            Some(pool) => pool.install(|| {
                use rayon::prelude::*;
                self.units.par_iter_mut().map(stepped).collect()
            }),
            None => self.units.iter_mut().map(stepped).collect(),
        };
        let mut transitions = Vec::with_capacity(self.len());
        for result in results {
            transitions.extend(result?);
        }
        Ok(transitions)
    }
}

/// What one environment of a [`VecEnv`] gives for a step.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvStep {
    /// Each agent's observation (agent 1 first).
    pub observations: [[f64; 2]; 2],
    /// Each agent's reward (0 for a reset).
    pub rewards: [f64; 2],
    /// Set when the episode ended with this step.
    pub end: Option<End>,
    /// Whether this step reset the environment (its action was not used).
    pub reset: bool,
}

/// [`VecEpisodes`] with the autoreset of Gymnasium's vector environments
/// (next-step mode): the step after an environment's episode ends resets it,
/// ignoring its action, and gives its first observation, reward 0, and
/// neither terminated nor truncated.
#[derive(Debug, Clone)]
pub struct VecEnv {
    envs: VecEpisodes,
    /// Environments whose episode ended at the last step.
    pending: Vec<bool>,
}

impl VecEnv {
    /// `count` environments, reset with `seeds` (see [`VecEpisodes::new`]).
    pub fn new(
        config: &Config,
        seats: [Seat; 2],
        count: usize,
        seeds: &[Option<u64>],
    ) -> Result<Self, PlantError> {
        Ok(Self {
            envs: VecEpisodes::new(config, seats, count, seeds)?,
            pending: vec![false; count],
        })
    }

    /// The environments.
    pub fn episodes(&self) -> &VecEpisodes {
        &self.envs
    }

    /// Resets every environment, or those of `mask` (see [`VecEpisodes::reset`]).
    pub fn reset(
        &mut self,
        seeds: &[Option<u64>],
        mask: Option<&[bool]>,
    ) -> Result<(), PlantError> {
        match mask {
            None => {
                self.envs.reset_all(seeds)?;
                self.pending.fill(false);
            }
            Some(mask) => {
                let envs: Vec<(usize, Option<u64>)> = (0..self.envs.len())
                    .filter(|&env| mask.get(env).copied().unwrap_or(false))
                    .map(|env| (env, seeds.get(env).copied().flatten()))
                    .collect();
                self.envs.reset(&envs)?;
                for (env, _) in envs {
                    self.pending[env] = false;
                }
            }
        }
        Ok(())
    }

    /// One step of every environment (`actions[env]` for environment `env`).
    pub fn step(
        &mut self,
        actions: &[[f64; 2]],
        pool: Option<&rayon::ThreadPool>,
    ) -> Result<Vec<EnvStep>, StepError> {
        let resets: Vec<(usize, Option<u64>)> = (0..self.envs.len())
            .filter(|&env| self.pending[env])
            .map(|env| (env, None))
            .collect();
        // A plant that cannot be built was refused with the configuration.
        if let Err(error) = self.envs.reset(&resets) {
            unreachable!("a validated configuration builds its plant: {error}");
        }
        let transitions = self.envs.step(actions, &self.pending, pool)?;
        let mut steps: Vec<Option<EnvStep>> = vec![None; self.envs.len()];
        for (env, transition) in transitions {
            steps[env] = Some(EnvStep {
                observations: transition.observations,
                rewards: transition.rewards,
                end: transition.end,
                reset: false,
            });
        }
        let steps: Vec<EnvStep> = steps
            .into_iter()
            .enumerate()
            .map(|(env, step)| {
                step.unwrap_or_else(|| EnvStep {
                    observations: self.envs.observations(env),
                    rewards: [0.0; 2],
                    end: None,
                    reset: self.pending[env],
                })
            })
            .collect();
        for (pending, step) in self.pending.iter_mut().zip(&steps) {
            *pending = step.end.is_some();
        }
        Ok(steps)
    }
}

#[cfg(test)]
mod tests {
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
        let mut observations: [[[f64; 2]; 2]; N] =
            std::array::from_fn(|l| episodes.observations(l));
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
            assert_eq!(end, Some(End::Truncated(want.clone())));
        }
        // Outside: the caller plays both agents with the one-trial RLNN.
        let mut one = Episodes::new(&config, [Seat::External; 2], [3]).unwrap();
        let mut agents = [fresh_agents(&with_seed(&config, 3))];
        assert_eq!(
            drive(&mut one, &mut agents),
            [End::Truncated(expected[3].clone())]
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
            assert_eq!(end, End::Truncated(want));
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
        let mut vec = VecEnv::new(&config, seats, count, &seeds).unwrap();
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
        // Two threads: the same steps.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let mut threaded = vec.clone();
        for _ in 0..12 {
            assert_eq!(
                vec.step(&actions, None),
                threaded.step(&actions, Some(&pool))
            );
        }
    }
}
