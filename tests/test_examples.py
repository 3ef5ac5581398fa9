"""The example files shipped in examples/ stay valid."""

from pathlib import Path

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
