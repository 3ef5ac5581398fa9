"""Maps with a varying source count: each map draws M from a range; padding slots repeat the
map's first source; fixed-count datasets, files and checksums are what they were."""

import json
import zipfile

import numpy as np
import pytest

from plumetrace.cli import main
from plumetrace.errors import PlumetraceError
from plumetrace.physics import concentration
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, load, save
from plumetrace.scenarios.dataset import MapDataset

GRID = GridConfig(nx=8, ny=6, nz=4)


@pytest.fixture(scope="module")
def varying():
    return generate(GeneratorConfig(grid=GRID, n_maps=24, n_train=12, n_sources=1, max_sources=4, seed=5))


def test_counts_are_drawn_from_the_range_and_cover_it(varying):
    counts = varying.source_counts
    assert varying.n_sources == 4 and varying.cells.shape == (24, 4, 3)
    assert counts.min() >= 1 and counts.max() <= 4
    assert set(counts.tolist()) == {1, 2, 3, 4}
    assert np.array_equal(varying.padding.sum(axis=1), 4 - counts)


def test_padding_repeats_the_first_source_and_the_field_has_the_real_ones_only(varying):
    for m in range(varying.n_maps):
        k = int(varying.source_counts[m])
        pad = slice(k, None)
        assert (varying.cells[m, pad] == varying.cells[m, 0]).all()
        assert (varying.emission_rates[m, pad] == varying.emission_rates[m, 0]).all()
        assert (varying.stabilities[m, pad] == varying.stabilities[m, 0]).all()
        real = varying.cells[m, :k]
        assert len({tuple(c) for c in real.tolist()}) == k  # the real sources have their own cells
        sources = varying.sources(m)
        assert len(sources) == k
        x, y, z = GRID.points()
        assert np.array_equal(varying.fields[m], concentration(sources, x, y, z, scheme="briggs_rural"))


def test_fixed_count_config_and_dataset_are_unchanged():
    config = GeneratorConfig(grid=GRID, n_maps=4, n_train=2, seed=1)
    assert "max_sources" not in config.to_dict()
    assert GeneratorConfig(grid=GRID, n_maps=4, n_train=2, seed=1, max_sources=2) == GeneratorConfig(
        **{**config.__dict__, "max_sources": 2}
    )
    fixed = generate(config)
    same = generate(GeneratorConfig(grid=GRID, n_maps=4, n_train=2, seed=1, max_sources=2))  # a range of one count
    assert fixed.n_sources_per_map is None and same.n_sources_per_map is None
    assert fixed.checksum() == same.checksum()
    assert np.array_equal(fixed.source_counts, [2, 2, 2, 2])
    assert not fixed.padding.any()


def test_round_trip_keeps_the_counts_and_the_checksum_covers_them(varying, tmp_path):
    path = save(varying, tmp_path / "v.npz")
    with zipfile.ZipFile(path) as z:
        assert "n_sources_per_map.npy" in z.namelist()
    back = load(path)
    assert np.array_equal(back.source_counts, varying.source_counts)
    assert back.checksum() == varying.checksum()
    assert back.config.max_sources == 4
    edited = MapDataset(**{**varying.__dict__, "n_sources_per_map": varying.source_counts[::-1].copy()})
    assert edited.checksum() != varying.checksum()


def test_fixed_count_files_hold_no_counts(tmp_path):
    path = save(generate(GeneratorConfig(grid=GRID, n_maps=2, n_train=1)), tmp_path / "f.npz")
    with zipfile.ZipFile(path) as z:
        assert "n_sources_per_map.npy" not in z.namelist()
        meta = json.loads(np.load(path)["metadata"].item())
    assert "max_sources" not in meta["generator"]


def _resaved(dataset, tmp_path, **changes):
    """The dataset with ``changes`` written with a recomputed checksum (an edit by hand)."""
    edited = MapDataset(**{**dataset.__dict__, **changes})
    return save(edited, tmp_path / "edited.npz")


def test_inconsistent_counts_are_refused(varying, tmp_path):
    counts = varying.source_counts.copy()
    counts[0] = 9
    with pytest.raises(PlumetraceError, match="outside 1..4"):
        load(_resaved(varying, tmp_path, n_sources_per_map=counts))
    cells = varying.cells.copy()
    m = int(np.flatnonzero(varying.source_counts < 4)[0])
    cells[m, 3] = (cells[m, 0] + 1) % np.array(GRID.shape)
    with pytest.raises(PlumetraceError, match="padding slot"):
        load(_resaved(varying, tmp_path, cells=cells))
    with pytest.raises(PlumetraceError, match="missing"):
        load(_resaved(varying, tmp_path, n_sources_per_map=None))


def test_subset_keeps_each_maps_count(varying):
    sub = varying.subset([3, 0])
    assert np.array_equal(sub.source_counts, varying.source_counts[[3, 0]])


@pytest.mark.parametrize("bad", [{"max_sources": 0}, {"max_sources": 11}, {"max_sources": 2.5}])
def test_bad_ranges_are_refused(bad):
    with pytest.raises(PlumetraceError, match="max_sources"):
        GeneratorConfig(n_sources=1, **bad)


def test_cli_generates_a_range_and_refuses_a_bad_one(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    small = ["--grid", "6", "5", "4", "--n-maps", "8", "--quiet"]
    assert main(["maps", "generate", "--out", "v.npz", "--sources", "1-4", "--seed", "2", *small]) == 0
    assert "1-4 sources each" in capsys.readouterr().out
    dataset = load(tmp_path / "v.npz")
    assert dataset.config.n_sources == 1 and dataset.config.max_sources == 4
    assert main(["maps", "info", "--dataset", "v.npz"]) == 0
    assert "1-4 sources each" in capsys.readouterr().out
    for bad in ("4-1", "two", "1-"):
        with pytest.raises(SystemExit) as exc:
            main(["maps", "generate", "--out", "x.npz", "--sources", bad, *small])
        assert exc.value.code == 2
    assert not (tmp_path / "x.npz").exists()
