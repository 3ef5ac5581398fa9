"""Map generation as in the paper's Experimental Design.

Iterate a parameter grid (wind speed u, emission rate Q, stability class), each combination a
plume "centred at the origin"; for every map draw M of them (without replacement), put each on
its own random cell (stack height H = k * dx from the cell), and superpose the fields
(Eq. multiple-point-source) on the grid points (i, j, k) * dx.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from plumetrace.config import build_dataclass, load_preset, section
from plumetrace.errors import check
from plumetrace.physics import STABILITY_CLASSES, Source, concentration
from plumetrace.physics.dispersion import check_scheme, check_stability

MAX_SOURCES = 10
"""The most sources a map may have: every evaluation scores an episode against the oracle's exact
plan (policies/oracle.py), which covers up to this many; maps, scenario files and datasets with
more are refused when they are read or made, not later by evaluate or simulate."""

MAX_EMISSION_RATE = 1e6
"""The largest emission rate a map may have, g/s (a tonne a second; the paper's are 5..20): far
larger rates overflow the field to infinity near a source."""
MIN_WIND_SPEED, MAX_WIND_SPEED = 0.01, 100.0
"""The range of a source's wind speed, m/s (the paper's are 2..10): the concentration grows as
1/u, and the Gaussian plume model does not hold in a near calm or a hurricane."""


def check_source_range(emission_rate: float, wind_speed: float, where: str = "") -> None:
    """A source's emission rate and wind speed within the maps' ranges (checked before a field is
    computed, so no overflow warning or infinite cell comes first)."""
    check(
        0 <= emission_rate <= MAX_EMISSION_RATE,
        f"{where}emission rate {emission_rate!r} g/s must be in 0..{MAX_EMISSION_RATE:g}",
    )
    check(
        MIN_WIND_SPEED <= wind_speed <= MAX_WIND_SPEED,
        f"{where}wind speed {wind_speed!r} m/s must be in {MIN_WIND_SPEED:g}..{MAX_WIND_SPEED:g}",
    )


@dataclass(frozen=True)
class GridConfig:
    """The search volume: a box of cells, cell (i, j, k) is the point (i, j, k) * cell_size."""

    nx: int = 16
    """Cells along x (the default wind direction)."""
    ny: int = 16
    """Cells along y."""
    nz: int = 16
    """Cells along z; k = 0 is ground level."""
    cell_size: float = 1.0
    """Edge of a cell, metres."""

    def __post_init__(self) -> None:
        for name in ("nx", "ny", "nz"):
            value = getattr(self, name)
            check(_is_int(value) and value >= 1, f"grid size {name}={value!r} must be an integer >= 1")
        check(
            _is_number(self.cell_size) and np.isfinite(self.cell_size) and self.cell_size > 0,
            f"cell_size {self.cell_size!r} must be a number > 0 metres",
        )

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.nx, self.ny, self.nz)

    def check_fits(self, n_maps: int = 1) -> None:
        """Refuse ``n_maps`` fields of this grid that memory cannot hold (each map's field, the
        points and a few temporaries of its computation: about 12 float64 per cell), before any
        is computed."""
        from plumetrace.errors import available_memory, check_memory

        per_cell = 8 * 12
        most = int(0.8 * available_memory() / (per_cell * n_maps))
        check_memory(
            float(n_maps) * self.n_cells * per_cell,
            f"{n_maps} map(s) of {self.nx}x{self.ny}x{self.nz} cells (at most {most} cells fit)",
        )

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny * self.nz

    def points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Metre coordinates of every cell, each of shape (nx, ny, nz)."""
        i, j, k = np.meshgrid(np.arange(self.nx), np.arange(self.ny), np.arange(self.nz), indexing="ij")
        return i * self.cell_size, j * self.cell_size, k * self.cell_size


