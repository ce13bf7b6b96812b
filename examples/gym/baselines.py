#!/usr/bin/env python3
"""The baselines table of docs/environments.md: one learner per run, one
evaluation protocol for all.

    python examples/gym/baselines.py --algo rlnn|es|ppo|sac|td3|off [--budget STEPS] [--seeds N]

The task: agent 2 learns, agent 1 is off (dx = 0, the baseline controller).
The metric is the paper's: the RMS interaction force over the last 10 s of
the 120-s trial (`hmc_gym.evaluate`), on `--seeds` evaluation seeds from
1,000,000 on, which no learner here trains on (training uses seeds below
1,000,000). The RLNN learns online, within each evaluation trial (its budget
is that one trial, 12,000 steps); the others learn offline, on `--budget`
env-steps of training episodes of `--episode` s, then are evaluated frozen.
`ppo`, `sac` and `td3` are Stable-Baselines3's (`pip install torch
stable-baselines3`; examples/gym/check_sb3.sh builds such an environment), on
`hmc_gym.sb3.VecEnv` with normalized spaces. Prints one row of the table and
the command that made it, and appends it as JSON to `--out` when given;
`--table FILE` prints such a file's rows as the table of the docs.
"""

import argparse
import json
import sys
import time

import numpy as np

import hmc_gym

DT = 0.01  # s, one control tick


def linear_features(observations):
    """The ES policy's inputs per row: force (N), its rate (N/s), 1."""
    force, previous = observations[:, 0], observations[:, 1]
    return np.stack([force, (force - previous) / DT, np.ones_like(force)], axis=1)


