"""The example files shipped in examples/ stay valid."""

from pathlib import Path

import pytest

from plumetrace.scenarios.scenario_file import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_leak_scenario_loads_with_its_two_sources():
    dataset = load_scenario(EXAMPLES / "leak.toml")
    assert dataset.n_maps == 1 and dataset.n_sources == 2
    assert dataset.grid.shape == (20, 20, 10)
    assert dataset.config.wind_direction == 30.0
    assert dataset.fields[0].max() > 0


def test_fault_profile_example_loads():
    from plumetrace.envs.faults import FaultConfig, resolve_profile

    name, faults = resolve_profile(str(EXAMPLES / "faults.toml"))
    assert name == "faults" and faults.enabled
    assert faults == FaultConfig(
        failures=1,
        failure_step_low=10,
        failure_step_high=100,
        dropout_probability=0.1,
        battery_moves=400,
        collision_rule="penalise",
        collision_penalty=1.0,
    )


def _example(name: str):
    """The example script ``examples/<name>.py`` as a module (not run)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


EXAMPLE_NEEDS = {
    "sb3_ppo": ("stable_baselines3",),
    "cleanrl_dqn": ("torch",),
    "rllib_ppo": ("ray.rllib",),  # ray[rllib]: dm-tree, lz4, ormsgpack beyond ray[tune]
    "torchrl_dqn": ("torchrl", "tensordict"),
}


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("name", sorted(EXAMPLE_NEEDS))
def test_learner_examples_train_and_score_at_the_tiny_size(name):
    """Each learner example trains at its --tiny size and scores on a suite of 6 episodes of 40
    steps through the suite replay env (the full size runs for a few minutes: not a test)."""
    for module in EXAMPLE_NEEDS[name]:
        pytest.importorskip(module, reason=f"examples/{name}.py needs {module}")
    metrics = _example(name).main(["--tiny"])
    assert metrics["eval/episodes"] == 6 and 0 <= metrics["eval/success_rate"] <= 1
    assert 1 <= metrics["eval/steps_mean"] <= 40
    assert metrics["eval/oracle_steps_mean"] > 0, "the suite's oracle bound came with the scores"


def test_every_learner_example_is_tested():
    scripts = {p.stem for p in EXAMPLES.glob("*.py")}
    assert scripts == set(EXAMPLE_NEEDS), "a new example script needs its entry in EXAMPLE_NEEDS"


def test_sb3_learner_benchmark_runs_at_a_tiny_size(tmp_path, monkeypatch):
    """benchmarks/sb3_learner.py at a tiny size: its record holds the budget, the suite (another
    seed than training's) and the learner's and the random walk's scores on that suite."""
    pytest.importorskip("stable_baselines3")
    import importlib.util
    import json

    path = EXAMPLES.parent / "benchmarks" / "sb3_learner.py"
    monkeypatch.syspath_prepend(str(path.parent))  # as `python benchmarks/sb3_learner.py` has it
    spec = importlib.util.spec_from_file_location("sb3_learner", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "ppo.json"
    argv = [  # bounded by its steps: the wall-clock budget never ends it here
        "--seconds",
        "100000",
        "--timesteps",
        "512",
        "--envs",
        "8",
        "--episodes",
        "4",
        "--max-steps",
        "30",
        "--check-episodes",
        "3",
    ]
    record = bench.main([*argv, "--eval-envs", "2", "--generalise", "2", "--out", str(out)])
    assert json.loads(out.read_text()) == json.loads(json.dumps(record))
    assert set(record["generalisation"]) == {"maps-seed7", "wind-90", "wind-180", "wind-270", "maps-seed8-wind-180"}
    assert all(set(s) == {"fingerprint", "ppo-sampled", "random"} for s in record["generalisation"].values())
    assert record["train"]["env_steps"] >= 512 and record["suite"]["seed"] != record["train"]["seed"]
    assert set(record["results"]) == {"ppo-deterministic", "ppo-sampled", "random"}
    assert record["replay_check"]["episodes"] == 3 and 0 <= record["replay_check"]["identical"] <= 3
    for scores in record["results"].values():
        assert scores["eval/success_ci_low"] <= scores["eval/success_rate"] <= scores["eval/success_ci_high"]
        assert 1 <= scores["eval/steps_mean"] <= 30


def test_the_benchmarks_training_env_resets_rows_as_sb3_expects():
    """core_vec_env: an ended row comes back reset in the same step, its last features in
    info["terminal_observation"], truncation flagged, and the reset row's features are a first step's."""
    pytest.importorskip("stable_baselines3")
    import importlib.util

    import numpy as np

    from plumetrace.scenarios import default_dataset

    spec = importlib.util.spec_from_file_location("sb3_learner", EXAMPLES.parent / "benchmarks" / "sb3_learner.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    env = bench.core_vec_env(default_dataset(), 4, 2, 3, seed=0)
    first = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, reward, done, infos = env.step(rng.integers(6, size=(4, 2)))
    assert done.all() and all(info["TimeLimit.truncated"] for info in infos), "cap 3: every row truncates"
    assert not np.array_equal(infos[0]["terminal_observation"], obs[0])
    prev = [i for i, name in enumerate(env.features.names) if "prev_action" in name]
    assert obs[:, prev].sum() == 0 and first[:, prev].sum() == 0, "a first step has no previous action"
    assert env.core.observation(env.state)[:, 0].min() >= 0 and (env.state.steps == 0).all()


def test_the_sb3_examples_vec_env_resets_rows_as_sb3_expects():
    """examples/sb3_ppo.py's SB3VecEnv over the vector env: an ended row comes back reset in the
    same step (its features a first step's: no previous action), its last features in
    info["terminal_observation"], truncation flagged; a row that goes on keeps its previous action."""
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    import numpy as np

    from plumetrace.wrappers import FeatureObservationVector

    sb3_ppo = _example("sb3_ppo")
    envs = FeatureObservationVector(
        gym.make_vec("plumetrace/PlumeTrace-v0", num_envs=4, vectorization_mode="vector_entry_point", max_steps=3),
        **sb3_ppo.OPTIONS,
    )
    venv = sb3_ppo.sb3_vec_env(envs, seed=0)
    venv.reset()
    prev = [i for i, name in enumerate(envs.feature_names) if "prev_action" in name]
    obs, _, done, _ = venv.step(np.zeros((4, 2), dtype=np.int64))
    assert not done.any() and obs[:, prev].sum() == 4 * 2, "each drone's previous move, one-hot"
    venv.step(np.zeros((4, 2), dtype=np.int64))
    obs, _, done, infos = venv.step(np.ones((4, 2), dtype=np.int64))
    assert done.all() and all(info["TimeLimit.truncated"] for info in infos), "cap 3: every row truncates"
    assert obs[:, prev].sum() == 0 and all(info["terminal_observation"][prev].sum() == 2 for info in infos)
    assert (envs.unwrapped.state.steps == 0).all(), "reset in the same step, not at the next one"
    obs, _, done, _ = venv.step(np.zeros((4, 2), dtype=np.int64))
    assert not done.any() and (envs.unwrapped.state.steps == 1).all(), "the next step is a step, not an autoreset"
