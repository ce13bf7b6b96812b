"""The Gymnasium and PettingZoo classes over the native engine (``_native``)."""

import json

import numpy as np
from gymnasium import Env, spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from pettingzoo import ParallelEnv

from hmc_gym._native import Trial, VecTrials

#: The agents, in actuator order.
AGENTS = ("agent_1", "agent_2")


def _observation_space():
    """``[F_i(t), F_i(t - dt)]`` in N."""
    return spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)


def _action_space(dx_max_mm):
    """``dx_i`` in mm, within the envelope."""
    return spaces.Box(-dx_max_mm, dx_max_mm, shape=(1,), dtype=np.float64)


def _action(who, value):
    """One agent's action as a float; a clear error for a wrong shape or type
    (NaN and infinities are refused by the engine)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise TypeError(f"the action of {who} is {value!r}: expected a number (dx in mm)") from error
    if array.size != 1 or array.ndim > 1:
        raise ValueError(
            f"the action of {who} has shape {array.shape}: expected shape (1,) (dx in mm)"
        )
    return float(array.reshape(()))


def _seed(seed):
    """A seed as the engine takes it: None or a non-negative int below 2**64."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed={seed!r}: expected an int or None")
    if not 0 <= int(seed) < 2**64:
        raise ValueError(f"seed={seed}: expected 0 <= seed < 2**64")
    return int(seed)


def _end_info(kind, payload):
    """The info of an episode's last step: the trial's figures (as ``hmc
    simulate --json`` prints them), the safety stop under ``"safety"`` (its
    cause, agent, tick, time_s, value, limit and from), or the plant's error."""
    if kind == "truncated":
        return json.loads(payload)
    if kind == "tripped":
        return {"safety": json.loads(payload)}
    return {"error": payload}


#: The fields of a trip.
TRIP_FIELDS = ("cause", "agent", "tick", "time_s", "value", "limit", "from")


#: The info of a reset: no step taken, no cost.
_RESET_INFO = {"cost": 0.0}


def _render_mode(render_mode, modes):
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode={render_mode!r}: expected None or one of {modes}")
    return render_mode


class HmcParallelEnv(ParallelEnv):
    """Both agents of the paper's task, each seeing only its own force sensor
    (PettingZoo's parallel API). ``reset(seed=S)`` starts the trial of ``hmc
    simulate --seed S``; the last step's ``infos[agent]`` hold the trial's
    figures, the fields of ``hmc simulate --json``. A trip of the safety layer
    terminates both agents, ``infos[agent]["safety"]`` naming its cause; every
    step's ``infos[agent]["cost"]`` is 1.0 when the step crossed a limit of
    ``[safety]`` (else 0.0), the same for both agents."""

    metadata = {"name": "hmc_coordination_v0", "render_modes": ["ansi"], "is_parallelizable": True}

    def __init__(self, config=None, set=None, render_mode=None):
        self.render_mode = _render_mode(render_mode, self.metadata["render_modes"])
        self._trial = Trial(config, set)
        self.possible_agents = list(AGENTS)
        self.agents = []
        self._observation_spaces = {a: _observation_space() for a in AGENTS}
        self._action_spaces = {a: _action_space(self._trial.dx_max_mm) for a in AGENTS}

    def observation_space(self, agent):
        return self._observation_spaces[agent]

    def action_space(self, agent):
        return self._action_spaces[agent]

    def reset(self, seed=None, options=None):
        first, second = self._trial.reset(_seed(seed))
        self.agents = list(AGENTS)
        observations = {"agent_1": np.array(first), "agent_2": np.array(second)}
        return observations, {a: dict(_RESET_INFO) for a in AGENTS}

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset() first")
        result, end = self._trial.step_agents(actions, _action)
        if end is None:
            return result
        observations, rewards, terminated, truncated, infos = result
        self.agents = []
        info = _end_info(*end)
        return observations, rewards, terminated, truncated, {a: {**info, **infos[a]} for a in AGENTS}

    def render(self):
        if self.render_mode != "ansi" or not self.agents:
            return None
        (f_1, _), (f_2, _) = self._trial.observations()
        return f"tick {self._trial.tick}: F1 {f_1:+.3f} N, F2 {f_2:+.3f} N"

    def close(self):
        pass


def parallel_env(config=None, set=None, render_mode=None):
    """The PettingZoo ``ParallelEnv`` of the paper's task."""
    return HmcParallelEnv(config=config, set=set, render_mode=render_mode)


def _seats(agent, other):
    if agent not in (1, 2):
        raise ValueError(f"agent={agent!r}: expected 1 or 2")
    if other not in ("rlnn", "off"):
        raise ValueError(f'other={other!r}: expected "rlnn" (the paper\'s learner) or "off" (dx = 0)')
    return ("external", other) if agent == 1 else (other, "external")


