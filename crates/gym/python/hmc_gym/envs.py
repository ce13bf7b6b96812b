"""The Gymnasium and PettingZoo classes over the native engine (``_native``).

Every class pickles and deep-copies at any point of an episode: the copy
continues bit for bit as the original (the native objects pickle as their
configuration, seeds and the actions since the episode began, replayed on
unpickling)."""

import json
import os
import warnings

import numpy as np
from gymnasium import Env, spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from pettingzoo import ParallelEnv

from hmc_gym._native import FORCE_SCALE_N, Trial, VecTrials, check_agent, check_seed

#: The agents, in actuator order.
AGENTS = ("agent_1", "agent_2")

#: With ``normalize=True``, an observation is the force divided by
#: FORCE_SCALE_N (10 N): ``float32([F(t), F(t - dt)] / 10 N)``; an action
#: ``a`` in ``[-1, 1]`` is ``dx = a * dx_max_mm``.



def _observation_space(normalize):
    """``[F_i(t), F_i(t - dt)]`` in N (``normalize``: float32, in units of FORCE_SCALE_N)."""
    dtype = np.float32 if normalize else np.float64
    return spaces.Box(-np.inf, np.inf, shape=(2,), dtype=dtype)


def _action_space(dx_max_mm, normalize):
    """``dx_i`` in mm within the envelope (``normalize``: in units of the envelope, float32)."""
    if normalize:
        return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    return spaces.Box(-dx_max_mm, dx_max_mm, shape=(1,), dtype=np.float64)


def _observation(pair, normalize):
    """An observation as the space has it."""
    if normalize:
        return (np.asarray(pair, dtype=np.float64) / FORCE_SCALE_N).astype(np.float32)
    return np.array(pair, dtype=np.float64)


def _action(who, value):
    """One agent's action as a float; a clear error for a wrong shape or type
    (a string, a bool or anything not a number is refused; NaN and infinities
    are refused by the engine)."""
    array = None if isinstance(value, (str, bytes)) else np.asarray(value)
    if array is None or array.dtype.kind not in "iuf":
        raise TypeError(f"the action of {who} is {value!r}: expected a number (dx in mm)")
    if array.size != 1 or array.ndim > 1:
        raise ValueError(f"the action of {who} has shape {array.shape}: expected shape (1,) (dx in mm)")
    return float(array.reshape(()))


def _seed(seed):
    """A seed by the one rule of every entry point: None or an int, ``0 <= seed < 2**64``."""
    return check_seed(seed)


def _learning(learning):
    """``learning`` as the engine takes it: None or a string (the engine
    names the schedules, those of ``hmc simulate --learning``)."""
    if learning is not None and not isinstance(learning, str):
        raise TypeError(f'learning={learning!r}: expected None, "off", "on", "typical" or "frozen"')
    return learning


def _normalize(normalize):
    if not isinstance(normalize, (bool, np.bool_)):
        raise TypeError(f"normalize={normalize!r}: expected True or False")
    return bool(normalize)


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


#: The picture of ``render_mode="rgb_array"``: height and width (pixels).
PICTURE = (96, 256)


def picture(time_s, desired_m, object_m, f_1, f_2, duration_s=120.0):
    """The ``rgb_array`` picture of a tick (``(96, 256, 3)`` uint8): the
    object (grey) between actuator 1 (left) and actuator 2 (right), their rods
    red when pushing, blue when pulling, as dark as the force (full at 20 N),
    the object offset from the desired position (the green mark) at 4 px/mm,
    the forces as bars (1 px a newton, 1 left, 2 right, from the centre) and
    the trial's progress along the top."""
    height, width = PICTURE
    image = np.full((height, width, 3), 255, dtype=np.uint8)
    centre = width // 2
    image[0:4, : int(width * min(max(time_s / duration_s, 0.0), 1.0))] = (90, 90, 90)
    offset = int(np.clip((object_m - desired_m) * 4000.0, -80, 80))
    left, right = centre + offset - 16, centre + offset + 16
    image[20:60, centre - 1 : centre + 1] = (0, 160, 0)

    def rod(force):
        shade = int(255 * min(abs(force) / 20.0, 1.0))
        return (255, 255 - shade, 255 - shade) if force >= 0 else (255 - shade, 255 - shade, 255)

    image[32:48, 8:left] = rod(f_1)
    image[32:48, right : width - 8] = rod(f_2)
    image[24:56, 0:8] = (40, 40, 40)
    image[24:56, width - 8 :] = (40, 40, 40)
    image[26:54, left:right] = (128, 128, 128)
    for row, force, sign in ((70, f_1, -1), (82, f_2, 1)):
        length = int(np.clip(abs(force), 0, centre - 1))
        start, end = sorted((centre, centre + sign * length))
        image[row : row + 8, start : max(end, start + 1)] = (200, 0, 0) if force >= 0 else (0, 0, 200)
    return image