@dataclass(frozen=True)
class GeneratorConfig:
    """How a map dataset is generated. Defaults reproduce the paper's 40-map, 20/20 dataset."""

    grid: GridConfig = field(default_factory=GridConfig)
    """The search volume."""
    n_sources: int = 2
    """Sources M per map (with ``max_sources``: the fewest a map may have)."""
    n_maps: int = 40
    """Maps in the dataset."""
    n_train: int = 20
    """Maps 0..n_train-1 form the train split, the rest the test split."""
    wind_speeds: tuple[float, ...] = (2.0, 4.0, 6.0, 8.0, 10.0)
    """Wind speeds u (m/s) of the parameter grid."""
    emission_rates: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0)
    """Emission rates Q (g/s) of the parameter grid."""
    stabilities: tuple[str, ...] = STABILITY_CLASSES
    """Stability classes of the parameter grid."""
    scheme: str = "briggs_rural"
    """Sigma scheme: briggs_rural, briggs_urban or pasquill_gifford."""
    wind_direction: float = 0.0
    """Heading the wind blows towards, degrees from +x (the paper: 0)."""
    seed: int = 0
    """Root seed; the same seed gives the same maps bit for bit."""
    max_sources: int | None = None
    """The most sources a map may have: each map draws its M uniformly from n_sources..max_sources
    (docs/hidden-count.md); None (or n_sources): every map has n_sources."""

    def __post_init__(self) -> None:
        check_scheme(self.scheme)
        check(len(self.stabilities) > 0, "stabilities must name at least one class of A..F")
        for s in self.stabilities:
            check_stability(s)
        check(len(self.wind_speeds) > 0, "wind_speeds must list at least one speed (m/s, > 0)")
        for u in self.wind_speeds:
            check(_is_number(u), f"wind speed {u!r} in wind_speeds must be a number of m/s")
            check_source_range(0.0, u, "wind_speeds: ")
        check(len(self.emission_rates) > 0, "emission_rates must list at least one rate (g/s, >= 0)")
        for q in self.emission_rates:
            check(_is_number(q), f"emission rate {q!r} in emission_rates must be a number of g/s")
            check_source_range(q, MIN_WIND_SPEED, "emission_rates: ")
        check(isinstance(self.grid, GridConfig), f"grid {self.grid!r} must be a GridConfig")
        check(
            _is_int(self.n_sources) and 1 <= self.n_sources <= MAX_SOURCES,
            f"n_sources {self.n_sources!r} must be an integer 1..{MAX_SOURCES}",
        )
        check(
            self.n_sources <= self.grid.n_cells,
            f"n_sources {self.n_sources} exceeds the {self.grid.n_cells} cells of the "
            f"{self.grid.nx}x{self.grid.ny}x{self.grid.nz} grid (each source needs its own cell)",
        )
        check(
            self.max_sources is None
            or (_is_int(self.max_sources) and self.n_sources <= self.max_sources <= MAX_SOURCES),
            f"max_sources {self.max_sources!r} must be None or an integer n_sources..{MAX_SOURCES} "
            f"(n_sources={self.n_sources})",
        )
        check(
            self.most_sources <= self.grid.n_cells,
            f"max_sources {self.max_sources} exceeds the {self.grid.n_cells} cells of the grid",
        )
        check(_is_int(self.n_maps) and self.n_maps >= 1, f"n_maps {self.n_maps!r} must be an integer >= 1")
        check(
            _is_int(self.n_train) and 0 <= self.n_train <= self.n_maps,
            f"n_train {self.n_train!r} must be an integer between 0 and n_maps={self.n_maps}",
        )
        check(
            _is_number(self.wind_direction) and np.isfinite(self.wind_direction),
            f"wind_direction {self.wind_direction!r} must be a finite number of degrees",
        )
        check(_is_int(self.seed) and self.seed >= 0, f"seed {self.seed!r} must be a non-negative integer")

    @property
    def varying(self) -> bool:
        """Whether each map draws its own source count (max_sources above n_sources)."""
        return self.max_sources is not None and self.max_sources > self.n_sources

    @property
    def most_sources(self) -> int:
        """The most sources a map of this config has (the datasets' source axis)."""
        return self.max_sources if self.varying else self.n_sources

    @property
    def n_combinations(self) -> int:
        return len(self.wind_speeds) * len(self.emission_rates) * len(self.stabilities)

    def check_drawable(self) -> None:
        """Generation draws n_sources distinct parameter combinations per map: enough must exist.

        (Checked at generation, not construction: a user's own scenario may give two sources
        the same weather.)
        """
        check(
            self.most_sources <= self.n_combinations,
            f"n_sources {self.most_sources} exceeds the {self.n_combinations} parameter combinations "
            f"(wind speeds x emission rates x stabilities) it draws from without replacement",
        )
        from plumetrace.errors import check_memory

        g = self.grid
        check_memory(
            float(self.n_maps) * g.nx * g.ny * g.nz * 8 * 3,  # fields (float64) + one map's temporaries
            f"{self.n_maps} maps of {g.nx}x{g.ny}x{g.nz} cells",
        )

    def to_dict(self) -> dict:
        """The settings as a plain mapping; ``max_sources`` only when set (so a fixed-count
        config, and its cache key and file metadata, is what it was before the field existed)."""
        out = asdict(self)
        if self.max_sources is None:
            del out["max_sources"]
        return out

    @classmethod
    def from_dict(cls, data: dict) -> GeneratorConfig:
        """The config of a to_dict() mapping; unknown keys and wrong types are PlumetraceErrors."""
        return build_dataclass(cls, data, where="generator")


