#!/usr/bin/env bash
# The Stable-Baselines3 recipe of docs/environments.md, checked end to end in a
# virtual environment of its own (SB3 and torch are too large for the test
# suite's): SB3's make_vec_env over "hmc_gym/Agent-v0" with its defaults
# (render_mode="rgb_array", DummyVecEnv and SubprocVecEnv), SuperSuit's
# concat_vec_envs_v1(..., num_cpus=2, base_class="stable_baselines3") over
# parallel_env, hmc_gym.sb3.VecEnv (the native vector env, no adapter to
# write) pickled, and a short PPO learn on it (examples/gym/check_sb3.py).
#
#     examples/gym/check_sb3.sh [VENV]      # default VENV: target/sb3-venv
#
# It installs torch and stable-baselines3 from PyPI (torch's wheel is large:
# about 3 GB with its CUDA libraries, a few minutes) and builds hmc_gym from
# crates/gym (a Rust toolchain, about 3 min).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
venv=${1:-$root/target/sb3-venv}
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/pip" install -q torch "stable-baselines3==2.9.2" "maturin==1.16.0" "supersuit==3.11.0"
PATH="$venv/bin:$PATH" "$venv/bin/pip" install -q --no-build-isolation --force-reinstall --no-deps "$root/crates/gym"
"$venv/bin/pip" install -q "$root/crates/gym"   # its dependencies (numpy, gymnasium, pettingzoo)
"$venv/bin/python" "$root/examples/gym/check_sb3.py"