class HmcParallelEnv(ParallelEnv):
    """Both agents of the paper's task, each seeing only its own force sensor
    (PettingZoo's parallel API). ``reset(seed=S)`` starts the trial of ``hmc
    simulate --seed S``; the last step's ``infos[agent]`` hold the trial's
    figures, the fields of ``hmc simulate --json``. A trip of the safety layer
    terminates both agents, ``infos[agent]["safety"]`` naming its cause; every
    step's ``infos[agent]["cost"]`` is 1.0 when the step crossed a limit of
    ``[safety]`` (else 0.0), the same for both agents. ``learning`` sets the
    trial's schedule as ``hmc simulate --learning`` (it reaches the figures'
    phases; the caller acts at every tick). ``normalize=True``: actions in
    ``[-1, 1]`` (times the envelope), float32 observations in units of
    FORCE_SCALE_N."""

    metadata = {"name": "hmc_coordination_v0", "render_modes": ["ansi", "rgb_array"], "is_parallelizable": True}

    def __init__(self, config=None, set=None, render_mode=None, learning=None, normalize=False):
        self.render_mode = _render_mode(render_mode, self.metadata["render_modes"])
        self._normalize = _normalize(normalize)
        self._trial = Trial(config, set, learning=_learning(learning))
        self._closed = False
        self.possible_agents = list(AGENTS)
        self.agents = []
        self._observation_spaces = {a: _observation_space(self._normalize) for a in AGENTS}
        self._action_spaces = {a: _action_space(self._trial.dx_max_mm, self._normalize) for a in AGENTS}

    def observation_space(self, agent):
        """The observation space of ``agent``."""
        return self._observation_spaces[agent]

    def action_space(self, agent):
        """The action space of ``agent``."""
        return self._action_spaces[agent]

    def reset(self, seed=None, options=None):
        """Starts the trial of ``hmc simulate --seed S`` (``seed=None``: the
        next of the environment's seed stream); both agents' first
        observations and infos (``{"cost": 0.0}``)."""
        self._check_open()
        first, second = self._trial.reset(_seed(seed))
        self.agents = list(AGENTS)
        observations = {"agent_1": _observation(first, self._normalize),
                        "agent_2": _observation(second, self._normalize)}
        return observations, {a: dict(_RESET_INFO) for a in AGENTS}

    def step(self, actions):
        """One 10-ms control tick with ``actions`` (``{agent: dx}``, one for
        each agent and no other key): observations, rewards, terminations,
        truncations and infos, each a dict by agent."""
        self._check_open()
        if not self.agents:
            raise RuntimeError("step() after the episode ended, or before reset(): call reset() first")
        if self._normalize:
            if not isinstance(actions, dict):
                raise TypeError(f"actions {actions!r}: expected a dict {{agent: action}}")
            scale = self._trial.dx_max_mm
            actions = {a: _action(a, v) * scale if a in AGENTS else v for a, v in actions.items()}
        result, end = self._trial.step_agents(actions, _action)
        if self._normalize:
            result = ({a: _observation(o, True) for a, o in result[0].items()}, *result[1:])
        if end is None:
            return result
        observations, rewards, terminated, truncated, infos = result
        self.agents = []
        info = _end_info(*end)
        return observations, rewards, terminated, truncated, {a: {**info, **infos[a]} for a in AGENTS}

    def render(self):
        """``"ansi"``: the tick and both forces as text; ``"rgb_array"``: the
        picture of :func:`picture`; ``None`` without a render mode or between
        episodes."""
        if self.render_mode is None or not self.agents:
            return None
        if self.render_mode == "rgb_array":
            return picture(*self._trial.scene())
        (f_1, _), (f_2, _) = self._trial.observations()
        return f"tick {self._trial.tick}: F1 {f_1:+.3f} N, F2 {f_2:+.3f} N"

    def close(self):
        """Ends the environment: a later reset or step raises."""
        self._closed = True

    def _check_open(self):
        if self._closed:
            raise RuntimeError("the environment is closed: make a new one")


