"""The native vector env as a Stable-Baselines3 ``VecEnv``: no adapter to write.

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    import hmc_gym.sb3
    envs = VecMonitor(hmc_gym.sb3.VecEnv(16, agent=2, other="off", normalize=True, threads=2))
    PPO("MlpPolicy", envs).learn(100_000)

Importing this module imports stable_baselines3 (``pip install
stable-baselines3``); ``import hmc_gym`` alone does not, and the package does
not depend on it. SB3 resets an environment in the step that ends it (its
last observation in ``infos[i]["terminal_observation"]``, a truncation
flagged by ``infos[i]["TimeLimit.truncated"]``); this class does so with a
masked reset of the native vector env. Wrap it in ``VecMonitor`` for SB3's
episode statistics.
"""

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _VecEnv

from hmc_gym.envs import AgentVectorEnv


def _env_info(infos, env):
    """Environment ``env``'s info out of Gymnasium's vector infos (keys with
    their ``_key`` mask set for it, nested dicts too)."""
    info = {}
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get(f"_{key}")
        if isinstance(value, dict):
            if mask is None or mask[env]:
                info[key] = _env_info(value, env)
        elif mask is None or mask[env]:
            item = value[env]
            info[key] = item.item() if isinstance(item, np.generic) else item
    return info


class VecEnv(_VecEnv):
    """``num_envs`` environments of ``hmc_gym/Agent-v0`` in the native
    vector env (SIMD lanes, ``threads`` threads), with SB3's vector API. The
    arguments are those of :class:`hmc_gym.AgentVectorEnv`; ``seed(S)`` then
    ``reset()`` gives environment ``i`` the seed ``S + i``."""

    def __init__(self, num_envs, agent=2, other="rlnn", config=None, set=None, threads=1, learning=None,
                 normalize=False):
        self.env = AgentVectorEnv(num_envs, agent=agent, other=other, config=config, set=set, threads=threads,
                                  learning=learning, normalize=normalize)
        self.render_mode = None
        self._actions = None
        super().__init__(num_envs, self.env.single_observation_space, self.env.single_action_space)

    def reset(self):
        """Resets every environment with the seeds of ``seed()`` (else each
        one's next); the observations."""
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        observations, _ = self.env.reset(seed=seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{"cost": 0.0} for _ in range(self.num_envs)]
        return observations

    def step_async(self, actions):
        """Holds ``actions`` for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self):
        """Steps every environment; an environment whose episode ended is
        reset in the same step, as SB3 expects: observations, rewards,
        dones and the infos, one dict per environment."""
        observations, rewards, terminated, truncated, infos = self.env.step(self._actions)
        done = terminated | truncated
        per_env = [{"cost": float(infos["cost"][i])} for i in range(self.num_envs)]
        if done.any():
            for i in np.flatnonzero(done):
                info = _env_info(infos, int(i))
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                info["terminal_observation"] = observations[i].copy()
                per_env[i] = info
            fresh, _ = self.env.reset(options={"reset_mask": done})
            observations = observations.copy()
            observations[done] = fresh[done]
        return observations, rewards.astype(np.float32), done, per_env

    def close(self):
        """Closes the native vector env."""
        self.env.close()

    def get_attr(self, attr_name, indices=None):
        """The native vector env's attribute, once per index."""
        value = getattr(self, attr_name) if attr_name == "render_mode" else getattr(self.env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        """Sets the attribute on the native vector env (shared by all)."""
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Calls the native vector env's method once per index."""
        return [getattr(self.env, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        """No environment is wrapped."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        """No pictures: the vector does not render."""
        return [None for _ in range(self.num_envs)]
