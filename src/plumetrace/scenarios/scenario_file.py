"""Scenario files: a user's own sources, in TOML or JSON, as a one-map MapDataset.

    # my_site.toml
    grid = [20, 20, 10]          # cells along x, y, z (or a table {nx = 20, ny = 20, nz = 10})
    cell_size = 2.0              # metres (default 1.0)
    scheme = "briggs_rural"      # or "briggs_urban", "pasquill_gifford"
    wind_direction = 30.0        # degrees from +x the wind blows towards (default 0)

    [[sources]]
    x = 4.0                      # metres; snapped to the nearest cell
    y = 10.0
    height = 2.0                 # stack height, metres
    emission_rate = 10.0         # g/s, 0..1e6
    wind_speed = 4.0             # m/s, 0.01..100
    stability = "C"              # Pasquill-Gifford class A-F

    [[obstacles]]                # optional: no-fly cells a drone cannot enter (docs/faults.md)
    min = [6, 0, 0]              # first cell (i, j, k) of a box, inclusive
    max = [6, 12, 4]             # last cell of the box, inclusive

A scenario has 1..10 sources (scenarios.generate.MAX_SOURCES: every evaluation scores a map with
the oracle's exact plan). The JSON form has the same keys (``{"grid": [20, 20, 10], "sources": [{...}, ...]}``). A bad
file raises PlumetraceError naming the file, the key and the value.
"""

from __future__ import annotations

import json
import tomllib
from numbers import Real
from pathlib import Path

import numpy as np

from plumetrace.errors import PlumetraceError, check
from plumetrace.physics import Source
from plumetrace.scenarios.dataset import MapDataset, from_sources
from plumetrace.scenarios.generate import GridConfig, check_source_range

TOP_KEYS = ("grid", "cell_size", "scheme", "wind_direction", "sources", "obstacles")
OBSTACLE_KEYS = ("min", "max")
SOURCE_KEYS = ("x", "y", "height", "emission_rate", "wind_speed", "stability")
GRID_KEYS = ("nx", "ny", "nz")


def load_scenario(path: str | Path) -> MapDataset:
    """Read a TOML (.toml) or JSON (.json) scenario file into a one-map dataset (map id 0)."""
    path = Path(path)
    check(path.is_file(), f"scenario file {str(path)!r} does not exist")
    check(path.suffix.lower() in (".toml", ".json"), f"scenario file {str(path)!r} must end in .toml or .json")
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PlumetraceError(
            f"scenario file {str(path)!r} is not valid {path.suffix[1:].upper()}: {str(exc).splitlines()[0]}"
        ) from None
    try:
        return scenario_from_dict(data)
    except PlumetraceError as exc:
        raise PlumetraceError(f"scenario file {str(path)!r}: {exc}") from None


def scenario_from_dict(data) -> MapDataset:
    """The dataset of a parsed scenario (a dict with the keys of the module docstring)."""
    check(isinstance(data, dict), f"a scenario must be a table of keys, not {type(data).__name__}")
    unknown = sorted(set(data) - set(TOP_KEYS))
    if unknown:
        raise PlumetraceError(f"unknown key {unknown[0]!r} (allowed: {', '.join(TOP_KEYS)})")
    check("sources" in data, "missing key 'sources' (a list of [[sources]] tables)")
    grid = _grid(data.get("grid", [16, 16, 16]), data.get("cell_size", 1.0))
    scheme = data.get("scheme", "briggs_rural")
    check(isinstance(scheme, str), f"scheme={scheme!r} must be a string")
    wind = _number(data.get("wind_direction", 0.0), "wind_direction")
    raw = data["sources"]
    check(isinstance(raw, list) and len(raw) >= 1, f"sources={raw!r} must be a non-empty list of tables")
    sources = [_source(entry, i) for i, entry in enumerate(raw)]
    blocked = _obstacles(data.get("obstacles", []), grid)
    return from_sources(sources, grid, scheme=scheme, wind_direction=wind, blocked=blocked)


def _obstacles(raw, grid: GridConfig):
    """The no-fly cells of a list of {min, max} boxes (cell indices, inclusive), or None."""
    check(isinstance(raw, list), f"obstacles={raw!r} must be a list of [[obstacles]] tables")
    if not raw:
        return None
    blocked = np.zeros(grid.shape, dtype=bool)
    for i, box in enumerate(raw):
        where = f"obstacles[{i}]"
        check(isinstance(box, dict), f"{where}={box!r} must be a table with min and max")
        unknown = sorted(set(box) - set(OBSTACLE_KEYS))
        if unknown:
            raise PlumetraceError(f"unknown key {where}.{unknown[0]} (allowed: {', '.join(OBSTACLE_KEYS)})")
        corners = []
        for key in OBSTACLE_KEYS:
            value = box.get(key)
            check(
                isinstance(value, list)
                and len(value) == 3
                and all(
                    isinstance(v, int) and not isinstance(v, bool) and 0 <= v < n for v, n in zip(value, grid.shape)
                ),
                f"{where}.{key}={value!r} must be three cell indices (i, j, k) inside the grid {list(grid.shape)}",
            )
            corners.append(value)
        low, high = corners
        check(all(a <= b for a, b in zip(low, high)), f"{where}: min {low} must not exceed max {high}")
        blocked[low[0] : high[0] + 1, low[1] : high[1] + 1, low[2] : high[2] + 1] = True
    return blocked


def _number(value, key: str) -> float:
    check(isinstance(value, Real) and not isinstance(value, bool), f"{key}={value!r} must be a number")
    return float(value)


def _grid(grid, cell_size) -> GridConfig:
    if isinstance(grid, dict):
        unknown = sorted(set(grid) - set(GRID_KEYS))
        if unknown:
            raise PlumetraceError(f"unknown key grid.{unknown[0]} (allowed: {', '.join(GRID_KEYS)})")
        check(all(k in grid for k in GRID_KEYS), f"grid={grid!r} needs nx, ny and nz")
        grid = [grid[k] for k in GRID_KEYS]
    check(
        isinstance(grid, list)
        and len(grid) == 3
        and all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in grid),
        f"grid={grid!r} must be three integers >= 1 (cells along x, y, z)",
    )
    size = _number(cell_size, "cell_size")
    check(size > 0, f"cell_size={cell_size!r} must be > 0 metres")
    config = GridConfig(nx=grid[0], ny=grid[1], nz=grid[2], cell_size=size)
    config.check_fits(1)  # before the obstacles' mask or the field is made
    return config


def _source(entry, index: int) -> Source:
    where = f"sources[{index}]"
    check(isinstance(entry, dict), f"{where}={entry!r} must be a table")
    unknown = sorted(set(entry) - set(SOURCE_KEYS))
    if unknown:
        raise PlumetraceError(f"unknown key {where}.{unknown[0]} (allowed: {', '.join(SOURCE_KEYS)})")
    missing = [k for k in SOURCE_KEYS if k not in entry]
    if missing:
        raise PlumetraceError(f"{where} is missing key {missing[0]!r}")
    values = {k: _number(entry[k], f"{where}.{k}") for k in SOURCE_KEYS if k != "stability"}
    check(isinstance(entry["stability"], str), f"{where}.stability={entry['stability']!r} must be a letter A-F")
    check_source_range(values["emission_rate"], values["wind_speed"], f"{where}: ")
    try:
        return Source(stability=entry["stability"], **values)
    except PlumetraceError as exc:
        raise PlumetraceError(f"{where}: {exc}") from None
