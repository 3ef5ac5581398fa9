"""The moving plume in the env: puffs (physics/puffs.py) released by a map's sources, as the
core's plume when ``EnvConfig.puffs`` is set.

One env step is one puff step: ``PuffConfig.time_step`` seconds of simulated time pass while the
drones move one cell. An episode starts on a developed plume: its puffs are stepped for
``spin_up_steps`` (the puffs' lifetime) before the first reading, so every slot of the ring is in
use. Each episode's wind comes from its own Generator: handed in (the suites key it by the
episode's seed, so every policy meets the same puffs) or spawned from the core's Generator.

The concentration at a drone is the sum over the live puffs at its cell's centre; values below
the detection threshold (``threshold`` g/m^3, or ``relative_threshold`` of the map's steady
peak, the larger) read 0 before the sensor model applies, so a drone off a puff reads nothing.
"""

from __future__ import annotations

import math

import numpy as np

from plumetrace.errors import check
from plumetrace.physics.puff_field import compiled_sum, exponent_cutoff, puff_concentration
from plumetrace.physics.puff_kernels import point_puff_sum
from plumetrace.physics.puffs import PuffConfig, PuffState, puff_init, puff_put, puff_step

PUFF_SALT = 0x70756666  # "puff": an episode's puff Generator is SeedSequence([seed, PUFF_SALT])
DEFAULT_MEANDER = 10.0
"""Std of the wind heading's wander, degrees, of the moving plume that ``moving_plume`` gives by default."""
CUTOFF_SIGMAS = 8.0
"""Puffs further than this many of their sigmas from a drone are skipped (numba path): a reading
drops by at most 2 exp(-32) of the sum of the puffs' peaks, far below any sensor's noise."""


def moving_plume(maps, meander: float = DEFAULT_MEANDER, **overrides) -> PuffConfig:
    """The moving plume for the maps of ``maps`` (a MapDataset): a quarter-second step, two puffs
    per source and step, puffs living long enough to cross the grid at the slowest wind (2 m/s)
    and culled past its diagonal, the maps' sigma scheme, the heading wandering by ``meander``
    degrees over five seconds, and readings below a thousandth of the map's steady peak reading
    0. ``overrides``: any other PuffConfig field."""
    grid = maps.grid
    extent = float(np.linalg.norm(np.asarray(grid.shape, dtype=np.float64) * grid.cell_size))
    settings = dict(
        scheme=maps.config.scheme,
        time_step=0.25,
        puffs_per_step=2,
        lifetime=math.ceil(extent / 2.0),
        cull_distance=math.ceil(extent),
        meander=meander,
        meander_time=5.0,
        relative_threshold=1e-3,
    )
    settings.update(overrides)
    return PuffConfig(**settings)


def spin_up_steps(config: PuffConfig) -> int:
    """Puff steps taken before an episode's first reading: one lifetime, so the plume is developed."""
    return config.age_slots


def episode_puff_rngs(seeds) -> list[np.random.SeedSequence]:
    """One puff SeedSequence per episode seed (the suites' noise seeds)."""
    return [np.random.SeedSequence([int(s), PUFF_SALT]) for s in np.asarray(seeds).reshape(-1)]


def start_puffs(config: PuffConfig, sources: list, wind_direction: float, rngs) -> PuffState:
    """The developed puffs of new episodes (one source list and one Generator or SeedSequence each)."""
    state = puff_init(config, sources, wind_direction, len(sources), list(rngs))
    for _ in range(spin_up_steps(config)):
        puff_step(state, config)
    return state


def reset_puffs(core, state, rows: np.ndarray, map_index: np.ndarray, rng, puff_rngs) -> PuffState:
    """Start the puffs of ``rows`` (on maps ``map_index``, core indices) in ``state.puffs``; returns
    the new rows' puffs. ``puff_rngs``: one per row, or None to spawn them from ``rng``."""
    n = len(rows)
    if puff_rngs is None:
        puff_rngs = episode_puff_rngs(rng.integers(2**63, size=n))
    else:
        puff_rngs = list(puff_rngs)
        check(len(puff_rngs) == n, f"puff_rngs: {len(puff_rngs)} given for {n} episodes")
    sources = [core.map_sources[int(i)] for i in map_index]
    fresh = start_puffs(core.config.puffs, sources, core.dataset.config.wind_direction, puff_rngs)
    if state.puffs is None or state.puffs.n_episodes != state.n_envs:
        check(n == state.n_envs, "the first reset of a moving-plume state must start every row")
        state.puffs = fresh
    else:
        puff_put(state.puffs, rows, fresh)
    return fresh