class AgentEnv(Env):
    """One agent of the paper's task for a Gymnasium learner; the other agent
    is the paper's RLNN (``other="rlnn"``, seeded by the episode's seed) or
    off (``"off"``: ``dx = 0``). Every step's ``info["cost"]`` is 1.0 when the
    step crossed a limit of ``[safety]`` (else 0.0); a trip terminates the
    episode, ``info["safety"]`` naming its cause."""

    metadata = {"render_modes": ["ansi"], "render_fps": 100}

    def __init__(self, agent=2, other="rlnn", config=None, set=None, render_mode=None):
        self.render_mode = _render_mode(render_mode, self.metadata["render_modes"])
        self._trial = Trial(config, set, *_seats(agent, other))
        self._index = agent - 1
        self.observation_space = _observation_space()
        self.action_space = _action_space(self._trial.dx_max_mm)
        self._who = AGENTS[self._index]
        self._observation = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        observation = np.array(self._trial.reset(_seed(seed))[self._index])
        self._observation = observation
        return observation, dict(_RESET_INFO)

    def step(self, action):
        dx = _action(self._who, action)
        pair = (dx, 0.0) if self._index == 0 else (0.0, dx)
        observations, rewards, cost, end = self._trial.step(*pair)
        observation = np.array(observations[self._index])
        self._observation = observation
        if end is None:
            return observation, rewards[self._index], False, False, {"cost": cost}
        kind, payload = end
        info = _end_info(kind, payload)
        info["cost"] = cost
        return observation, rewards[self._index], kind != "truncated", kind == "truncated", info

    def render(self):
        if self.render_mode != "ansi" or self._observation is None:
            return None
        return f"tick {self._trial.tick}: F{self._index + 1} {self._observation[0]:+.3f} N"


class AgentVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`AgentEnv` stepped together in the
    project's SIMD lanes (arrays in, arrays out), with Gymnasium's next-step
    autoreset; ``threads=2`` steps the batches on both cores. Each
    sub-environment keeps its own seeds: ``reset(seed=S)`` gives environment
    ``i`` the seed ``S + i``, later episodes the next seeds of its own stream,
    as the same environment alone would take them. ``infos["cost"]`` holds
    every environment's cost of the step (0.0 for one the step reset), and a
    trip terminates its environment, ``infos["safety"]`` naming its cause."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs, agent=2, other="rlnn", config=None, set=None, threads=1, render_mode=None):
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: the vector environment does not render")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r}: expected a whole number >= 1")
        _seats(agent, other)
        self._vec = VecTrials(int(num_envs), agent, other, config, set, threads)
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.single_observation_space = _observation_space()
        self.single_action_space = _action_space(self._vec.dx_max_mm)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (list, tuple)):
            if len(seed) != n:
                raise ValueError(f"{len(seed)} seeds for {n} environments")
            seeds = [_seed(s) for s in seed]
        else:
            first = _seed(seed)
            if first + n > 2**64:
                raise ValueError(f"seed={seed}: seed + num_envs must stay below 2**64")
            seeds = [first + i for i in range(n)]
        mask = None
        if options is not None and "reset_mask" in options:
            mask = options["reset_mask"]
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
                raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape ({n},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must have at least one True value")
            mask = mask.tolist()
        observations = self._vec.reset(seeds, mask)
        every = np.ones(n, dtype=np.bool_) if mask is None else np.array(mask, dtype=np.bool_)
        return observations, {"cost": np.zeros(n), "_cost": every}

    def step(self, actions):
        n = self.num_envs
        array = np.ascontiguousarray(actions, dtype=np.float64)
        if array.shape == (n, 1):
            array = array.reshape(n)
        elif array.shape != (n,):
            raise ValueError(f"actions of shape {array.shape}: expected ({n}, 1) or ({n},) (dx in mm)")
        if not np.isfinite(array).all():
            bad = int(np.flatnonzero(~np.isfinite(array))[0])
            raise ValueError(f"the action of environment {bad} is {array[bad]}: expected a finite dx in mm")
        (observations, rewards, terminated, truncated, costs), ended, trips = self._vec.step(array)
        infos = {"cost": costs, "_cost": np.ones(n, dtype=np.bool_)}
        if ended:
            for env, (kind, payload) in ended:
                infos = self._add_info(infos, _end_info(kind, payload), env)
        if trips is not None:
            safety, tripped = trips
            if "safety" in infos:
                # Beside truncations' safety records, trip by trip after them:
                # a trip's agent (an int) after their null agent, which an int
                # array cannot hold.
                for env in np.flatnonzero(tripped):
                    trip = {name: safety[name][env : env + 1].tolist()[0] for name in TRIP_FIELDS}
                    infos = self._add_info(infos, {"safety": trip}, int(env))
            else:
                infos["safety"], infos["_safety"] = safety, tripped
        return observations, rewards, terminated, truncated, infos

    @property
    def seeds(self):
        """Each environment's current seed."""
        return self._vec.seeds()
