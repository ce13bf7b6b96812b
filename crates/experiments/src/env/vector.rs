//! Any number of environments in batches of lanes, each reset on its own, and
//! Gymnasium's next-step autoreset over them.

use super::{
    check_actions, End, Episodes, EpisodesState, Helpers, Seat, SeedStream, StateError, StepError,
    Transition,
};
use crate::batch::LANES;
use hmc_config::Config;
use hmc_plant::PlantError;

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

    /// Its members and what rebuilds its episodes.
    fn state(&self) -> (Vec<Option<usize>>, EpisodesState) {
        match self {
            Unit::Batch(episodes, members) => (members.to_vec(), episodes.state()),
            Unit::Alone(episodes, members) => (members.to_vec(), episodes.state()),
        }
    }

    /// The unit of [`Unit::state`]: a batch for [`LANES`] members, alone for one.
    fn replayed(
        config: &Config,
        seats: [Seat; 2],
        members: &[Option<usize>],
        state: &EpisodesState,
    ) -> Result<Self, StateError> {
        if let Ok(members) = <[Option<usize>; LANES]>::try_from(members) {
            let episodes = Episodes::replayed(config, seats, state)?;
            return Ok(Unit::Batch(Box::new(episodes), members));
        }
        match members {
            [member] => Ok(Unit::Alone(
                Box::new(Episodes::replayed(config, seats, state)?),
                [*member],
            )),
            _ => Err(StateError::Inconsistent(format!(
                "a unit of {} lanes: expected {LANES} or 1",
                members.len()
            ))),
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
    /// and not ended: the caller resets ended ones before. With `helpers`,
    /// the calling thread and the helpers share the units. Returns each stepped
    /// environment's transition, in any order.
    pub fn step(
        &mut self,
        actions: &[[f64; 2]],
        skip: &[bool],
        helpers: Option<&Helpers>,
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
        let results: Vec<_> = match helpers {
            Some(helpers) => {
                let work = |share: &mut [Unit]| share.iter_mut().map(&stepped).collect::<Vec<_>>();
                helpers
                    .shares(&mut self.units, &work)
                    .into_iter()
                    .flatten()
                    .collect()
            }
            None => self.units.iter_mut().map(stepped).collect(),
        };
        let mut transitions = Vec::with_capacity(self.len());
        for result in results {
            transitions.extend(result?);
        }
        Ok(transitions)
    }
}

/// What rebuilds a [`VecEnv`] exactly ([`VecEnv::restored`]).
#[derive(Debug, Clone, PartialEq)]
pub struct VecEnvState {
    /// Each unit's members (lane by lane, the environment it serves) and
    /// what rebuilds its episodes.
    pub units: Vec<(Vec<Option<usize>>, EpisodesState)>,
    /// Each environment's seed stream ([`SeedStream::state`]).
    pub streams: Vec<(u64, u128)>,
    /// Each environment whose episode ended at the last step.
    pub pending: Vec<bool>,
}

/// What one environment of a [`VecEnv`] gives for a step.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvStep {
    /// Each agent's observation (agent 1 first).
    pub observations: [[f64; 2]; 2],
    /// Each agent's reward (0 for a reset).
    pub rewards: [f64; 2],
    /// The step's safety cost, as [`Transition::cost`] (0 for a reset).
    pub cost: f64,
    /// Set when the episode ended with this step.
    pub end: Option<End>,
    /// Whether this step reset the environment (its action was not used).
    pub reset: bool,
}

/// [`VecEpisodes`] with the autoreset of Gymnasium's vector environments
/// (next-step mode): the step after an environment's episode ends resets it,
/// ignoring its action, and gives its first observation, reward 0, cost 0,
/// and neither terminated nor truncated (the step that ended gave its own
/// cost and end).
#[derive(Debug, Clone)]
pub struct VecEnv {
    envs: VecEpisodes,
    /// Environments whose episode ended at the last step.
    pending: Vec<bool>,
}

impl From<VecEpisodes> for VecEnv {
    /// The environments of `envs`, with Gymnasium's autoreset from their next step.
    fn from(envs: VecEpisodes) -> Self {
        let pending = vec![false; envs.places.len()];
        Self { envs, pending }
    }
}

impl VecEnv {
    /// What rebuilds it exactly.
    pub fn state(&self) -> VecEnvState {
        VecEnvState {
            units: self.envs.units.iter().map(Unit::state).collect(),
            streams: self.envs.streams.iter().map(SeedStream::state).collect(),
            pending: self.pending.clone(),
        }
    }

    /// The vector of `state` ([`VecEnv::state`]) in `config` with `seats`,
    /// each unit's episodes replayed from their start: bit for bit the vector
    /// it was taken of. A state whose parts do not fit together is refused.
    pub fn restored(
        config: &Config,
        seats: [Seat; 2],
        state: &VecEnvState,
    ) -> Result<Self, StateError> {
        let count = state.streams.len();
        let inconsistent = |what: String| Err(StateError::Inconsistent(what));
        if count == 0 || state.pending.len() != count {
            return inconsistent(format!(
                "{count} seed streams and {} pending flags: expected one of each per \
                 environment, at least one",
                state.pending.len()
            ));
        }
        let mut places = vec![None; count];
        let mut units = Vec::with_capacity(state.units.len());
        for (u, (members, episodes)) in state.units.iter().enumerate() {
            for (lane, member) in members.iter().enumerate() {
                let Some(env) = *member else { continue };
                match places.get_mut(env) {
                    Some(place @ None) => *place = Some((u, lane)),
                    Some(Some(_)) => return inconsistent(format!("environment {env} twice")),
                    None => return inconsistent(format!("environment {env} of {count}")),
                }
            }
            units.push(Unit::replayed(config, seats, members, episodes)?);
        }
        let places = places
            .into_iter()
            .enumerate()
            .map(|(env, place)| {
                place.ok_or_else(|| {
                    StateError::Inconsistent(format!("environment {env} in no unit"))
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            envs: VecEpisodes {
                config: config.clone(),
                seats,
                units,
                places,
                streams: state
                    .streams
                    .iter()
                    .copied()
                    .map(SeedStream::resumed)
                    .collect(),
            },
            pending: state.pending.clone(),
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
        helpers: Option<&Helpers>,
    ) -> Result<Vec<EnvStep>, StepError> {
        let resets: Vec<(usize, Option<u64>)> = (0..self.envs.len())
            .filter(|&env| self.pending[env])
            .map(|env| (env, None))
            .collect();
        // A plant that cannot be built was refused with the configuration.
        if let Err(error) = self.envs.reset(&resets) {
            unreachable!("a validated configuration builds its plant: {error}");
        }
        let transitions = self.envs.step(actions, &self.pending, helpers)?;
        let mut steps: Vec<Option<EnvStep>> = vec![None; self.envs.len()];
        for (env, transition) in transitions {
            steps[env] = Some(EnvStep {
                observations: transition.observations,
                rewards: transition.rewards,
                cost: transition.cost,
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
                    cost: 0.0,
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
