#!/usr/bin/env python3
"""Speed of the environments from Python (figures, not a test).

    python3 -m venv .venv && .venv/bin/pip install ./crates/gym
    .venv/bin/python examples/gym/bench.py [--steps 3000] [--hog 1]

Prints, for the native vector env of 64 environments with random numpy
actions, the env-steps (control ticks of one trial) per second on one thread
and on two, with the other agent off and with the RLNN; then the cost of one
`parallel_env` step and of a reset from Python. `--hog N` runs N busy
processes beside it (the machine under other load); the load average is
printed with the figures.
"""

import argparse
import multiprocessing
import os
import time

import gymnasium
import numpy as np

import hmc_gym


def vector_rate(num_envs, other, threads, steps):
    """Env-steps per second of the native vector env, best of three rounds."""
    envs = gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=num_envs, vectorization_mode="vector_entry_point",
                              other=other, threads=threads)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-10.0, 10.0, size=(num_envs, 1)) for _ in range(64)]
    best = float("inf")
    for _ in range(3):
        started = time.perf_counter()
        for k in range(steps):
            envs.step(actions[k % 64])
        best = min(best, time.perf_counter() - started)
    envs.close()
    return num_envs * steps / best, best / steps


def parallel_step_and_reset(ticks):
    """Mean wall time of a parallel_env step (both agents' actions given as
    numpy arrays) over one episode, and of a reset."""
    env = hmc_gym.parallel_env()
    env.reset(seed=0)
    actions = {"agent_1": np.array([0.5]), "agent_2": np.array([-0.5])}
    started = time.perf_counter()
    for _ in range(ticks):
        env.step(actions)
    step_s = (time.perf_counter() - started) / ticks
    resets = 200
    started = time.perf_counter()
    for seed in range(resets):
        env.reset(seed=seed)
    reset_s = (time.perf_counter() - started) / resets
    return step_s, reset_s


def pickle_cost(num_envs):
    """Size and wall times of pickling Agent-v0 and the vector env at the last
    step of a 120-s episode (the worst case: unpickling replays the episode)."""
    import pickle

    env = hmc_gym.AgentEnv(agent=2, other="rlnn", learning="on")
    env.reset(seed=0)
    for _ in range(11_999):
        env.step(0.0)
    vec = hmc_gym.AgentVectorEnv(num_envs, other="rlnn", learning="on")
    vec.reset(seed=0)
    for _ in range(11_999):
        vec.step(np.zeros(num_envs))
    for name, obj in (("Agent-v0", env), (f"vector env of {num_envs}", vec)):
        started = time.perf_counter()
        data = pickle.dumps(obj)
        dumped = time.perf_counter()
        pickle.loads(data)
        loaded = time.perf_counter()
        print(f"pickle of {name} at step 11,999: {len(data) / 1e3:.0f} kB, dump {(dumped - started) * 1e3:.0f} ms, "
              f"load (replay) {(loaded - dumped) * 1e3:.0f} ms")


def hog():
    """A process that only burns its core."""
    while True:
        pass


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="vector steps per round")
    parser.add_argument("--envs", type=int, default=64, help="environments in the vector")
    parser.add_argument("--hog", type=int, default=0, help="busy processes to run beside the bench")
    parser.add_argument("--only-vector", action="store_true", help="skip the parallel_env figures")
    args = parser.parse_args()
    hogs = [multiprocessing.Process(target=hog, daemon=True) for _ in range(args.hog)]
    for process in hogs:
        process.start()
    print(f"{os.cpu_count()} CPUs; vector env of {args.envs}, {args.steps} steps a round, best of 3; "
          f"{args.hog} busy processes beside; load average {os.getloadavg()[0]:.2f}")
    for other in ("off", "rlnn"):
        for threads in (1, 2):
            rate, per_step = vector_rate(args.envs, other, threads, args.steps)
            print(f"  other={other:<4} threads={threads}: {rate / 1e6:6.3f} M env-steps/s "
                  f"({per_step * 1e6:7.1f} us a vector step, {per_step / args.envs * 1e9:6.0f} ns an env-step)")
    if not args.only_vector:
        step_s, reset_s = parallel_step_and_reset(12_000)
        print(f"parallel_env: step {step_s * 1e6:.2f} us, reset {reset_s * 1e6:.1f} us (means)")
        pickle_cost(args.envs)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    for process in hogs:
        process.terminate()


if __name__ == "__main__":
    main()
