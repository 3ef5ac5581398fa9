"""``plumetrace maps generate|show|info`` and the demo's maps step, through plumetrace.cli.main."""

import os
from pathlib import Path

import numpy as np
import pytest

from plumetrace.cli import main
from plumetrace.scenarios import GeneratorConfig, generate, load

SMALL = ["--grid", "6", "5", "4", "--n-maps", "4", "--quiet"]


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture
def small_dataset(tmp_path):
    assert main(["maps", "generate", "--out", "small.npz", "--sources", "2", "--seed", "3", *SMALL]) == 0
    return tmp_path / "small.npz"


def files(tmp_path):
    return sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))


def one_line_error(capsys, *named):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("plumetrace: error:"), err
    assert "Traceback" not in err
    for text in named:
        assert text in err, (text, err)
    return err


def test_generate_defaults_reproduce_the_papers_dataset(tmp_path, capsys):
    assert main(["maps", "generate", "--quiet"]) == 0
    ds = load(tmp_path / "maps" / "paper.npz")
    assert ds.fields.shape == (40, 16, 16, 16) and len(ds.split_ids("train")) == 20
    assert ds.checksum() == generate(GeneratorConfig()).checksum()
    assert "40 maps (20 train / 20 test" in capsys.readouterr().out


def test_generate_flags_and_config(tmp_path):
    assert (
        main(
            [
                "maps",
                "generate",
                "--out",
                "a.npz",
                "--seed",
                "5",
                "--n-maps",
                "6",
                "--n-train",
                "2",
                "--sources",
                "3",
                "--grid",
                "4",
                "4",
                "3",
                "--cell-size",
                "2",
                "--scheme",
                "briggs_urban",
                "--wind-direction",
                "45",
                "--quiet",
            ]
        )
        == 0
    )
    c = load("a.npz").config
    assert (c.seed, c.n_maps, c.n_train, c.n_sources, c.grid.shape, c.grid.cell_size, c.scheme, c.wind_direction) == (
        5,
        6,
        2,
        3,
        (4, 4, 3),
        2.0,
        "briggs_urban",
        45.0,
    )
    (tmp_path / "p.toml").write_text("[maps]\nn_maps = 8\nn_train = 6\nseed = 4\n[maps.grid]\nnx = 5\n")
    assert main(["maps", "generate", "--out", "b.npz", "--config", "p.toml", "--seed", "9", "--quiet"]) == 0
    c = load("b.npz").config
    assert (c.n_maps, c.n_train, c.seed, c.grid.shape) == (8, 6, 9, (5, 16, 16))
    assert main(["maps", "generate", "--out", "c.npz", "--config", "p.toml", "--n-maps", "4", "--quiet"]) == 0
    assert load("c.npz").config.n_train == 2  # a new map count gets the 50/50 split
    assert main(["maps", "generate", "--out", "d.npz", "--config", "maps_small", "--quiet"]) == 0
    assert load("d.npz").config.grid.shape == (8, 8, 8)


def test_generate_is_deterministic(tmp_path):
    for name in ("x.npz", "y.npz"):
        assert main(["maps", "generate", "--out", name, *SMALL]) == 0
    assert np.array_equal(load("x.npz").fields, load("y.npz").fields)
    assert (tmp_path / "x.npz").read_bytes() == (tmp_path / "y.npz").read_bytes()


def test_generate_shows_progress(capsys):
    assert main(["maps", "generate", "--out", "p.npz", "--grid", "4", "4", "4", "--n-maps", "3"]) == 0
    assert "maps" in capsys.readouterr().err  # the progress bar