def generator_config_from_dict(data: Mapping, where: str = "maps") -> GeneratorConfig:
    """A GeneratorConfig from a [maps] table. If n_maps is set and n_train is not, the split is
    the paper's 50/50 (n_train = n_maps // 2)."""
    data = dict(data)
    if "n_maps" in data and "n_train" not in data and isinstance(data["n_maps"], int):
        data["n_train"] = data["n_maps"] // 2
    return build_dataclass(GeneratorConfig, data, where=where)


def generator_config_from_toml(path: str | Path, table: str = "maps") -> GeneratorConfig:
    """The GeneratorConfig in table ``[maps]`` (with ``[maps.grid]``) of a TOML file or preset."""
    return generator_config_from_dict(section(load_preset(path), table), where=table)


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def parameter_grid(config: GeneratorConfig) -> list[tuple[float, float, str]]:
    """Every (wind speed, emission rate, stability) combination, in a fixed order."""
    return list(itertools.product(config.wind_speeds, config.emission_rates, config.stabilities))


def field_of(sources: list[Source], grid: GridConfig, scheme: str, wind_direction: float) -> np.ndarray:
    """The superposed concentration on every cell of the grid, shape (nx, ny, nz), float64."""
    x, y, z = grid.points()
    return concentration(sources, x, y, z, scheme=scheme, wind_direction=wind_direction)


def draw_sources(config: GeneratorConfig, rng: np.random.Generator) -> tuple[np.ndarray, list[Source]]:
    """One map's sources: their cells (M, 3) and Source records. With a varying count
    (``config.varying``) M is drawn first, uniformly from n_sources..max_sources."""
    config.check_drawable()
    grid = config.grid
    combos = parameter_grid(config)
    count = int(rng.integers(config.n_sources, config.max_sources + 1)) if config.varying else config.n_sources
    picks = rng.choice(len(combos), size=count, replace=False)
    flat = rng.choice(grid.n_cells, size=count, replace=False)
    cells = np.stack(np.unravel_index(flat, grid.shape), axis=-1).astype(np.int64)
    sources = []
    for (i, j, k), pick in zip(cells, picks):
        u, q, stability = combos[pick]
        sources.append(
            Source(
                x=i * grid.cell_size,
                y=j * grid.cell_size,
                height=k * grid.cell_size,
                emission_rate=q,
                wind_speed=u,
                stability=stability,
            )
        )
    return cells, sources