def parallel_env(config=None, set=None, render_mode=None, learning=None, normalize=False):
    """The PettingZoo ``ParallelEnv`` of the paper's task (see HmcParallelEnv)."""
    return HmcParallelEnv(config=config, set=set, render_mode=render_mode, learning=learning, normalize=normalize)


def _seats(agent, other):
    agent = check_agent(agent)
    if other not in ("rlnn", "off"):
        raise ValueError(f'other={other!r}: expected "rlnn" (the paper\'s learner) or "off" (dx = 0)')
    return agent, (("external", other) if agent == 1 else (other, "external"))


class AgentEnv(Env):
    """One agent of the paper's task for a Gymnasium learner; the other agent
    is the paper's RLNN (``other="rlnn"``, seeded by the episode's seed,
    following the schedule of ``learning``) or off (``"off"``: ``dx = 0``; the
    seed then changes nothing but the figures' ``seed``). Every step's
    ``info["cost"]`` is 1.0 when the step crossed a limit of ``[safety]``
    (else 0.0); a trip terminates the episode, ``info["safety"]`` naming its
    cause. ``normalize=True``: the action in ``[-1, 1]`` (times the
    envelope), the observation float32 in units of FORCE_SCALE_N."""

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 100}

    def __init__(self, agent=2, other="rlnn", config=None, set=None, render_mode=None, learning=None,
                 normalize=False):
        self.render_mode = _render_mode(render_mode, self.metadata["render_modes"])
        agent, seats = _seats(agent, other)
        self._normalize = _normalize(normalize)
        self._trial = Trial(config, set, *seats, learning=_learning(learning))
        self._index = agent - 1
        self.observation_space = _observation_space(self._normalize)
        self.action_space = _action_space(self._trial.dx_max_mm, self._normalize)
        self._who = AGENTS[self._index]
        self._observation = None
        self._closed = False

    def reset(self, *, seed=None, options=None):
        """Starts the trial of ``hmc simulate --seed S`` (``seed=None``: the
        next of the environment's seed stream, below 2**63; a seed is an int
        with ``0 <= seed < 2**64``); the agent's first observation
        ``[F(0), F(0)]`` and the info ``{"cost": 0.0}``."""
        self._check_open()
        seed = _seed(seed)
        super().reset(seed=seed)
        observation = _observation(self._trial.reset(seed)[self._index], self._normalize)
        self._observation = observation
        return observation, dict(_RESET_INFO)

    def step(self, action):
        """One 10-ms control tick with the agent's correction ``action``
        (``dx`` in mm, shape (1,) or a number; with ``normalize``, in units of
        the envelope): ``(observation, reward, terminated, truncated, info)``.
        The last step's info holds the trial's figures (``hmc simulate
        --json``), or the trip (``"safety"``) or the plant's error
        (``"error"``) of a termination."""
        self._check_open()
        if self._observation is None:
            raise RuntimeError("step() before reset(): call reset() first")
        dx = _action(self._who, action)
        if self._normalize:
            dx *= self._trial.dx_max_mm
        pair = (dx, 0.0) if self._index == 0 else (0.0, dx)
        observations, rewards, cost, end = self._trial.step(*pair)
        observation = _observation(observations[self._index], self._normalize)
        self._observation = observation
        if end is None:
            return observation, rewards[self._index], False, False, {"cost": cost}
        kind, payload = end
        info = _end_info(kind, payload)
        info["cost"] = cost
        return observation, rewards[self._index], kind != "truncated", kind == "truncated", info

    def render(self):
        """``"ansi"``: the tick and the agent's force as text; ``"rgb_array"``:
        the picture of :func:`picture`; ``None`` before the first reset or
        without a render mode."""
        if self.render_mode is None or self._observation is None:
            return None
        if self.render_mode == "rgb_array":
            return picture(*self._trial.scene())
        force = self._trial.observations()[self._index][0]
        return f"tick {self._trial.tick}: F{self._index + 1} {force:+.3f} N"

    def close(self):
        """Ends the environment: a later reset or step raises."""
        self._closed = True

    def _check_open(self):
        if self._closed:
            raise RuntimeError("the environment is closed: make a new one")


