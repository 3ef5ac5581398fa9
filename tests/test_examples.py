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
