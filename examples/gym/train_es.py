#!/usr/bin/env python3
"""A learner other than the paper's RLNN, on the native vector env: an
evolution strategy (antithetic Gaussian perturbations, numpy only) over a
linear policy of agent 2's own observation,

    dx = clip(w0 * F(t) + w1 * (F(t) - F(t - dt)) / dt + b, -10, 10) mm,

with agent 1 off (dx = 0, the baseline controller). Each generation runs one
episode of every perturbed policy, side by side in SIMD lanes. At the end it
prints the trained policy's RMS interaction force over the last 10 s of the
paper's 120-s trial beside the RLNN's in the same seat (agent 2 learning, agent
1 off), whichever is lower.

    .venv/bin/python examples/gym/train_es.py [--generations 40]
"""

import argparse
import time

import gymnasium
import numpy as np

import hmc_gym

DT = 0.01  # s, one control tick


def features(observations):
    """The policy's inputs per environment: force (N), its rate (N/s), 1."""
    force, previous = observations[:, 0], observations[:, 1]
    return np.stack([force, (force - previous) / DT, np.ones_like(force)], axis=1)


def run_episodes(envs, weights, seed):
    """One episode per row of `weights`; each row's mean reward and its RMS
    interaction force over the metrics window."""
    observations, _ = envs.reset(seed=seed)
    total = np.zeros(envs.num_envs)
    while True:
        actions = np.clip(np.einsum("ij,ij->i", features(observations), weights), -10.0, 10.0)
        observations, rewards, terminated, truncated, infos = envs.step(actions)
        total += rewards
        if (terminated | truncated).all():
            return total / envs.unwrapped._vec.ticks, infos["rms_interaction_n"].astype(float)


def rlnn_figure(seed):
    """The RLNN as agent 2 (agent 1 off), learning for the whole 120-s trial."""
    env = gymnasium.make("hmc_gym/Agent-v0", agent=2, other="off",
                         set={"trial.phases": [{"start_s": 0.0, "mode": "learning"}]})
    observation, _ = env.reset(seed=seed)
    learner = hmc_gym.Rlnn(agent=2, seed=seed, set={"trial.phases": [{"start_s": 0.0, "mode": "learning"}]})
    while True:
        observation, _, terminated, truncated, info = env.step(learner(observation))
        if terminated or truncated:
            return info["rms_interaction_n"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=40)
    parser.add_argument("--pairs", type=int, default=32, help="antithetic pairs per generation")
    parser.add_argument("--episode", type=float, default=20.0, help="training episode length (s)")
    parser.add_argument("--sigma", type=float, default=0.05, help="perturbation width")
    parser.add_argument("--rate", type=float, default=0.1, help="step size")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()

    train_set = {"trial.duration_s": args.episode, "trial.metrics_window_s": min(10.0, args.episode)}
    n = 2 * args.pairs
    envs = gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=n, vectorization_mode="vector_entry_point",
                              agent=2, other="off", set=train_set, threads=args.threads)
    # Scales that make a unit weight a few mm: 1 mm per 10 N, 1 mm per 100 N/s.
    scale = np.array([0.1, 0.01, 1.0])
    theta = np.zeros(3)
    rng = np.random.default_rng(0)
    started = time.perf_counter()
    for generation in range(args.generations):
        noise = rng.standard_normal((args.pairs, 3))
        candidates = theta + args.sigma * np.concatenate([noise, -noise])
        fitness, rms = run_episodes(envs, candidates * scale, seed=generation)
        ranks = np.argsort(np.argsort(fitness)) / (n - 1) - 0.5  # centred ranks
        theta += args.rate / (n * args.sigma) * (ranks[: args.pairs] - ranks[args.pairs :]) @ noise
        if generation % 5 == 0 or generation == args.generations - 1:
            print(f"generation {generation:3d}: mean reward {fitness.mean():.4f}, "
                  f"median RMS {np.median(rms):.3f} N, theta {np.round(theta, 3)}")
    elapsed = time.perf_counter() - started
    steps = args.generations * n * envs.unwrapped._vec.ticks
    print(f"trained in {elapsed:.1f} s ({steps / elapsed / 1e6:.2f} M env-steps/s): "
          f"{args.generations * n} episodes of {args.episode:g} s, "
          f"{args.generations * n * args.episode / 3600:.1f} h of simulated experience")

    evaluation = gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=8, vectorization_mode="vector_entry_point",
                                    agent=2, other="off")
    _, es_rms = run_episodes(evaluation, np.tile(theta * scale, (8, 1)), seed=1000)
    baseline = run_episodes(evaluation, np.zeros((8, 3)), seed=1000)[1]
    rlnn = [rlnn_figure(seed) for seed in range(1000, 1004)]
    print("RMS interaction force over 110-120 s, agent 1 off, agent 2:")
    print(f"  off (dx = 0):                  {np.median(baseline):.3f} N")
    print(f"  evolution strategy, trained:   {np.median(es_rms):.3f} N (median of 8 seeds)")
    print(f"  the paper's RLNN, learning:    {np.median(rlnn):.3f} N (median of 4 seeds; it learns online, "
          "within the one 120-s trial)")


if __name__ == "__main__":
    main()