def _cores():
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _threads(threads):
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise ValueError(f"threads={threads!r}: expected a whole number >= 1")
    cores = _cores()
    if threads > cores:
        warnings.warn(
            f"threads={threads} on {cores} cores: the threads share a step and wait for each other; "
            f"more threads than cores only slows it (use threads<={cores})",
            RuntimeWarning,
            stacklevel=3,
        )
    return int(threads)


class AgentVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`AgentEnv` stepped together in the
    project's SIMD lanes (arrays in, arrays out), with Gymnasium's next-step
    autoreset; ``threads=2`` steps the batches on both cores (more threads than
    cores warns). Each sub-environment keeps its own seeds: ``reset(seed=S)``
    gives environment ``i`` the seed ``S + i``, later episodes the next seeds
    of its own stream, as the same environment alone would take them.
    ``infos["cost"]`` holds every environment's cost of the step (0.0 for one
    the step reset), and a trip terminates its environment,
    ``infos["safety"]`` naming its cause. The figures' ``infos["seed"]`` is a
    uint64 array (a seed may reach 2**64 - 1). ``learning`` and ``normalize``
    as :class:`AgentEnv`'s."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs, agent=2, other="rlnn", config=None, set=None, threads=1, render_mode=None,
                 learning=None, normalize=False):
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: the vector environment does not render")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r}: expected a whole number >= 1")
        agent, _ = _seats(agent, other)
        self._normalize = _normalize(normalize)
        self._vec = VecTrials(int(num_envs), agent, other, config, set, _threads(threads), _learning(learning),
                              self._normalize)
        self.num_envs = int(num_envs)
        self.render_mode = None
        self._started = False
        self._closed = False
        self.single_observation_space = _observation_space(self._normalize)
        self.single_action_space = _action_space(self._vec.dx_max_mm, self._normalize)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed=None, options=None):
        """Resets every environment (or those of ``options["reset_mask"]``, a
        bool array): ``seed=S`` gives environment ``i`` the seed ``S + i``
        (``S + num_envs <= 2**64``), a list one seed each, ``None`` each
        environment's next; the observations ``(num_envs, 2)`` and the infos
        (``cost`` 0.0)."""
        self._check_open()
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
                raise ValueError(f"seed={seed}: seed + num_envs must stay at most 2**64")
            seeds = [first + i for i in range(n)]
        super().reset(seed=None if seed is None or isinstance(seed, (list, tuple)) else seeds[0])
        mask = None
        if options is not None and "reset_mask" in options:
            mask = options["reset_mask"]
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
                raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape ({n},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must have at least one True value")
            if not self._started:
                raise RuntimeError("a masked reset before the first reset(): call reset() first")
            mask = mask.tolist()
        observations = self._vec.reset(seeds, mask)
        self._started = True
        every = np.ones(n, dtype=np.bool_) if mask is None else np.array(mask, dtype=np.bool_)
        return observations, {"cost": np.zeros(n), "_cost": every}

    def step(self, actions):
        """One step of every environment with ``actions`` (``(num_envs, 1)``
        or ``(num_envs,)``, mm; with ``normalize``, in units of the envelope):
        observations, rewards, terminations, truncations and the vector infos.
        An environment whose episode ended at the last step is reset instead
        (its action unused)."""
        if not self._started or self._closed:
            self._check_open()
            raise RuntimeError("step() before reset(): call reset() first")
        (observations, rewards, terminated, truncated, infos), ended, trips = self._vec.step(actions)
        if ended:
            for env, (kind, payload) in ended:
                info = _end_info(kind, payload)
                if "seed" in info:
                    info["seed"] = np.uint64(info["seed"])
                infos = self._add_info(infos, info, env)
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

    def close_extras(self, **kwargs):
        """Ends the vector: a later reset or step raises."""
        self._closed = True

    def _check_open(self):
        if self._closed:
            raise RuntimeError("the environment is closed: make a new one")

    @property
    def seeds(self):
        """Each environment's current seed."""
        return self._vec.seeds()

    @property
    def threads(self):
        """How many threads share a step."""
        return self._vec.threads
