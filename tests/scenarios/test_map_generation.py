"""Map generation: the paper's defaults, determinism, placement, the stored parameters, bad configs."""

import re

import numpy as np
import pytest

from plumetrace.errors import PlumetraceError
from plumetrace.physics import Source, concentration, single_plume
from plumetrace.scenarios import GeneratorConfig, GridConfig, from_sources, generate
from plumetrace.scenarios.generate import parameter_grid

SMALL = GeneratorConfig(grid=GridConfig(6, 5, 4), n_maps=12, n_train=5, n_sources=3)


def same_bits(a, b) -> bool:
    return all(
        np.array_equal(getattr(a, n), getattr(b, n)) and getattr(a, n).dtype == getattr(b, n).dtype
        for n in ("fields", "cells", "emission_rates", "wind_speeds", "stabilities")
    )


def test_defaults_are_the_papers_dataset():
    c = GeneratorConfig()
    assert (c.grid.shape, c.grid.cell_size, c.n_sources, c.n_maps, c.n_train) == ((16, 16, 16), 1.0, 2, 40, 20)
    assert c.wind_speeds == (2.0, 4.0, 6.0, 8.0, 10.0) and c.emission_rates == (5.0, 10.0, 15.0, 20.0)
    assert c.stabilities == tuple("ABCDEF") and c.scheme == "briggs_rural" and c.wind_direction == 0.0
    ds = generate(c)
    assert ds.fields.shape == (40, 16, 16, 16) and ds.fields.dtype == np.float64
    assert ds.cells.shape == (40, 2, 3) and ds.cells.dtype == np.int64
    assert list(ds.split_ids("train")) == list(range(20)) and list(ds.split_ids("test")) == list(range(20, 40))
    assert len(ds.split_ids("all")) == 40


def test_same_seed_same_bits_and_other_seed_differs():
    a, b = generate(SMALL), generate(SMALL)
    assert same_bits(a, b) and a.checksum() == b.checksum()
    other = generate(GeneratorConfig.from_dict({**SMALL.to_dict(), "seed": 1}))
    assert not np.array_equal(a.cells, other.cells) and not np.array_equal(a.fields, other.fields)


def test_first_maps_do_not_depend_on_n_maps():
    """Maps are drawn one after another from the seed: more maps extend, never reshuffle."""
    short = generate(GeneratorConfig.from_dict({**SMALL.to_dict(), "n_maps": 4, "n_train": 2}))
    long = generate(SMALL)
    np.testing.assert_array_equal(short.fields, long.fields[:4])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_source_in_its_own_cell_with_H_from_the_cell(seed):
    config = GeneratorConfig(grid=GridConfig(3, 3, 2, cell_size=2.5), n_maps=30, n_train=0, n_sources=5, seed=seed)
    ds = generate(config)
    for m in range(ds.n_maps):
        cells = {tuple(c) for c in ds.cells[m]}
        assert len(cells) == ds.n_sources
        for cell, src in zip(ds.cells[m], ds.sources(m)):
            assert all(0 <= v < n for v, n in zip(cell, config.grid.shape))
            assert (src.x, src.y, src.height) == tuple(float(v) * 2.5 for v in cell)  # H = k * dx


def test_parameters_come_from_the_grid_without_repeats():
    ds = generate(SMALL)
    combos = set(parameter_grid(SMALL))
    assert len(combos) == 5 * 4 * 6
    for m in range(ds.n_maps):
        picked = [(s.wind_speed, s.emission_rate, s.stability) for s in ds.sources(m)]
        assert set(picked) <= combos and len(set(picked)) == len(picked)


def test_fields_are_the_superposition_of_the_stored_sources():
    for config in (
        SMALL,
        GeneratorConfig(grid=GridConfig(5, 5, 3), n_maps=3, n_train=1, scheme="pasquill_gifford", wind_direction=30.0),
    ):
        ds = generate(config)
        x, y, z = config.grid.points()
        for m in range(ds.n_maps):
            expected = concentration(ds.sources(m), x, y, z, scheme=config.scheme, wind_direction=config.wind_direction)
            np.testing.assert_array_equal(ds.fields[m], expected)


