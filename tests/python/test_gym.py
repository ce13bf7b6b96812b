"""The environments of hmc_gym against the project's own trial (`hmc
simulate`) and against the ecosystem's conformance tests. Run by tests/gym.rs
in the tests' virtual environment; HMC names the `hmc` binary of the build."""

import json
import os
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import hmc_gym

HMC = os.environ["HMC"]

#: A short learning trial: 3 s, figures over the last second.
SHORT = {"trial.duration_s": 3.0, "trial.metrics_window_s": 1.0}
LEARNING = {"trial.phases": [{"start_s": 0.0, "mode": "learning"}]}


def simulate(*args):
    """`hmc simulate --json ARGS` as a dict."""
    out = subprocess.run([HMC, "simulate", "--json", *args], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def cli_set(overrides):
    """`--set` arguments for the keys of a `set` dict whose values are TOML text."""
    return [word for key, text in overrides.items() for word in ("--set", f"{key}={text}")]


def run_two_rlnns(seed, set):
    """An episode of parallel_env driven by two Rlnns; the last infos and the
    number of steps."""
    env = hmc_gym.parallel_env(set=set)
    observations, _ = env.reset(seed=seed)
    learners = {a: hmc_gym.Rlnn(agent=i + 1, seed=seed, set=set) for i, a in enumerate(hmc_gym.AGENTS)}
    steps = 0
    while env.agents:
        actions = {a: learners[a](observations[a]) for a in env.agents}
        observations, rewards, terminated, truncated, infos = env.step(actions)
        steps += 1
        for a in hmc_gym.AGENTS:
            # The reward of eq. (6) is the one the learner earns at its next tick.
            assert 0.0 <= rewards[a] <= 1.0
    assert all(truncated.values()) and not any(terminated.values())
    assert infos["agent_1"] == infos["agent_2"]
    assert infos["agent_1"].pop("cost") == 0.0
    return infos["agent_1"], steps


@pytest.mark.parametrize(
    "seed, extra",
    [
        (0, {}),
        # Seed 9's learners reach the envelope (122 cuts with today's bits).
        (9, {}),
        (7, {"agent.hidden_units": 6}),
        # A narrow envelope: the RLNN's draws are cut to it thousands of times.
        (3, {"agent.dx_max_mm": 0.3}),
    ],
)
def test_two_rlnns_in_the_parallel_env_are_hmc_simulate_bit_for_bit(seed, extra):
    set = {**LEARNING, **extra}
    figures, steps = run_two_rlnns(seed, set)
    expected = simulate("--learning=on", f"--seed={seed}", *cli_set({k: str(v) for k, v in extra.items()}))
    assert steps == 12_000
    assert figures == expected
    assert figures["seed"] == seed
    if seed == 9:
        assert figures["envelope_hits"] > 0, figures
    if "agent.dx_max_mm" in extra:
        assert figures["envelope_hits"] > 1000, figures
    else:
        # It learned: far below the baseline's 8.7 N.
        assert 0.3 < figures["rms_interaction_n"] < 4.0, figures


def test_the_configured_schedule_and_a_config_file_reach_the_learner(tmp_path):
    # The typical trial (off, learning, frozen) from a file, shortened by `set`.
    path = tmp_path / "short.toml"
    path.write_text("[trial]\nduration_s = 30.0\nphases = [{start_s = 0.0, mode = \"off\"}, "
                    "{start_s = 5.0, mode = \"learning\"}, {start_s = 25.0, mode = \"frozen\"}]\n")
    env = hmc_gym.parallel_env(config=str(path), set={"trial.metrics_window_s": 5.0})
    observations, _ = env.reset(seed=11)
    learners = {a: hmc_gym.Rlnn(agent=i + 1, seed=11, config=str(path),
                                set={"trial.metrics_window_s": 5.0}) for i, a in enumerate(hmc_gym.AGENTS)}
    while env.agents:
        observations, _, _, _, infos = env.step({a: learners[a](observations[a]) for a in env.agents})
    expected = simulate(f"--config={path}", "--seed=11", "--set", "trial.metrics_window_s=5.0")
    assert infos["agent_1"].pop("cost") == 0.0
    assert infos["agent_1"] == expected
    assert learners["agent_1"].tick == 3000
    assert learners["agent_1"].last["mu_mm"] != 0.0


def test_the_parallel_env_passes_pettingzoo_api_and_seed_tests():
    env = hmc_gym.parallel_env(set=SHORT)
    parallel_api_test(env, num_cycles=1000)
    parallel_seed_test(lambda: hmc_gym.parallel_env(set=SHORT), num_cycles=500)


def test_the_agent_env_passes_gymnasium_check_env():
    for other in ("rlnn", "off"):
        env = gymnasium.make("hmc_gym/Agent-v0", agent=2, other=other, set=SHORT, render_mode="ansi")
        check_env(env.unwrapped, skip_render_check=False)
        assert "F2" in env.unwrapped.render() or env.unwrapped.render() is None


@pytest.mark.parametrize(
    "other, extra",
    [
        # Agent 2 the RLNN inside: the same figures as both RLNNs in process.
        ("rlnn", []),
        # Agent 2 off: the run of `trial.switched_off=[2]`.
        ("off", ["--set", "trial.switched_off=[2]"]),
    ],
)
def test_agent_1_from_python_beside_agent_2_inside_is_the_trial_in_process(other, extra):
    set = {**LEARNING, "trial.duration_s": 20.0, "trial.metrics_window_s": 5.0}
    env = gymnasium.make("hmc_gym/Agent-v0", agent=1, other=other, set=set)
    observation, _ = env.reset(seed=5)
    learner = hmc_gym.Rlnn(agent=1, seed=5, set=set)
    truncated = False
    while not truncated:
        observation, _, terminated, truncated, info = env.step(learner(observation))
        assert not terminated
        assert info["cost"] == 0.0
    assert info.pop("cost") == 0.0
    assert info == simulate("--learning=on", "--seed=5", "--duration=20", "--set", "trial.metrics_window_s=5.0",
                            *extra)


def short_vectors(num_envs, other, threads=1):
    """The native vector env and Gymnasium's own SyncVectorEnv of the same env,
    the safety limits counted only, the step limit at half the envelope: the
    random actions cross it often, and SyncVectorEnv cannot batch a trip's
    agent (an int) beside the null one of a truncation's safety record at the
    same step."""
    # 20 steps an episode
    set = {"trial.duration_s": 0.2, "trial.metrics_window_s": 0.1, "safety.enabled": False,
           "safety.max_dx_step_mm": 10.0}
    native = gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=num_envs, vectorization_mode="vector_entry_point",
                                other=other, set=set, threads=threads)
    reference = gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=num_envs, vectorization_mode="sync",
                                   other=other, set=set)
    return native, reference


