"""Bad configurations and scenario files are refused with a message naming the value."""

import json

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.gym_env import PlumeTraceEnv
from plumetrace.envs.parallel_env import PlumeTraceParallelEnv
from plumetrace.envs.vector_env import PlumeTraceVectorEnv
from plumetrace.errors import PlumetraceError
from plumetrace.scenarios.scenario_file import load_scenario

SHELLS = [PlumeTraceEnv, PlumeTraceParallelEnv, PlumeTraceVectorEnv]
SOURCE = {"x": 2.0, "y": 3.0, "height": 1.0, "emission_rate": 10.0, "wind_speed": 4.0, "stability": "C"}


@pytest.mark.parametrize("shell", SHELLS)
@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"n_agents": 0}, "n_agents 0"),
        ({"n_agents": 1.5}, "n_agents 1.5"),
        ({"max_steps": 0}, "max_steps 0"),
        ({"max_steps": -3}, "max_steps -3"),
        ({"sensor": "perfect"}, "sensor 'perfect'"),
        ({"reward_rule": "sparse"}, "reward rule 'sparse'"),
        ({"split": "validation"}, "split 'validation'"),
        ({"map_ids": [0, 99]}, "map id 99"),
        ({"render_mode": "video"}, "render_mode 'video'"),
        ({"dataset": "/no/such/file.npz"}, "/no/such/file.npz"),
    ],
)
def test_bad_shell_settings(shell, small_dataset, kwargs, pattern):
    kwargs = {"dataset": small_dataset, **kwargs}
    with pytest.raises(PlumetraceError, match=pattern):
        shell(**kwargs)


def test_core_rejects_bad_inputs(small_dataset):
    with pytest.raises(PlumetraceError, match="n_agents 0"):
        EnvConfig(n_agents=0)
    core = PlumeCore(small_dataset, EnvConfig())
    rng = np.random.default_rng(0)
    with pytest.raises(PlumetraceError, match="n_envs 0"):
        core.reset(0, rng)
    state = core.reset(2, rng)
    with pytest.raises(PlumetraceError, match="0..5"):
        core.step(state, np.array([[0, 6], [1, 1]]), rng)
    with pytest.raises(PlumetraceError, match="shape"):
        core.step(state, np.zeros((2, 3), dtype=np.int64), rng)
    with pytest.raises(PlumetraceError, match="start cells"):
        core.reset(1, rng, starts=[[[0, 0, 0], [8, 0, 0]]])
    with pytest.raises(PlumetraceError, match="map_index"):
        core.reset(1, rng, map_index=[6])


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_scenario_file_toml_and_json_agree(tmp_path):
    toml = write(
        tmp_path,
        "site.toml",
        """grid = [10, 8, 6]
cell_size = 2.0
scheme = "briggs_urban"
wind_direction = 45.0
[[sources]]
x = 2.0
y = 3.0
height = 1.0
emission_rate = 10.0
wind_speed = 4.0
stability = "C"
""",
    )
    data = {
        "grid": {"nx": 10, "ny": 8, "nz": 6},
        "cell_size": 2.0,
        "scheme": "briggs_urban",
        "wind_direction": 45.0,
        "sources": [SOURCE],
    }
    js = write(tmp_path, "site.json", json.dumps(data))
    a, b = load_scenario(toml), load_scenario(js)
    np.testing.assert_array_equal(a.fields, b.fields)
    assert a.grid.shape == (10, 8, 6) and a.config.wind_direction == 45.0 and a.config.scheme == "briggs_urban"
    assert a.cells[0].tolist() == [[1, 2, 0]], "metres snapped to the nearest cell (x=2 -> 1, y=3 -> 2, h=1 -> 0)"
    env = PlumeTraceEnv(scenario=toml)
    obs, info = env.reset(seed=0)
    assert info["map_id"] == 0 and env.observation_space.contains(obs)


@pytest.mark.parametrize(
    "data, pattern",
    [
        ({"grid": [4, 4, 4], "sources": [{**SOURCE, "x": 40.0}]}, r"\(40.0, 3.0, 1.0\) m lies outside the grid"),
        ({"sources": [{**SOURCE, "stability": "Z"}]}, r"sources\[0\]: stability class 'Z'"),
        ({"sources": [SOURCE, {**SOURCE, "wind_speed": 0.0}]}, r"sources\[1\]: wind speed 0.0"),
        ({"sources": [{**SOURCE, "emission_rate": -1.0}]}, "emission rate -1.0"),
        ({"sources": [{k: v for k, v in SOURCE.items() if k != "height"}]}, r"sources\[0\] is missing key 'height'"),
        ({"sources": [{**SOURCE, "colour": "red"}]}, r"unknown key sources\[0\].colour"),
        ({"sources": [{**SOURCE, "x": "two"}]}, r"sources\[0\].x='two' must be a number"),
        ({"sources": []}, r"sources=\[\] must be a non-empty list"),
        ({"grid": [4, 0, 4], "sources": [SOURCE]}, r"grid=\[4, 0, 4\]"),
        ({"cell_size": -1.0, "sources": [SOURCE]}, "cell_size=-1.0"),
        ({"scheme": "gauss", "sources": [SOURCE]}, "scheme 'gauss'"),
        ({"wind": 3, "sources": [SOURCE]}, "unknown key 'wind'"),
        ({"grid": [16, 16, 16]}, "missing key 'sources'"),
        ({"sources": [SOURCE, SOURCE]}, "two sources share"),
    ],
)
def test_bad_scenario_files_name_the_key(tmp_path, data, pattern):
    path = write(tmp_path, "bad.json", json.dumps(data))
    with pytest.raises(PlumetraceError, match=pattern) as err:
        load_scenario(path)
    assert "bad.json" in str(err.value)


def test_unreadable_scenario_files(tmp_path):
    with pytest.raises(PlumetraceError, match="does not exist"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(PlumetraceError, match="not valid TOML"):
        load_scenario(write(tmp_path, "broken.toml", "grid = [1, 2"))
    with pytest.raises(PlumetraceError, match="must end in .toml or .json"):
        load_scenario(write(tmp_path, "site.yaml", "a: 1"))
    with pytest.raises(PlumetraceError, match="one move per drone"):
        env = PlumeTraceEnv(dataset=None, map_ids=[0])
        env.reset(seed=0)
        env.step([0, 1, 2])
    with pytest.raises(PlumetraceError, match="either dataset or scenario"):
        PlumeTraceEnv(dataset="x.npz", scenario="y.toml")