def test_show_renders_fig1(small_dataset, tmp_path, capsys):
    assert main(["maps", "show", "--dataset", str(small_dataset), "--map", "1", "--out", "figs/m1.png"]) == 0
    png = (tmp_path / "figs" / "m1.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert main(["maps", "show", "--dataset", str(small_dataset), "--map", "0", "--height", "2.4"]) == 0
    assert (tmp_path / "map0.png").is_file()
    assert "map 0 -> map0.png" in capsys.readouterr().out


def test_info_lists_maps_and_sources(small_dataset, capsys):
    assert main(["maps", "info", "--dataset", str(small_dataset)]) == 0
    out = capsys.readouterr().out
    ds = load(small_dataset)
    assert "4 maps on a 6x5x4 grid" in out and "seed 3" in out
    rows = [line for line in out.splitlines()[2:]]
    assert len(rows) == 4 * 2
    src = ds.sources(3)[1]
    cell = "(" + ",".join(str(v) for v in ds.cells[3, 1]) + ")"
    assert any(r.split()[:4] == ["3", "test", "2", cell] and r.split()[7] == src.stability for r in rows)


@pytest.mark.parametrize(
    "argv,named",
    [
        (["maps", "generate", "--scheme", "turner"], ["'turner'", "briggs_rural"]),
        (["maps", "generate", "--grid", "0", "4", "4"], ["nx=0"]),
        (["maps", "generate", "--grid", "1", "1", "1", "--sources", "2"], ["n_sources 2", "1 cells"]),
        (["maps", "generate", "--sources", "0"], ["n_sources 0"]),
        (["maps", "generate", "--n-maps", "4", "--n-train", "9"], ["n_train 9"]),
        (["maps", "generate", "--seed", "-2"], ["seed -2"]),
        (["maps", "generate", "--wind-direction", "nan"], ["wind_direction nan"]),
        (["maps", "generate", "--config", "nonesuch"], ["'nonesuch'"]),
        (["maps", "generate", "--cell-size", "-1"], ["cell_size -1.0"]),
        (["maps", "generate", "--out", "."], ["'.'", "directory"]),
        (["maps", "generate", "--seed", "x"], ["invalid int value: 'x'"]),
        (["maps", "generate", "--grid", "3", "3"], ["--grid"]),
        (["maps", "show", "--map", "0"], ["--dataset"]),
        (["maps", "frobnicate"], ["'frobnicate'"]),
    ],
)
def test_bad_generate_input(argv, named, tmp_path, capsys):
    before = files(tmp_path)
    try:
        code = main(argv + ["--quiet"] if argv[1] == "generate" else argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    assert code == 2
    one_line_error(capsys, *named)
    assert files(tmp_path) == before  # nothing half-written


def test_bad_config_keys_in_cli(tmp_path, capsys):
    (tmp_path / "bad.toml").write_text("[maps]\nn_mapz = 3\n")
    assert main(["maps", "generate", "--config", "bad.toml", "--quiet"]) == 2
    one_line_error(capsys, "maps.n_mapz")
    assert files(tmp_path) == ["bad.toml"]


def test_bad_show_and_info_input(small_dataset, tmp_path, capsys):
    (tmp_path / "junk.npz").write_bytes(b"junk")
    raw = small_dataset.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    before = files(tmp_path)
    cases = [
        (["maps", "show", "--dataset", str(small_dataset), "--map", "4"], ["map id 4", "0..3"]),
        (["maps", "show", "--dataset", str(small_dataset), "--map", "-1"], ["map id -1"]),
        (["maps", "show", "--dataset", str(small_dataset), "--map", "0", "--height", "99"], ["height 99.0", "0..3"]),
        (["maps", "show", "--dataset", str(small_dataset), "--map", "0", "--decades", "0"], ["decades 0.0"]),
        (["maps", "show", "--dataset", "missing.npz", "--map", "0"], ["missing.npz", "does not exist"]),
        (["maps", "show", "--dataset", "junk.npz", "--map", "0"], ["junk.npz", "damaged"]),
        (["maps", "info", "--dataset", "cut.npz"], ["cut.npz", "damaged"]),
        (["maps", "show", "--dataset", str(small_dataset), "--map", "0", "--out", "."], ["directory"]),
    ]
    for argv, named in cases:
        assert main(argv) == 2, argv
        one_line_error(capsys, *named)
    assert files(tmp_path) == before


NORTH = """grid = [10, 9, 5]
wind_direction = 90.0

[[sources]]
x = 4.0
y = 1.0
height = 2.0
emission_rate = 10.0
wind_speed = 4.0
stability = "C"
"""


def test_show_and_info_read_scenario_files(tmp_path, capsys):
    (tmp_path / "north.toml").write_text(NORTH)
    assert main(["maps", "show", "--dataset", "north.toml", "--out", "north.png"]) == 0
    assert (tmp_path / "north.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "map 0 -> north.png" in capsys.readouterr().out
    assert main(["maps", "info", "--dataset", "north.toml"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("scenario: 1 map on a 10x9x5 grid") and "wind towards 90 deg" in out[0]
    assert out[2].split()[:4] == ["0", "test", "1", "(4,1,2)"]
    (tmp_path / "north.json").write_text(
        '{"grid": [10, 9, 5], "sources": [{"x": 4, "y": 1, "height": 2, '
        '"emission_rate": 10, "wind_speed": 4, "stability": "C"}]}'
    )
    assert main(["maps", "info", "--dataset", "north.json"]) == 0
    assert "(4,1,2)" in capsys.readouterr().out
    leak = Path(__file__).resolve().parents[2] / "examples" / "leak.toml"  # the docs' example (docs/physics.md)
    assert main(["maps", "show", "--dataset", str(leak), "--out", "leak_map.png"]) == 0
    assert (tmp_path / "leak_map.png").is_file()


def test_damaged_scenario_files_get_one_line(tmp_path, capsys):
    (tmp_path / "cut.toml").write_text(NORTH[:12])  # "grid = [10, "
    (tmp_path / "typo.toml").write_text(NORTH.replace("stability", "stabilty"))
    cases = [
        (["maps", "show", "--dataset", "cut.toml"], ["cut.toml", "not valid TOML"]),
        (["maps", "info", "--dataset", "typo.toml"], ["typo.toml", "sources[0].stabilty"]),
        (["maps", "info", "--dataset", "gone.toml"], ["gone.toml", "does not exist"]),
        (["maps", "show", "--dataset", "north.toml", "--map", "1"], ["map id 1", "0..0"]),
    ]
    (tmp_path / "north.toml").write_text(NORTH)
    before = files(tmp_path)
    for argv, named in cases:
        assert main(argv) == 2, argv
        one_line_error(capsys, *named)
    assert files(tmp_path) == before


def test_maps_generate_help_names_the_wind_direction(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["maps", "generate", "--help"])
    assert exc.value.code == 0
    assert "--wind-direction" in capsys.readouterr().out


def test_demo_maps_step(tmp_path):
    from plumetrace.cli import demo

    out = tmp_path / "demo"
    ds = demo.maps_step(out)
    paths = demo.map_figures_step(out, ds)
    assert load(out / "maps" / "paper.npz").checksum() == ds.checksum() == generate().checksum()
    assert [p.name for p in paths] == ["map0.png", "map1.png"] and all(p.stat().st_size > 10_000 for p in paths)
    assert not [p for p in out.rglob("*") if p.name.startswith(".")]  # no temp files left
    assert sorted(os.listdir(out / "figures")) == ["map0.png", "map1.png"]