def assert_same(a, b, where):
    for name, x, y in zip(("observations", "rewards", "terminated", "truncated"), a[:4], b[:4]):
        np.testing.assert_array_equal(x, y, err_msg=f"{name} at {where}")
        assert x.dtype == y.dtype, (name, x.dtype, y.dtype)
    assert_same_infos(a[4], b[4], where)


def assert_same_infos(a, b, where):
    """Vector infos equal, key by key (nested ones too), arrays and their dtypes
    (but the figures' seed, uint64 in the native vector env where Gymnasium's
    SyncVectorEnv makes int64 of a Python int, and fails above 2**63)."""
    assert a.keys() == b.keys(), where
    for key in a:
        if isinstance(a[key], dict):
            assert_same_infos(a[key], b[key], f"{where}, info {key}")
        else:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"info {key} at {where}")
            if key == "seed" and a[key].dtype != b[key].dtype:
                assert (a[key].dtype, b[key].dtype) == (np.uint64, np.int64), where
            else:
                assert a[key].dtype == b[key].dtype, (where, key, a[key].dtype, b[key].dtype)


@pytest.mark.parametrize("other, threads", [("rlnn", 1), ("off", 2)])
def test_the_native_vector_env_steps_and_autoresets_as_gymnasiums_sync_vector_env(other, threads):
    native, reference = short_vectors(11, other, threads)
    assert native.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    a, b = native.reset(seed=40), reference.reset(seed=40)
    np.testing.assert_array_equal(a[0], b[0])
    rng = np.random.default_rng(0)
    ends = costs = 0
    for step in range(65):
        actions = rng.uniform(-10, 10, size=(11, 1))
        if step == 30:
            # Three environments reset by hand mid-episode: they go on alone.
            mask = np.zeros(11, dtype=np.bool_)
            mask[[1, 5, 9]] = True
            a, b = native.reset(options={"reset_mask": mask}), reference.reset(options={"reset_mask": mask})
            np.testing.assert_array_equal(a[0], b[0])
        a, b = native.step(actions), reference.step(actions)
        assert_same(a, b, f"step {step}")
        ends += int(a[3].sum())
        costs += int(a[4]["cost"].sum())
        assert not a[2].any(), step
        if "rms_interaction_n" in a[4]:
            assert a[4]["_rms_interaction_n"].sum() == a[3].sum()
    assert ends >= 2 * 11, ends
    assert costs > 100, costs
    assert native.unwrapped._vec.alone == 3
    assert native.unwrapped.seeds == [env.unwrapped._trial.seed for env in reference.unwrapped.envs]


