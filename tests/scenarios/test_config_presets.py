"""The TOML preset layer (plumetrace.config) and the maps presets."""

from dataclasses import dataclass, field

import pytest

from plumetrace.config import build_dataclass, dumps_toml, load_preset, load_toml, preset_names, section
from plumetrace.errors import PlumetraceError
from plumetrace.scenarios import GeneratorConfig, GridConfig
from plumetrace.scenarios.generate import generator_config_from_dict, generator_config_from_toml


@dataclass(frozen=True)
class Inner:
    """A nested table."""

    size: int = 3
    """an int"""


@dataclass(frozen=True)
class Outer:
    """A config with every kind of field."""

    name: str = "a"
    """a string"""
    rate: float = 1.5
    """a float"""
    flag: bool = False
    """a bool"""
    values: tuple[float, ...] = (1.0, 2.0)
    """a list of floats"""
    inner: Inner = field(default_factory=Inner)
    """a table"""
    anything: object = None
    """no type check"""


def write(tmp_path, text, name="c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_paper_preset_is_the_default_config():
    assert {"maps_paper", "maps_small"} <= set(preset_names())
    assert generator_config_from_toml("maps_paper") == GeneratorConfig()
    small = generator_config_from_toml("maps_small")
    assert small.grid == GridConfig(8, 8, 8, cell_size=2.0) and (small.n_maps, small.n_train) == (8, 4)


def test_a_toml_file_with_other_areas_tables(tmp_path):
    path = write(
        tmp_path,
        """
[env]
n_agents = 3
[maps]
n_maps = 10
scheme = "pasquill_gifford"
wind_speeds = [3, 5.5]
[maps.grid]
nx = 4
cell_size = 2
""",
    )
    config = generator_config_from_toml(path)
    assert config.n_maps == 10 and config.n_train == 5  # n_train defaults to half of n_maps
    assert config.wind_speeds == (3.0, 5.5) and isinstance(config.wind_speeds[0], float)
    assert config.grid == GridConfig(nx=4, ny=16, nz=16, cell_size=2.0)
    assert section(load_toml(path), "env") == {"n_agents": 3}


@pytest.mark.parametrize(
    "text,named",
    [
        ("[maps]\ncolour = 'red'\n", "unknown config key maps.colour"),
        ("[maps.grid]\nnw = 3\n", "unknown config key maps.grid.nw"),
        ("[maps]\nn_maps = 2.5\n", "maps.n_maps = 2.5 must be an integer"),
        ("[maps]\nn_maps = true\n", "maps.n_maps = True must be an integer"),
        ("[maps]\nscheme = 3\n", "maps.scheme = 3 must be a string"),
        ("[maps]\nwind_speeds = 4\n", "maps.wind_speeds = 4 must be a list"),
        ("[maps]\nwind_speeds = [4, 'x']\n", "maps.wind_speeds[1] = 'x' must be a number"),
        ("[maps]\ngrid = 5\n", "maps.grid must be a table"),
        ("[maps]\nscheme = 'plain'\n", "'plain'"),
        ("[maps]\nstabilities = ['A', 'Z']\n", "'Z'"),
        ("[maps]\nwind_speeds = [0.0]\n", "wind speed 0.0"),
        ("[maps]\nemission_rates = [-5]\n", "emission rate -5.0"),
        ("[maps.grid]\nnz = 0\n", "nz=0"),
        ("[maps]\nn_sources = 5\n[maps.grid]\nnx = 1\nny = 2\nnz = 2\n", "n_sources 5 exceeds the 4 cells"),
        ("[env]\nx = 1\n", "has no [maps] table"),
        ("maps = 3\n", "config key 'maps' must be a table"),
        ("[maps\n", "is not valid TOML"),
    ],
)
def test_bad_toml_names_the_value(tmp_path, text, named):
    with pytest.raises(PlumetraceError, match=named.replace("[", r"\[").replace("(", r"\(")):
        generator_config_from_toml(write(tmp_path, text))


def test_missing_files_and_presets(tmp_path):
    with pytest.raises(PlumetraceError, match="does not exist"):
        load_toml(tmp_path / "none.toml")
    with pytest.raises(PlumetraceError, match="'nonesuch' is neither a file nor a preset.*maps_paper"):
        load_preset("nonesuch")
    with pytest.raises(PlumetraceError, match="not valid TOML"):
        load_toml(write(tmp_path, "\xff\xfe", name="bin.toml"))


def test_build_dataclass_is_generic():
    built = build_dataclass(
        Outer, {"name": "b", "rate": 2, "flag": True, "values": [3], "inner": {"size": 4}, "anything": [1, "x"]}
    )
    assert built == Outer(name="b", rate=2.0, flag=True, values=(3.0,), inner=Inner(4), anything=[1, "x"])
    assert build_dataclass(Outer, {}) == Outer()
    with pytest.raises(PlumetraceError, match=r"unknown config key x\.nope \(allowed: name, rate"):
        build_dataclass(Outer, {"nope": 1}, where="x")
    with pytest.raises(PlumetraceError, match="inner.size = 'big' must be an integer"):
        build_dataclass(Outer, {"inner": {"size": "big"}})
    with pytest.raises(PlumetraceError, match="flag = 1 must be true or false"):
        build_dataclass(Outer, {"flag": 1})


def test_dump_and_read_back(tmp_path):
    config = GeneratorConfig(
        grid=GridConfig(4, 5, 6, 0.5), n_maps=3, n_train=1, wind_direction=-12.5, stabilities=("A", "F"), seed=9
    )
    text = dumps_toml({"maps": config, "env": {"n_agents": 2, "name": 'say "hi"', "inf": float("inf")}})
    path = write(tmp_path, text)
    assert generator_config_from_toml(path) == config
    assert load_toml(path)["env"] == {"n_agents": 2, "name": 'say "hi"', "inf": float("inf")}
    assert "[maps.grid]" in text and "[maps]" in text
    with pytest.raises(PlumetraceError, match="cannot write"):
        dumps_toml({"x": object()})


def test_from_dict_split_rule():
    assert generator_config_from_dict({"n_maps": 7}).n_train == 3
    assert generator_config_from_dict({"n_maps": 7, "n_train": 7}).n_train == 7
    assert generator_config_from_dict({}).n_train == 20
