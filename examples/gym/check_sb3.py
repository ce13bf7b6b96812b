#!/usr/bin/env python3
"""The checks of examples/gym/check_sb3.sh (run in its virtual environment,
with stable-baselines3 and torch): SB3's make_vec_env with its defaults, in
process and in spawned subprocesses, SB3's env checker, and a short PPO learn
on hmc_gym.sb3.VecEnv."""

import time

import numpy as np
import stable_baselines3
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor

import hmc_gym
import hmc_gym.sb3


def main():
    print(f"stable-baselines3 {stable_baselines3.__version__}")
    short = {"trial.duration_s": 2.0, "trial.metrics_window_s": 1.0}

    # SB3's entry points with their defaults: render_mode="rgb_array" is asked for.
    envs = make_vec_env("hmc_gym/Agent-v0", n_envs=2, env_kwargs={"other": "off", "set": short})
    observations = envs.reset()
    print(f"make_vec_env (DummyVecEnv): observations {observations.shape}, render {envs.render().shape}")
    check_env(hmc_gym.AgentEnv(other="off", set=short, normalize=True))
    print("SB3 check_env(AgentEnv(normalize=True)): passed")
    # Subprocesses with the "hmc_gym:" prefix (a fresh process imports the package).
    sub = make_vec_env("hmc_gym:hmc_gym/Agent-v0", n_envs=2, vec_env_cls=SubprocVecEnv,
                       vec_env_kwargs={"start_method": "spawn"}, env_kwargs={"other": "off", "set": short})
    sub.reset()
    ends = 0
    for _ in range(250):
        _, _, dones, infos = sub.step(np.zeros((2, 1)))
        ends += int(dones.sum())
        assert all("cost" in info for info in infos)
    assert ends == 2, ends
    print(f"make_vec_env (SubprocVecEnv, spawn): 250 steps of 200-step episodes, {ends} ends")
    sub.close()

    # SuperSuit's SB3 vector env of parallel_env in two processes.
    import supersuit

    ss_envs = supersuit.concat_vec_envs_v1(supersuit.pettingzoo_env_to_vec_env_v1(hmc_gym.parallel_env(set=short)),
                                           2, num_cpus=2, base_class="stable_baselines3")
    ss_envs.reset()
    ends = 0
    for _ in range(250):
        _, _, dones, _ = ss_envs.step(np.zeros((4, 1)))
        ends += int(dones.sum())
    assert ends == 4, ends
    print(f"supersuit concat_vec_envs_v1(num_cpus=2, base_class='stable_baselines3'): "
          f"{type(ss_envs).__name__}, 250 steps, {ends} ends")
    ss_envs.close()

    # The native vector env as an SB3 VecEnv (it pickles), and PPO on it.
    import pickle

    adapter = hmc_gym.sb3.VecEnv(3, other="off", set=short)
    adapter.reset()
    adapter.step(np.zeros((3, 1)))
    twin = pickle.loads(pickle.dumps(adapter))
    a, b = adapter.step(np.full((3, 1), 2.0)), twin.step(np.full((3, 1), 2.0))
    assert all(np.array_equal(x, y) for x, y in zip(a[:3], b[:3]))
    print("hmc_gym.sb3.VecEnv: pickled mid-episode, steps on as the original")
    native = VecMonitor(hmc_gym.sb3.VecEnv(16, agent=2, other="off", normalize=True, threads=2,
                                            set={"trial.duration_s": 5.0, "trial.metrics_window_s": 5.0}))
    native.seed(0)
    native.reset()
    model = PPO("MlpPolicy", native, n_steps=256, batch_size=1024, seed=0, verbose=0, device="cpu")
    started = time.perf_counter()
    model.learn(total_timesteps=16 * 256 * 4)
    elapsed = time.perf_counter() - started
    print(f"PPO on hmc_gym.sb3.VecEnv(16): {16 * 256 * 4} steps in {elapsed:.1f} s "
          f"({16 * 256 * 4 / elapsed:.0f} env-steps/s with the learning); "
          f"{len(model.ep_info_buffer)} episodes ended, mean return "
          f"{np.mean([e['r'] for e in model.ep_info_buffer]):.1f} of 500")
    result = hmc_gym.evaluate(lambda o: model.predict(o, deterministic=True)[0], seeds=[1_000_000],
                              set={"trial.duration_s": 5.0, "trial.metrics_window_s": 5.0}, normalize=True)
    print(f"its RMS interaction force over a 5-s trial, seed 1000000, agent 1 off: {result['median']:.3f} N")
    print("check_sb3: OK")


if __name__ == "__main__":
    main()
