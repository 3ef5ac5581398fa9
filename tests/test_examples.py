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