def puff_readings(core, puffs: PuffState, positions: np.ndarray, map_index: np.ndarray) -> np.ndarray:
    """True concentrations (E, N) at drones' cells (E, N, 3) from their episodes' puffs, thresholded."""
    config = core.config.puffs
    points = positions * core.dataset.config.grid.cell_size
    conc = puff_concentration(puffs, points, config.threshold, cutoff_sigmas=CUTOFF_SIGMAS)
    if config.relative_threshold > 0:
        floor = config.relative_threshold * core.field_max.take(map_index)
        conc[conc < floor[:, None]] = 0.0
    return conc


class OneEpisodePuffs:
    """The moving plume of one episode, stepped and read without the batch's checks and array
    passes (envs/single.SingleEpisode's path): ``step()`` is puff_step and ``read(cells)`` the
    thresholded concentrations of puff_readings at the drones' cells (flat indices), the same
    floats as the core at E = 1. None from ``for_core`` without numba (the core's path then)."""

    def __init__(self, core):
        self.config = core.config.puffs
        self.cell_size = float(core.dataset.config.grid.cell_size)
        self.strides = (int(core.strides[0]), int(core.strides[1]))
        self.field_max = core.field_max
        self.mean_heading = float(core.dataset.config.wind_direction)
        self.cutoff = exponent_cutoff(CUTOFF_SIGMAS)
        self.puffs: PuffState | None = None
        self.floor = 0.0
        self._out = np.empty((1, core.n_agents))

    @classmethod
    def for_core(cls, core):
        return cls(core) if core.moving and point_puff_sum() is not None else None

    def load(self, puffs: PuffState, map_index: int) -> None:
        """A new episode: its puffs (E = 1) on the core's map ``map_index``."""
        self.puffs = puffs
        # puff_readings' floor: relative_threshold x the map's steady peak, as NumPy multiplies it
        self.floor = float(self.config.relative_threshold * self.field_max[map_index])

    def step(self) -> None:
        puff_step(self.puffs, self.config)

    def heading(self) -> float:
        """wind_heading's value for this episode, in Python floats: math.degrees multiplies by
        the same 180 / pi as np.rad2deg, and float % is NumPy's floor remainder."""
        return (self.mean_heading + math.degrees(self.puffs.direction.item(0))) % 360.0

    def read(self, cells: list[int]) -> list[float]:
        s0, s1, cell = self.strides[0], self.strides[1], self.cell_size
        points = []
        for f in cells:
            x, rest = divmod(f, s0)
            y, z = divmod(rest, s1)
            points.append((x * cell, y * cell, z * cell))  # positions * cell_size, as the core
        out = self._out
        compiled_sum(self.puffs, np.array([points]), self.cutoff, out)
        threshold, floor = self.config.threshold, self.floor
        conc = out[0].tolist()
        if threshold > 0:
            conc = [c if c >= threshold else 0.0 for c in conc]
        if self.config.relative_threshold > 0:
            conc = [0.0 if c < floor else c for c in conc]
        return conc


def wind_heading(core, state) -> np.ndarray:
    """(E,) the wind heading each episode's anemometer reads now, degrees from +x in [0, 360)."""
    mean = float(core.dataset.config.wind_direction)
    if state.puffs is None:
        return np.full(state.n_envs, mean % 360.0)
    return (mean + np.rad2deg(state.puffs.direction)) % 360.0


def puff_track(maps, map_id: int, config: PuffConfig, seed: int, n_steps: int) -> list[np.ndarray]:
    """The live puffs' centres (K_t, 3), metres, at steps 0..n_steps of the episode on map
    ``map_id`` (a dataset id) whose puffs come from ``seed`` (a suite's noise seed): the puffs its
    drones met, which do not depend on their moves (for figures)."""
    rngs = episode_puff_rngs([seed])
    state = start_puffs(config, [maps.sources(int(map_id))], maps.config.wind_direction, rngs)
    track = []
    for t in range(n_steps + 1):
        if t:
            puff_step(state, config)
        live = state.alive[0]
        track.append(np.stack([state.x[0][live], state.y[0][live], state.height[0][live]], axis=-1))
    return track