def test_bad_input_is_a_clear_python_error():
    env = hmc_gym.parallel_env(set=SHORT)
    env.reset(seed=1)
    with pytest.raises(ValueError, match="agent_2 is NaN"):
        env.step({"agent_1": np.array([0.0]), "agent_2": np.array([np.nan])})
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step({"agent_1": np.zeros(3), "agent_2": np.zeros(1)})
    with pytest.raises(KeyError, match="agent_2"):
        env.step({"agent_1": np.zeros(1)})
    with pytest.raises(TypeError, match="expected a number"):
        env.step({"agent_1": "left", "agent_2": 0.0})
    # The refused steps changed nothing: the trial is where it was.
    assert env.step({"agent_1": 0.0, "agent_2": 0.0})[0]["agent_1"].shape == (2,)
    with pytest.raises(ValueError, match="agent.hiden_units|hiden_units"):
        hmc_gym.parallel_env(set={"agent.hiden_units": 4})
    with pytest.raises(ValueError, match="agent.hidden_units"):
        hmc_gym.Rlnn(agent=1, set={"agent.hidden_units": 0})
    with pytest.raises(TypeError, match="no TOML form"):
        hmc_gym.parallel_env(set={"trial.duration_s": object()})
    with pytest.raises(ValueError, match="no-such.toml"):
        hmc_gym.parallel_env(config="no-such.toml")
    with pytest.raises(ValueError, match="seed=-1"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="agent=3"):
        gymnasium.make("hmc_gym/Agent-v0", agent=3)
    with pytest.raises(ValueError, match="other="):
        gymnasium.make("hmc_gym/Agent-v0", other="ppo")
    vec = gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=4, vectorization_mode="vector_entry_point", set=SHORT)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3, 1\)"):
        vec.step(np.zeros((3, 1)))
    with pytest.raises(ValueError, match="environment 2 is inf"):
        vec.step(np.array([0.0, 0.0, np.inf, 0.0]))
    with pytest.raises(RuntimeError, match="reset"):
        done = hmc_gym.parallel_env(set={"trial.duration_s": 0.01, "trial.metrics_window_s": 0.01})
        done.reset(seed=0)
        done.step({"agent_1": 0.0, "agent_2": 0.0})
        done.step({"agent_1": 0.0, "agent_2": 0.0})


# Safety: cost and trips.

#: A 3-s learning trial whose sensor 1 reads 500 N (above max_force_n, 300 N)
#: at 1.234 s: tick 123, the tick nearest.
SPIKE = {**LEARNING, "trial.duration_s": 3.0, "trial.metrics_window_s": 1.0,
         "faults.force_spike": {"agent": 1, "at_s": 1.234, "force_n": 500.0}}
SPIKE_TICK = 123
#: The fields of a trip, as the safety record of `hmc simulate --json` has them too.
TRIP_FIELDS = ("cause", "agent", "tick", "time_s", "value", "limit", "from")


