"""The task of Karpenko, Anderson & Sepehri, *Coordination of Hydraulic
Manipulators by Reinforcement Learning*, as environments of the field:

- ``hmc_gym.parallel_env(config=None, set=None, render_mode=None)``: a
  PettingZoo ``ParallelEnv`` with agents ``"agent_1"`` and ``"agent_2"``;
- ``gymnasium.make("hmc_gym/Agent-v0", agent=2, other="rlnn")``: one agent for
  a Gymnasium learner, the other the paper's RLNN (``"rlnn"``) or ``dx = 0``
  (``"off"``);
- ``gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=N,
  vectorization_mode="vector_entry_point", threads=2)``: N trials stepped in
  SIMD lanes, with Gymnasium's next-step autoreset;
- ``hmc_gym.Rlnn(agent=I, seed=S)``: the paper's learner, an online policy;
- ``hmc_gym.serve(policy, agent=I, connect=[...])``: any policy as agent I of
  the distributed system (needs ``eclipse-zenoh``, the ``wire`` extra);
- ``hmc_gym.replay_verify(path)`` and ``hmc_gym.load_run(path)``: a run's
  recording (``run.mcap``) re-verified bit for bit, or read as numpy arrays.

Each agent observes only its own force sensor, ``[F_i(t), F_i(t - 10 ms)]``
(N), acts with its trajectory correction ``dx_i`` (mm, within the envelope)
and earns the reward of the paper's eq. (6) for its own force. One step is one
10-ms control tick; an episode is the configured trial (120 s: 12,000 steps)
and ends truncated. ``config`` is a project TOML file, ``set`` a dict of the
keys the command line's ``--set`` takes.
"""

import gymnasium

from hmc_gym._native import Rlnn, load_run, replay_verify
from hmc_gym.envs import AGENTS, AgentEnv, AgentVectorEnv, HmcParallelEnv, parallel_env

__all__ = [
    "AGENTS",
    "AgentEnv",
    "AgentVectorEnv",
    "HmcParallelEnv",
    "Rlnn",
    "load_run",
    "parallel_env",
    "replay_verify",
    "serve",
]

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