def test_a_source_cell_gets_nothing_from_its_own_plume():
    """x' <= 0 at the source itself: its cell reads only the other sources' plumes."""
    ds = generate(SMALL)
    x, y, z = SMALL.grid.points()
    for m in range(ds.n_maps):
        sources = ds.sources(m)
        for n, (cell, src) in enumerate(zip(ds.cells[m], sources)):
            assert single_plume(src, *(p[tuple(cell)] for p in (x, y, z))) == 0.0
            others = [s for k, s in enumerate(sources) if k != n]
            # (approx: NumPy's SIMD exp on the grid and its scalar exp may differ in the last bit)
            assert ds.fields[m][tuple(cell)] == pytest.approx(
                concentration(others, src.x, src.y, src.height), rel=1e-14, abs=0.0
            )
    one = generate(GeneratorConfig(n_sources=1, n_maps=10, n_train=5))
    for m in range(one.n_maps):
        cell = tuple(one.cells[m, 0])
        assert one.fields[m][cell] == 0.0
        if cell[0] + 1 < 16:  # the cell just downwind reads the plume
            assert one.fields[m][(cell[0] + 1, cell[1], cell[2])] > 0


def test_map_ids_and_sources():
    ds = generate(SMALL)
    assert len(ds.sources(11)) == 3 and all(isinstance(s, Source) for s in ds.sources(0))
    for bad in (12, -1, 100, "3", 1.0):
        with pytest.raises(PlumetraceError, match=re.escape(f"map id {bad!r}") + r".*0\.\.11"):
            ds.sources(bad)
    sub = ds.subset([3, 7])
    assert sub.n_maps == 2 and np.array_equal(sub.fields[1], ds.fields[7]) and len(sub.split_ids("test")) == 2
    with pytest.raises(PlumetraceError, match="map id 12"):
        ds.subset([1, 12])
    with pytest.raises(PlumetraceError, match="'validation'"):
        ds.split_ids("validation")


def test_progress_callback_counts_maps():
    done = []
    generate(SMALL, progress=done.append)
    assert sum(done) == SMALL.n_maps


def test_own_scenario_from_sources():
    grid = GridConfig(10, 8, 6, cell_size=2.0)
    a = Source(x=4.2, y=6.0, height=3.9, emission_rate=10.0, wind_speed=3.0, stability="D")
    b = Source(x=12.0, y=2.0, height=0.0, emission_rate=10.0, wind_speed=3.0, stability="D")  # same weather
    ds = from_sources([a, b], grid)
    assert ds.n_maps == 1 and ds.cells[0].tolist() == [[2, 3, 2], [6, 1, 0]]
    assert ds.sources(0)[0].x == 4.0 and ds.sources(0)[0].height == 4.0  # moved to its cell
    x, y, z = grid.points()
    np.testing.assert_array_equal(ds.fields[0], concentration(ds.sources(0), x, y, z))
    with pytest.raises(PlumetraceError, match=r"outside the grid"):
        from_sources([Source(x=100.0, y=0.0, height=0.0, emission_rate=1.0, wind_speed=1.0, stability="A")], grid)
    with pytest.raises(PlumetraceError, match=r"share the cell \(2, 3, 2\)"):
        from_sources([a, a], grid)
    with pytest.raises(PlumetraceError, match="at least one source"):
        from_sources([], grid)


@pytest.mark.parametrize(
    "changes,named",
    [
        (dict(stabilities=("A", "G")), "'G'"),
        (dict(stabilities=()), "stabilities"),
        (dict(scheme="gaussian"), "'gaussian'"),
        (dict(wind_speeds=(2.0, 0.0)), "wind speed 0.0"),
        (dict(wind_speeds=(-4.0,)), "wind speed -4.0"),
        (dict(emission_rates=(5.0, -1.0)), "emission rate -1.0"),
        (dict(n_sources=0), "n_sources 0"),
        (dict(n_maps=0, n_train=0), "n_maps 0"),
        (dict(n_train=41), "n_train 41"),
        (dict(seed=-1), "seed -1"),
        (dict(wind_direction=float("nan")), "wind_direction nan"),
        (dict(grid=GridConfig(2, 1, 1), n_sources=3), "n_sources 3 exceeds the 2 cells"),
    ],
)
def test_bad_generator_configs(changes, named):
    with pytest.raises(PlumetraceError, match=re.escape(named)):
        GeneratorConfig(**changes)


@pytest.mark.parametrize(
    "changes,named",
    [
        (dict(nx=0), "nx=0"),
        (dict(ny=-3), "ny=-3"),
        (dict(nz=2.5), "nz=2.5"),
        (dict(cell_size=0.0), "cell_size 0.0"),
        (dict(cell_size=float("inf")), "cell_size inf"),
    ],
)
def test_bad_grids(changes, named):
    with pytest.raises(PlumetraceError, match=re.escape(named)):
        GridConfig(**changes)


def test_more_sources_than_parameter_combinations_fails_at_generation():
    config = GeneratorConfig(wind_speeds=(2.0,), emission_rates=(5.0,), stabilities=("A",), n_sources=2)
    with pytest.raises(PlumetraceError, match="n_sources 2 exceeds the 1 parameter combinations"):
        generate(config)