def simulate_tripped(seed, set):
    """`hmc simulate --json` of the learning trial of `set` with `seed`, which
    the safety layer stops (exit code 3): its safety record."""
    args = cli_set({k: toml(v) for k, v in set.items()})
    out = subprocess.run([HMC, "simulate", "--json", f"--seed={seed}", *args],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 3, out.stderr
    safety = json.loads(out.stdout)["safety"]
    assert safety["tripped"], safety
    return safety


def toml(value):
    """A `set` value as TOML text, as `--set` takes it."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(toml(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def test_a_force_spike_trips_the_agent_env_at_its_tick_as_in_process():
    env = gymnasium.make("hmc_gym/Agent-v0", agent=1, other="rlnn", set=SPIKE)
    observation, info = env.reset(seed=5)
    assert info == {"cost": 0.0}
    learner = hmc_gym.Rlnn(agent=1, seed=5, set=SPIKE)
    costs, forces = [], []
    terminated = truncated = False
    while not (terminated or truncated):
        observation, _, terminated, truncated, info = env.step(learner(observation))
        costs.append(info["cost"])
        forces.append(observation[0])
    assert terminated and not truncated
    # The step of tick 123 ends it: the one after the agent saw the spike.
    assert len(costs) == SPIKE_TICK + 1
    assert forces[SPIKE_TICK - 1] == 500.0
    assert costs[-1] == 1.0 and {*costs[:-1]} == {0.0}
    safety = info["safety"]
    assert safety["cause"] == "max_force_n", safety
    assert (safety["agent"], safety["tick"], safety["value"], safety["limit"]) == (1, SPIKE_TICK, 500.0, 150.0)
    assert safety["from"] is None
    # The trial in process (hmc simulate) trips at the same tick, the same way.
    expected = simulate_tripped(5, SPIKE)
    assert safety == {k: expected[k] for k in TRIP_FIELDS}


@pytest.mark.parametrize(
    "fault",
    [
        {"faults.force_spike": {"agent": 2, "at_s": 0.5, "force_n": -400.0}},
        # A frozen sensor trips after stale_ticks (20) identical readings.
        {"faults.sensor_freeze": {"agent": 1, "at_s": 0.8}},
    ],
)
def test_a_trip_terminates_both_agents_of_the_parallel_env_as_in_process(fault):
    overrides = {**{k: v for k, v in SPIKE.items() if k != "faults.force_spike"}, **fault}
    env = hmc_gym.parallel_env(set=overrides)
    observations, infos = env.reset(seed=2)
    assert infos == {a: {"cost": 0.0} for a in hmc_gym.AGENTS}
    learners = {a: hmc_gym.Rlnn(agent=i + 1, seed=2, set=overrides) for i, a in enumerate(hmc_gym.AGENTS)}
    costs = []
    while env.agents:
        observations, _, terminated, truncated, infos = env.step({a: learners[a](observations[a]) for a in env.agents})
        assert infos["agent_1"]["cost"] == infos["agent_2"]["cost"]
        costs.append(infos["agent_1"]["cost"])
    assert terminated == {a: True for a in hmc_gym.AGENTS}
    assert truncated == {a: False for a in hmc_gym.AGENTS}
    assert infos["agent_1"] == infos["agent_2"]
    expected = simulate_tripped(2, overrides)
    assert infos["agent_1"]["safety"] == {k: expected[k] for k in TRIP_FIELDS}
    assert len(costs) == expected["tick"] + 1
    assert costs[-1] == 1.0 and {*costs[:-1]} == {0.0}
    if "faults.force_spike" in fault:
        assert (expected["tick"], expected["cause"], expected["agent"]) == (50, "max_force_n", 2)
    else:
        # The reading of tick 79 repeated from tick 80: the 20th at tick 98.
        assert (expected["tick"], expected["cause"], expected["agent"]) == (98, "stale_ticks", 1)


def test_the_native_vector_env_trips_costs_and_resets_as_gymnasiums_sync_vector_env():
    native = gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=11, vectorization_mode="vector_entry_point",
                                other="rlnn", set=SPIKE)
    reference = gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=11, vectorization_mode="sync",
                                   other="rlnn", set=SPIKE)
    a, b = native.reset(seed=60), reference.reset(seed=60)
    np.testing.assert_array_equal(a[0], b[0])
    assert_same_infos(a[1], b[1], "reset")
    np.testing.assert_array_equal(a[1]["cost"], np.zeros(11))
    rng = np.random.default_rng(1)
    for step in range(SPIKE_TICK + 3):
        actions = rng.uniform(-1, 1, size=(11, 1))
        a, b = native.step(actions), reference.step(actions)
        assert_same(a, b, f"step {step}")
        infos = a[4]
        assert infos["_cost"].all()
        if step == SPIKE_TICK:
            # Every environment trips at the spike's tick, and costs 1 there.
            assert a[2].all() and not a[3].any()
            np.testing.assert_array_equal(infos["cost"], np.ones(11))
            assert list(infos["safety"]["cause"]) == ["max_force_n"] * 11
            np.testing.assert_array_equal(infos["safety"]["tick"], [SPIKE_TICK] * 11)
            assert infos["_safety"].all()
        else:
            # Before, and at the autoreset of the step after: no cost, no end.
            assert not a[2].any() and not a[3].any(), step
            np.testing.assert_array_equal(infos["cost"], np.zeros(11), err_msg=f"step {step}")
            assert "safety" not in infos


def test_with_safety_disabled_a_crossed_limit_costs_but_does_not_end_the_episode():
    set = {**SPIKE, "safety.enabled": False}
    env = gymnasium.make("hmc_gym/Agent-v0", agent=2, other="off", set=set)
    env.reset(seed=0)
    costs = []
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(np.array([0.0]))
        costs.append(info["cost"])
    assert truncated and not terminated
    assert len(costs) == 300
    assert [k for k, c in enumerate(costs) if c != 0.0] == [SPIKE_TICK]
    assert costs[SPIKE_TICK] == 1.0
    assert info["safety"]["enabled"] is False and info["safety"]["tripped"] is False
    assert info["safety"]["margins"]["max_force_n"]["seen"][0] == 500.0
    # The same in the vector env.
    vec = gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=3, vectorization_mode="vector_entry_point",
                             other="off", set=set)
    vec.reset(seed=0)
    for step in range(300):
        _, _, terminated, truncated, infos = vec.step(np.zeros(3))
        assert not terminated.any()
        np.testing.assert_array_equal(infos["cost"], np.full(3, 1.0 if step == SPIKE_TICK else 0.0))
    assert truncated.all()


def test_a_trip_at_the_step_others_truncate_is_batched_as_gymnasiums_sync_vector_env():
    # 20 steps an episode; environment 4 steps its correction by 16 mm (above
    # a max_dx_step_mm of 10) at the last step, while the others truncate.
    set = {"trial.duration_s": 0.2, "trial.metrics_window_s": 0.1, "safety.max_dx_step_mm": 10.0}
    make = lambda mode: gymnasium.make_vec("hmc_gym/Agent-v0", num_envs=5, vectorization_mode=mode,
                                           other="off", set=set)
    native, reference = make("vector_entry_point"), make("sync")
    native.reset(seed=3), reference.reset(seed=3)
    for step in range(20):
        actions = np.zeros(5)
        actions[4] = 8.0 if step == 19 else -8.0 if step > 0 else 0.0
        a, b = native.step(actions), reference.step(actions)
        assert_same(a, b, f"step {step}")
    np.testing.assert_array_equal(a[2], [False] * 4 + [True])
    np.testing.assert_array_equal(a[3], [True] * 4 + [False])
    assert a[4]["safety"]["cause"][4] == "max_dx_step_mm" and a[4]["safety"]["tick"][4] == 19
    assert a[4]["safety"]["agent"][4] == 2 and not a[4]["safety"]["tripped"][0]
    np.testing.assert_array_equal(a[4]["cost"], [0.0] * 4 + [1.0])


# Pickling: every object continues bit for bit as the original.

#: 3-s episodes (300 steps), the RLNN inside learning.
PICKLE_SET = {"trial.duration_s": 3.0, "trial.metrics_window_s": 1.0}


def copies(obj):
    """`obj` through pickle, cloudpickle and copy.deepcopy."""
    import copy
    import pickle

    import cloudpickle

    return [pickle.loads(pickle.dumps(obj)), cloudpickle.loads(cloudpickle.dumps(obj)), copy.deepcopy(obj)]


def assert_equal_steps(a, b, where):
    """Two results of a step (tuples of arrays, numbers, dicts) equal, bit for bit."""
    assert type(a) is type(b), where
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_equal_steps(a[key], b[key], f"{where}, {key}")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_equal_steps(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, float) and np.isnan(a):
        assert np.isnan(b), where
    else:
        assert a == b, where


@pytest.mark.parametrize("at", [0, 1, 137, 299])
def test_a_pickled_agent_env_continues_bit_for_bit_at_any_point(at):
    env = gymnasium.make("hmc_gym/Agent-v0", agent=2, other="rlnn", set=PICKLE_SET, learning="on")
    env.reset(seed=21)
    rng = np.random.default_rng(at)
    actions = rng.uniform(-10, 10, size=(300, 1))
    for k in range(at):
        env.step(actions[k])
    twins = copies(env)
    steps = 0
    for k in range(at, 300):
        expected = env.step(actions[k])
        for i, twin in enumerate(twins):
            assert_equal_steps(twin.step(actions[k]), expected, f"copy {i}, step {k}")
        steps += 1
    assert expected[3] and "rms_interaction_n" in expected[4]
    assert steps == 300 - at
    # A copy after the end resets as the original does (the same seed stream).
    for twin in copies(env):
        assert_equal_steps(twin.reset(), env.reset(), "reset after the end")
        env = twin


@pytest.mark.parametrize("at", [0, 150, 300])
def test_a_pickled_parallel_env_and_its_rlnns_continue_bit_for_bit(at):
    env = hmc_gym.parallel_env(set=PICKLE_SET, learning="on")
    observations, _ = env.reset(seed=4)
    learners = {a: hmc_gym.Rlnn(agent=i + 1, seed=4, set=PICKLE_SET, learning="on")
                for i, a in enumerate(hmc_gym.AGENTS)}
    for _ in range(at):
        result = env.step({a: learners[a](observations[a]) for a in env.agents})
        observations = result[0]
    twins = [(e, l) for e, l in zip(copies(env), copies(learners))]
    assert all(t[1]["agent_1"].tick == at and t[1]["agent_1"].last == learners["agent_1"].last for t in twins)
    twin_observations = [observations] * len(twins)
    while env.agents:
        result = env.step({a: learners[a](observations[a]) for a in env.agents})
        observations = result[0]
        for i, (twin, twin_learners) in enumerate(twins):
            got = twin.step({a: twin_learners[a](twin_observations[i][a]) for a in twin.agents})
            twin_observations[i] = got[0]
            assert_equal_steps(got, result, f"copy {i}, tick {learners['agent_1'].tick}")
            assert twin_learners["agent_2"].last == learners["agent_2"].last
    if at == 300:
        assert learners["agent_1"].tick == 300
    else:
        assert all(result[3].values()) and "rms_interaction_n" in result[4]["agent_1"]


@pytest.mark.parametrize("at, threads", [(0, 1), (19, 2), (37, 1)])
def test_a_pickled_vector_env_continues_bit_for_bit_through_autoresets(at, threads):
    native, _ = short_vectors(11, "rlnn", threads)
    native.reset(seed=40)
    rng = np.random.default_rng(3)
    actions = rng.uniform(-10, 10, size=(at + 45, 11, 1))
    mask = np.zeros(11, dtype=np.bool_)
    mask[[1, 5, 9]] = True
    for step in range(at):
        if step == 30:
            native.reset(options={"reset_mask": mask})
        native.step(actions[step])
    twins = copies(native)
    assert [t.unwrapped.threads for t in twins] == [threads] * 3
    ends = 0
    for step in range(at, at + 45):
        if step == 30:
            expected = native.reset(options={"reset_mask": mask})
            for i, twin in enumerate(twins):
                assert_equal_steps(twin.reset(options={"reset_mask": mask}), expected, f"copy {i}, reset")
        expected = native.step(actions[step])
        ends += int(expected[3].sum())
        for i, twin in enumerate(twins):
            assert_same(twin.step(actions[step]), expected, f"copy {i} taken at {at}, step {step}")
    assert ends >= 11
    assert [t.unwrapped._vec.alone for t in twins] == [native.unwrapped._vec.alone] * 3
    assert [t.unwrapped.seeds for t in twins] == [native.unwrapped.seeds] * 3


def test_subprocess_factories_make_the_env_without_a_prior_import():
    # A fresh interpreter that never imported hmc_gym: "hmc_gym:" imports it.
    code = ("import sys, gymnasium\n"
            "assert 'hmc_gym' not in sys.modules\n"
            "try:\n"
            "    gymnasium.make('hmc_gym/Agent-v0')\n"
            "    raise SystemExit('made without the namespace')\n"
            "except gymnasium.error.NamespaceNotFound:\n"
            "    pass\n"
            "env = gymnasium.make('hmc_gym:hmc_gym/Agent-v0', other='off')\n"
            "print(env.reset(seed=3)[0].tolist())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    expected = gymnasium.make("hmc_gym/Agent-v0", other="off").reset(seed=3)[0].tolist()
    assert json.loads(out.stdout) == expected


def step_alike(first, second, seed, rng, width):
    """Resets two vector envs of `width` environments with `seed` and steps
    both 310 times with the same random actions (from generator seed `rng`),
    asserting the same observations, rewards and ends; the pairs of steps."""
    np.testing.assert_array_equal(first.reset(seed=seed)[0], second.reset(seed=seed)[0])
    actions = np.random.default_rng(rng)
    steps = []
    for _ in range(310):
        action = actions.uniform(-10, 10, size=(width, 1))
        a, b = first.step(action), second.step(action)
        for x, y in zip(a[:4], b[:4]):
            np.testing.assert_array_equal(x, y)
        steps.append((a, b))
    return steps


def test_an_async_vector_env_of_spawned_processes_steps_as_the_sync_one():
    # Each process is spawned (no fork): its factory is cloudpickled and
    # imports hmc_gym by the "hmc_gym:" prefix, as SB3's SubprocVecEnv does.
    factory = lambda: gymnasium.make("hmc_gym:hmc_gym/Agent-v0", other="rlnn", set=PICKLE_SET, learning="on")
    spawned = gymnasium.vector.AsyncVectorEnv([factory] * 2, context="spawn")
    reference = gymnasium.vector.SyncVectorEnv([factory] * 2)
    try:
        steps = step_alike(spawned, reference, seed=8, rng=2, width=2)
        for a, b in steps:
            assert_same_infos(a[4], b[4], "async")
        assert sum("rms_interaction_n" in a[4] for a, _ in steps) == 1
    finally:
        spawned.close()


def test_rgb_array_renders_a_picture_of_the_actuators_and_the_object():
    # Stable-Baselines3's make_vec_env asks for render_mode="rgb_array".
    env = gymnasium.make("hmc_gym/Agent-v0", other="off", render_mode="rgb_array", set=SHORT)
    check_env(env.unwrapped, skip_render_check=False)
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (96, 256, 3) and first.dtype == np.uint8
    for _ in range(150):
        env.step(np.array([10.0]))  # pushes on the object for 1.5 s
    later = env.render()
    assert later.shape == first.shape and (later != first).any()
    parallel = hmc_gym.parallel_env(render_mode="rgb_array", set=SHORT)
    assert parallel.render() is None
    parallel.reset(seed=0)
    np.testing.assert_array_equal(parallel.render(), first)
    with pytest.raises(ValueError, match="render_mode='human'"):
        hmc_gym.AgentEnv(render_mode="human")


def test_strict_inputs_are_clear_python_errors_naming_the_argument():
    env = gymnasium.make("hmc_gym/Agent-v0", other="off", set=SHORT)
    with pytest.raises(RuntimeError, match="before reset"):
        env.unwrapped.step(np.array([0.0]))
    env.reset(seed=0)
    for bad in ("1.0", b"1", True, None, [[1.0, 2.0]], object()):
        with pytest.raises((TypeError, ValueError), match="action of agent_2"):
            env.unwrapped.step(bad)
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.unwrapped.step(np.array([0.0]))
    with pytest.raises(RuntimeError, match="closed"):
        env.unwrapped.reset()

    parallel = hmc_gym.parallel_env(set=SHORT)
    parallel.reset(seed=0)
    with pytest.raises(KeyError, match="agent_3"):
        parallel.step({"agent_1": 0.0, "agent_2": 0.0, "agent_3": 0.0})
    with pytest.raises(TypeError, match="action of agent_1"):
        parallel.step({"agent_1": "1.0", "agent_2": 0.0})
    parallel.close()
    with pytest.raises(RuntimeError, match="closed"):
        parallel.step({"agent_1": 0.0, "agent_2": 0.0})

    for bad in ([1, 2, 3], "ab", [1.0], 5.0, ["1", 2.0], [True, 0.0]):
        with pytest.raises(TypeError, match="observation"):
            hmc_gym.Rlnn(agent=1)(bad)
    assert hmc_gym.Rlnn(agent=1)(np.array([0.5, 0.4])).shape == (1,)
    assert hmc_gym.Rlnn(agent=1)((0.5, 0.4)).shape == (1,)

    for make in (lambda a: gymnasium.make("hmc_gym/Agent-v0", agent=a),
                 lambda a: hmc_gym.Rlnn(agent=a),
                 lambda a: hmc_gym.AgentVectorEnv(2, agent=a)):
        for bad in (2.0, "2", True):
            with pytest.raises(TypeError, match="agent="):
                make(bad)
        with pytest.raises(ValueError, match="agent=3"):
            make(3)

    # One rule for seeds: 0 <= seed < 2**64, an int.
    for reset in (lambda s: hmc_gym.Rlnn(agent=1, seed=s),
                  lambda s: hmc_gym.parallel_env(set=SHORT).reset(seed=s),
                  lambda s: gymnasium.make("hmc_gym/Agent-v0", set=SHORT).reset(seed=s),
                  lambda s: hmc_gym.AgentVectorEnv(1, set=SHORT).reset(seed=s)):
        for bad in (-1, 2**64):
            with pytest.raises(ValueError, match=r"expected 0 <= seed < 2\*\*64"):
                reset(bad)
        for bad in (1.0, True, "3"):
            with pytest.raises(TypeError, match="seed="):
                reset(bad)
        reset(np.uint64(2**64 - 1))
    assert hmc_gym.Rlnn(agent=1, seed=2**64 - 1).seed == 2**64 - 1

    with pytest.raises(ValueError, match='learning="sometimes": expected None'):
        hmc_gym.parallel_env(learning="sometimes")
    with pytest.raises(TypeError, match="learning=1"):
        hmc_gym.AgentVectorEnv(2, learning=1)
    with pytest.raises(ValueError, match="learning="):
        hmc_gym.Rlnn(agent=1, learning="sometimes")
    with pytest.raises(TypeError, match="normalize="):
        gymnasium.make("hmc_gym/Agent-v0", normalize="yes")

    vec = hmc_gym.AgentVectorEnv(3, set=SHORT)
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros(3))
    vec.reset(seed=0)
    with pytest.raises(TypeError, match="dtype"):
        vec.step(np.array(["1.0", "0", "0"]))
    vec.close()
    with pytest.raises(RuntimeError, match="closed"):
        vec.step(np.zeros(3))
    with pytest.warns(RuntimeWarning, match="threads=64"):
        hmc_gym.AgentVectorEnv(2, threads=64)


def test_vector_seeds_up_to_2_to_the_64_reach_the_infos_as_uint64():
    set = {"trial.duration_s": 0.05, "trial.metrics_window_s": 0.05}
    vec = hmc_gym.AgentVectorEnv(3, other="rlnn", set=set)
    first = 2**64 - 3
    vec.reset(seed=first)
    with pytest.raises(ValueError, match="2\\*\\*64"):
        vec.reset(seed=2**64 - 2)
    for _ in range(5):
        _, _, _, truncated, infos = vec.step(np.zeros(3))
    assert truncated.all()
    assert infos["seed"].dtype == np.uint64
    assert infos["seed"].tolist() == [first, first + 1, first + 2]
    # The next episodes take their streams' draws, below 2**63.
    vec.step(np.zeros(3))
    assert all(s < 2**63 for s in vec.seeds) and len(set_of(vec.seeds)) == 3


def set_of(values):
    return {*values}


@pytest.mark.parametrize("learning", ["off", "on", "typical", "frozen"])
def test_learning_is_hmc_simulates_schedule_bit_for_bit(learning):
    set = {"trial.duration_s": 20.0, "trial.metrics_window_s": 5.0}
    env = hmc_gym.parallel_env(set=set, learning=learning)
    observations, _ = env.reset(seed=6)
    learners = {a: hmc_gym.Rlnn(agent=i + 1, seed=6, set=set, learning=learning)
                for i, a in enumerate(hmc_gym.AGENTS)}
    while env.agents:
        observations, _, _, _, infos = env.step({a: learners[a](observations[a]) for a in env.agents})
    assert infos["agent_1"].pop("cost") == 0.0
    expected = simulate(f"--learning={learning}", "--seed=6", "--duration=20", "--set", "trial.metrics_window_s=5.0")
    assert infos["agent_1"] == expected
    # The RLNN inside Agent-v0 and the vector env follow the same schedule.
    agent_env = gymnasium.make("hmc_gym/Agent-v0", agent=1, other="rlnn", set=set, learning=learning)
    observation, _ = agent_env.reset(seed=6)
    learner = hmc_gym.Rlnn(agent=1, seed=6, set=set, learning=learning)
    truncated = False
    while not truncated:
        observation, _, _, truncated, info = agent_env.step(learner(observation))
    info.pop("cost")
    assert info == expected
    vec = hmc_gym.AgentVectorEnv(1, agent=1, other="rlnn", set=set, learning=learning)
    observations, _ = vec.reset(seed=6)
    learner = hmc_gym.Rlnn(agent=1, seed=6, set=set, learning=learning)
    truncated = np.array([False])
    while not truncated[0]:
        observations, _, _, truncated, infos = vec.step(learner(observations[0]))
    assert infos["rms_interaction_n"][0] == expected["rms_interaction_n"]


def test_normalized_spaces_scale_the_physical_ones_exactly():
    physical = gymnasium.make("hmc_gym/Agent-v0", other="rlnn", set=SHORT)
    normal = gymnasium.make("hmc_gym/Agent-v0", other="rlnn", set=SHORT, normalize=True)
    assert normal.action_space == gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)
    assert normal.observation_space.dtype == np.float32
    check_env(normal.unwrapped)
    a, _ = physical.reset(seed=2)
    b, _ = normal.reset(seed=2)
    rng = np.random.default_rng(5)
    for _ in range(300):
        action = rng.uniform(-1, 1, size=(1,)).astype(np.float32)
        a, r_a, term_a, trunc_a, info_a = physical.step(action.astype(np.float64) * 10.0)
        b, r_b, term_b, trunc_b, info_b = normal.step(action)
        assert b.dtype == np.float32
        np.testing.assert_array_equal(b, (a / hmc_gym.FORCE_SCALE_N).astype(np.float32))
        assert (r_a, term_a, trunc_a) == (r_b, term_b, trunc_b)
    assert trunc_b and info_a == info_b
    vec = hmc_gym.AgentVectorEnv(4, other="rlnn", set=SHORT, normalize=True)
    obs, _ = vec.reset(seed=2)
    assert obs.dtype == np.float32 and vec.single_action_space.high[0] == 1.0
    obs, rewards, *_ = vec.step(np.full((4, 1), 0.5, dtype=np.float32))
    reference = hmc_gym.AgentVectorEnv(4, other="rlnn", set=SHORT)
    reference.reset(seed=2)
    ref_obs, ref_rewards, *_ = reference.step(np.full(4, 5.0))
    np.testing.assert_array_equal(obs, (ref_obs / 10.0).astype(np.float32))
    np.testing.assert_array_equal(rewards, ref_rewards)
    par = hmc_gym.parallel_env(set=SHORT, normalize=True)
    obs, _ = par.reset(seed=2)
    assert obs["agent_1"].dtype == np.float32 and par.action_space("agent_1").high[0] == 1.0
    obs, *_ = par.step({"agent_1": np.array([0.5], dtype=np.float32), "agent_2": -0.25})
    assert obs["agent_2"].dtype == np.float32


def test_evaluate_gives_the_papers_metric_on_the_seeds_named():
    set = {"trial.duration_s": 5.0, "trial.metrics_window_s": 2.0}
    result = hmc_gym.evaluate(lambda observation: np.array([0.0]), seeds=[1, 2], set=set)
    expected = [simulate("--learning=on", f"--seed={s}", "--duration=5", "--set", "trial.metrics_window_s=2.0",
                         "--set", "trial.switched_off=[1,2]")["rms_interaction_n"] for s in (1, 2)]
    assert result["rms_interaction_n"] == expected
    assert (result["seeds"], result["other"], result["agent"]) == ([1, 2], "off", 2)
    rlnn = hmc_gym.evaluate(lambda seed: hmc_gym.Rlnn(agent=2, seed=seed, set=set, learning="on"), seeds=[1],
                            set=set, per_episode=True)
    assert rlnn["rms_interaction_n"] != expected[:1]


def test_supersuits_vector_envs_in_processes_step_as_in_process():
    import supersuit

    def make(num_cpus):
        env = supersuit.pettingzoo_env_to_vec_env_v1(hmc_gym.parallel_env(set=PICKLE_SET, learning="on"))
        return supersuit.concat_vec_envs_v1(env, 2, num_cpus=num_cpus, base_class="gymnasium")

    processes, here = make(2), make(0)
    try:
        assert type(processes).__name__ == "ProcConcatVec"
        steps = step_alike(processes, here, seed=3, rng=0, width=4)
        assert sum(int(a[3].sum()) for a, _ in steps) == 4
    finally:
        processes.close()


def test_a_tampered_pickle_is_refused_with_a_clear_error():
    import pickle

    from hmc_gym import _native

    env = hmc_gym.parallel_env(set=PICKLE_SET)
    env.reset(seed=1)
    env.step({"agent_1": 0.0, "agent_2": 0.0})
    restore, (config, seats, stream, seeds, actions) = env._trial.__reduce__()
    assert restore is _native._restore_trial and len(actions) == 16
    restore(config, seats, stream, seeds, actions)  # the state as it is rebuilds
    for bad, match in [
        ((config, seats, stream, seeds, actions[:-1]), "not whole 8-byte floats"),
        ((config, seats, stream, seeds, actions[:8]), "not pairs"),
        ((config, seats, stream, [1, 2], actions), "2 seeds for 1 lanes"),
        ((config, seats, stream, seeds, actions * 301), "more than the 300"),
        ((config, ["external", "ppo"], stream, seeds, actions), "other="),
        (("[plant]\nnot_a_key = 1\n", seats, stream, seeds, actions), "configuration"),
        ((config, seats, stream, seeds, np.array([np.nan, 0.0]).tobytes()), "agent_1 is NaN"),
    ]:
        with pytest.raises(ValueError, match=match):
            restore(*bad)
    vec = hmc_gym.AgentVectorEnv(3, set=PICKLE_SET)
    vec.reset(seed=0)
    restore, args = vec._vec.__reduce__()
    restore(*args)
    units = args[5]
    with pytest.raises(ValueError, match="environment 7 of 3"):
        restore(*args[:5], [([7] + list(units[0][0][1:]), units[0][1])], *args[6:])
    with pytest.raises(ValueError, match="pending"):
        restore(*args[:6], args[6], args[7][:-1])
    learner = hmc_gym.Rlnn(agent=2)
    learner.act(1.0)
    restore, (config, agent, forces) = learner.__reduce__()
    assert pickle.loads(pickle.dumps(learner)).last == learner.last
    with pytest.raises(ValueError, match="agent 3"):
        restore(config, 3, forces)
