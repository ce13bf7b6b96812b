"""The task of Karpenko, Anderson & Sepehri, *Coordination of Hydraulic
Manipulators by Reinforcement Learning*, as environments of the field:

- ``hmc_gym.parallel_env(config=None, set=None, render_mode=None,
  learning=None, normalize=False)``: a PettingZoo ``ParallelEnv`` with agents
  ``"agent_1"`` and ``"agent_2"``;
- ``gymnasium.make("hmc_gym/Agent-v0", agent=2, other="rlnn")``: one agent for
  a Gymnasium learner, the other the paper's RLNN (``"rlnn"``) or ``dx = 0``
  (``"off"``); ``"hmc_gym:hmc_gym/Agent-v0"`` imports the package first (for
  a process that has not, e.g. a subprocess's env factory);
- ``gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=N,
  vectorization_mode="vector_entry_point", threads=2)``: N trials stepped in
  SIMD lanes, with Gymnasium's next-step autoreset;
- ``hmc_gym.Rlnn(agent=I, seed=S, learning=None)``: the paper's learner, an
  online policy;
- ``hmc_gym.evaluate(policy, seeds=...)``: the paper's metric for any policy;
- ``hmc_gym.sb3.VecEnv(num_envs, ...)``: the native vector env as a
  Stable-Baselines3 ``VecEnv`` (needs stable-baselines3);
- ``hmc_gym.serve(policy, agent=I, connect=[...])``: any policy as agent I of
  the distributed system (needs ``eclipse-zenoh``, the ``wire`` extra);
- ``hmc_gym.replay_verify(path)`` and ``hmc_gym.load_run(path)``: a run's
  recording (``run.mcap``) re-verified bit for bit, or read as numpy arrays.

Each agent observes only its own force sensor, ``[F_i(t), F_i(t - 10 ms)]``
(N), acts with its trajectory correction ``dx_i`` (mm, within the envelope)
and earns the reward of the paper's eq. (6) for its own force. One step is one
10-ms control tick; an episode is the configured trial (120 s: 12,000 steps)
and ends truncated. ``config`` is a project TOML file, ``set`` a dict of the
keys the command line's ``--set`` takes, ``learning`` the schedule of ``hmc
simulate --learning`` (``"off"``, ``"on"``, ``"typical"``, ``"frozen"``;
``None``: the configuration's phases). Seeds are ints with ``0 <= seed <
2**64`` everywhere. Every environment and ``Rlnn`` pickles and deep-copies,
the copy continuing bit for bit.
"""

import gymnasium

from hmc_gym._native import Rlnn, load_run, replay_verify
from hmc_gym.envs import AGENTS, FORCE_SCALE_N, AgentEnv, AgentVectorEnv, HmcParallelEnv, parallel_env

__all__ = [
    "AGENTS",
    "EVALUATION_SEEDS",
    "FORCE_SCALE_N",
    "AgentEnv",
    "AgentVectorEnv",
    "HmcParallelEnv",
    "Rlnn",
    "evaluate",
    "load_run",
    "parallel_env",
    "replay_verify",
    "serve",
]

#: The seeds of ``evaluate`` by default: no example trains on them (they
#: train on seeds below 1,000,000).
EVALUATION_SEEDS = tuple(range(1_000_000, 1_000_005))

gymnasium.register(
    id="hmc_gym/Agent-v0",
    entry_point="hmc_gym.envs:AgentEnv",
    vector_entry_point="hmc_gym.envs:AgentVectorEnv",
)


def serve(policy, agent, connect=(), listen=(), wire="postcard", namespace="hmc", wait_timeout=60.0, dx_max_mm=None):
    """Runs ``policy`` (observation -> action) as agent ``agent`` of the
    distributed system until the supervisor stops it; the exit code, as
    hmc-agent's (0: the run ended normally). See ``hmc_gym.wire.serve``."""
    from hmc_gym.wire import serve as serve_on_the_wire

    return serve_on_the_wire(
        policy,
        agent=agent,
        connect=connect,
        listen=listen,
        wire=wire,
        namespace=namespace,
        wait_timeout=wait_timeout,
        dx_max_mm=dx_max_mm,
    )


def evaluate(policy, seeds=EVALUATION_SEEDS, agent=2, other="off", learning="on", per_episode=False, config=None,
             set=None, normalize=False):
    """The paper's metric for ``policy`` as agent ``agent``: the RMS
    interaction force over the trial's metrics window (the last 10 s of the
    120-s trial), one full trial per seed of ``seeds`` (seeds no learner
    should have trained on), the other agent ``other`` (``"off"``: ``dx = 0``;
    ``"rlnn"``: the paper's RLNN, following ``learning``). ``policy(observation)
    -> action``; with ``per_episode=True``, ``policy(seed)`` returns the
    policy of that trial (an online learner such as ``Rlnn``, fresh for each).
    Returns ``{"rms_interaction_n": [one per seed], "median", "mean",
    "seeds", "agent", "other", "learning"}``; a trial a safety trip or the
    plant ends early counts as ``nan`` (``"ended"`` names those seeds)."""
    import math

    import numpy as np

    env = AgentEnv(agent=agent, other=other, config=config, set=set, learning=learning, normalize=normalize)
    figures, ended = [], []
    for seed in seeds:
        act = policy(seed) if per_episode else policy
        observation, _ = env.reset(seed=seed)
        while True:
            observation, _, terminated, truncated, info = env.step(act(observation))
            if terminated or truncated:
                break
        if truncated:
            figures.append(float(info["rms_interaction_n"]))
        else:
            figures.append(math.nan)
            ended.append(seed)
    return {
        "rms_interaction_n": figures,
        "median": float(np.median(figures)),
        "mean": float(np.mean(figures)),
        "seeds": list(seeds),
        "agent": agent,
        "other": other,
        "learning": learning,
        "ended": ended,
    }