def train_es(args):
    """Antithetic ES over a linear policy (examples/gym/train_es.py) on the
    native vector env; the trained policy and the env-steps used."""
    pairs, sigma, rate = 32, 0.05, 0.1
    n = 2 * pairs
    train_set = {"trial.duration_s": args.episode, "trial.metrics_window_s": min(10.0, args.episode)}
    envs = hmc_gym.AgentVectorEnv(n, agent=2, other="off", set=train_set, threads=args.threads)
    ticks = envs._vec.ticks
    generations = max(1, args.budget // (n * ticks))
    scale = np.array([0.1, 0.01, 1.0])
    theta = np.zeros(3)
    rng = np.random.default_rng(0)
    for generation in range(generations):
        noise = rng.standard_normal((pairs, 3))
        weights = (theta + sigma * np.concatenate([noise, -noise])) * scale
        observations, _ = envs.reset(seed=generation)
        total = np.zeros(n)
        for _ in range(ticks):
            actions = np.clip(np.einsum("ij,ij->i", linear_features(observations), weights), -10.0, 10.0)
            observations, rewards, _, _, _ = envs.step(actions)
            total += rewards
        ranks = np.argsort(np.argsort(total)) / (n - 1) - 0.5
        theta += rate / (n * sigma) * (ranks[:pairs] - ranks[pairs:]) @ noise
    weights = theta * scale

    def policy(observation):
        features = linear_features(np.asarray(observation, dtype=np.float64)[None, :])[0]
        return np.array([np.clip(features @ weights, -10.0, 10.0)])

    return policy, generations * n * ticks, {"generations": generations, "theta": theta.round(4).tolist()}


def train_sb3(args):
    """PPO, SAC or TD3 of Stable-Baselines3 on hmc_gym.sb3.VecEnv (normalized
    spaces); the trained policy and the env-steps used."""
    import stable_baselines3
    from stable_baselines3.common.vec_env import VecMonitor

    import hmc_gym.sb3

    train_set = {"trial.duration_s": args.episode, "trial.metrics_window_s": min(10.0, args.episode)}
    n_envs = args.envs if args.algo == "ppo" else 1
    envs = VecMonitor(hmc_gym.sb3.VecEnv(n_envs, agent=2, other="off", set=train_set, normalize=True,
                                         threads=args.threads if n_envs > 1 else 1))
    envs.seed(0)
    algo = {"ppo": stable_baselines3.PPO, "sac": stable_baselines3.SAC, "td3": stable_baselines3.TD3}[args.algo]
    kwargs = {"n_steps": max(64, min(2048, args.budget // n_envs)), "batch_size": 256} if args.algo == "ppo" else {}
    model = algo("MlpPolicy", envs, seed=0, device="cpu", verbose=0, **kwargs)
    model.learn(total_timesteps=args.budget)
    steps = int(model.num_timesteps)

    def policy(observation):
        return model.predict(observation, deterministic=True)[0]

    return policy, steps, {"n_envs": n_envs, **kwargs}


def table(path):
    """The rows of a JSON-lines file of this script as a Markdown table."""
    print("| learner | learns | budget (env-steps) | training wall time | env-steps/s seen by the learner "
          "| RMS interaction force, 110-120 s (median of the seeds) | the seeds' figures | command |")
    print("|---|---|---|---|---|---|---|---|")
    with open(path) as rows:
        for line in rows:
            r = json.loads(line)
            rate = f"{r['env_steps_per_s']:,}" if r["env_steps_per_s"] else "-"
            figures = ", ".join(f"{x:.3f}" for x in r["rms_interaction_n"])
            wall = "-" if r["algo"] == "off" else f"{r['train_wall_s']:.1f} s"
            command = r["command"].split(" --out")[0]
            print(f"| {r['algo']} | {r['learns']} | {r['budget_env_steps']:,} | {wall} | {rate} "
                  f"| **{r['rms_interaction_n_median']:.3f} N** | {figures} | `{command}` |")


def main():
    if sys.argv[1:2] == ["--table"]:
        return table(sys.argv[2])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True, choices=["rlnn", "es", "ppo", "sac", "td3", "off"])
    parser.add_argument("--budget", type=int, default=100_000, help="training env-steps (not rlnn, off)")
    parser.add_argument("--seeds", type=int, default=5, help="evaluation seeds, from 1,000,000 on")
    parser.add_argument("--episode", type=float, default=20.0, help="training episode length (s)")
    parser.add_argument("--envs", type=int, default=16, help="PPO's environments")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", help="a JSON-lines file to append the row to")
    args = parser.parse_args()
    seeds = [1_000_000 + i for i in range(args.seeds)]

    started = time.perf_counter()
    normalize, per_episode, extra = False, False, {}
    if args.algo == "rlnn":
        policy, steps, per_episode = (lambda seed: hmc_gym.Rlnn(agent=2, seed=seed, learning="on")), 12_000, True
    elif args.algo == "off":
        policy, steps = (lambda observation: np.array([0.0])), 0
    elif args.algo == "es":
        policy, steps, extra = train_es(args)
    else:
        policy, steps, extra = train_sb3(args)
        normalize = True
    trained_s = time.perf_counter() - started

    started = time.perf_counter()
    result = hmc_gym.evaluate(policy, seeds=seeds, agent=2, other="off", learning="on", per_episode=per_episode,
                              normalize=normalize)
    evaluated_s = time.perf_counter() - started
    online = args.algo == "rlnn"
    row = {
        "algo": args.algo,
        "learns": "online, within each evaluation trial" if online else ("nothing" if args.algo == "off"
                                                                           else "offline, then frozen"),
        "budget_env_steps": steps,
        # The RLNN's learning is its evaluation trial: the wall time of one.
        "train_wall_s": round(evaluated_s / len(seeds) if online else trained_s, 2),
        "env_steps_per_s": round(steps * len(seeds) / evaluated_s if online else steps / trained_s)
        if steps else None,
        "rms_interaction_n_median": round(result["median"], 3),
        "rms_interaction_n": [round(x, 3) for x in result["rms_interaction_n"]],
        "ended_early": result["ended"],
        "eval_seeds": f"{seeds[0]}..{seeds[-1]}",
        "other": "agent 1 off (dx = 0)",
        "eval_wall_s": round(evaluated_s, 2),
        "command": "python examples/gym/baselines.py " + " ".join(sys.argv[1:]),
        **extra,
    }
    print(json.dumps(row))
    if args.out:
        with open(args.out, "a") as out:
            out.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
