"""One episode of a PlumeCore, stepped in plain Python: the core's own path for E = 1.

At one episode the batched NumPy step is mostly call overhead, so the core offers this stepper
for the single-episode shells. It applies the rules of :class:`PlumeCore.step` (moves over the
core's step table, the shared found set, both reward rules, termination and truncation, the
sensor's draws in the same order) to Python lists, and builds the CoreState only when it is read.
On the moving plume (puffs) the drones' cells are read from the episode's puffs, stepped
once per step (envs/moving.OneEpisodePuffs: the core's puff step and readings at E = 1,
without the batch's overhead). With faults, no-fly cells or the declare task it steps through
``PlumeCore.step`` itself (and on puffs without numba). The parity tests (tests/envs/test_env_parity.py) check that both
paths agree exactly, readings included.

    episode = SingleEpisode(core)
    episode.reset(rng)                       # the core's reset at E = 1
    reward, terminated, truncated = episode.step([0, 4], rng)
    episode.observation(); episode.state     # (obs_size,) and the CoreState (E = 1)
"""

from __future__ import annotations

import numpy as np

from plumetrace.envs.core import FIND_REWARD, N_ACTIONS, STEP_PENALTY, CoreState, PlumeCore
from plumetrace.envs.moving import OneEpisodePuffs

_TABLE_AS_LIST = 6_000_000  # step tables up to this size are kept as a Python list (faster to index)


class SingleEpisode:
    """The state and the step of one episode of ``core``; see the module docstring."""

    def __init__(self, core: PlumeCore):
        self.core = core
        table = core.flat_step
        self._flat_step = table.tolist() if table.size <= _TABLE_AS_LIST else table
        self._s0, self._s1 = int(core.strides[0]), int(core.strides[1])
        self._literal = core.config.reward_rule == "paper_literal"
        self._max_steps = core.config.max_steps
        self._count_found = core.config.observe_found_count
        self._n_sources = core.n_sources
        self._sensor = core.config.sensor
        self._plain_sensor = self._sensor.reads_plain(core.n_agents)
        self._puffs = None if core.faulty or core.declare else OneEpisodePuffs.for_core(core)
        """The moving plume's own stepper (None: steady, or steps go through the core)."""
        self.through_core = core.faulty or core.declare or (core.moving and self._puffs is None)
        """Whether steps go through ``PlumeCore.step`` (faults, no-fly cells, the declare task, puffs
        without numba)."""
        self.map_index = 0
        """The episode's map, as an index into the core's maps."""
        self.flat: list[int] = []
        """Each drone's flat cell index."""
        self.n_found = 0
        """Sources found so far."""
        self.steps = 0
        """Joint steps taken."""
        self._state: CoreState | None = None
        self._synced = True

    def reset(self, rng: np.random.Generator, **options) -> None:
        """A new episode: ``PlumeCore.reset`` at E = 1 with ``options`` (map_index, starts, noise_k)."""
        self._load(self.core.reset(1, rng, **options))

    def _load(self, state: CoreState) -> None:
        core = self.core
        self._state = state
        self.map_index = int(state.map_index[0])
        self._field_row = core.fields[self.map_index]
        self._sources = core.source_flat[self.map_index].tolist()
        self.flat = core.flat(state.positions)[0].tolist()
        self._found = state.found[0].tolist()  # padding slots (varying counts) start found
        self._n_real = self._n_sources - sum(self._found)
        self.n_found = 0
        self.steps = 0
        self._k = float(state.noise_k[0])
        self._readings = state.readings[0].tolist()
        if self._puffs is not None:
            self._puffs.load(state.puffs, self.map_index)
        self._synced = True

    @property
    def state(self) -> CoreState:
        """The episode's CoreState (E = 1), brought up to date when read; None before reset()."""
        if not self._synced:
            s = self._state
            s.positions[0] = [self._cell(f) for f in self.flat]
            s.readings[0] = self._readings
            s.found[0] = self._found
            s.steps[0] = self.steps
            self._synced = True
        return self._state

    def _cell(self, f: int) -> tuple[int, int, int]:
        x, rest = divmod(f, self._s0)
        y, z = divmod(rest, self._s1)
        return x, y, z

    def step(self, moves: list[int], rng: np.random.Generator) -> tuple[float, bool, bool]:
        """Apply one move per drone (integers in 0..5, already checked); returns reward, terminated,
        truncated."""
        if self.through_core:
            return self._step_core(moves, rng)
        flat, table, sources, found = self.flat, self._flat_step, self._sources, self._found
        n_new = 0
        on_source = False
        for i, a in enumerate(moves):
            f = flat[i]
            f += table[f * N_ACTIONS + a]
            flat[i] = f
            if f in sources:
                on_source = True
                for m, cell in enumerate(sources):
                    if cell == f and not found[m]:
                        found[m] = True
                        n_new += 1
        if n_new:
            reward = FIND_REWARD * n_new
            self.n_found += n_new
        else:
            reward = 0.0 if (on_source and self._literal) else STEP_PENALTY
        self.steps += 1
        terminated = self.n_found == self._n_real
        truncated = not terminated and self.steps >= self._max_steps
        self._read(rng)
        self._synced = False
        return float(reward), terminated, truncated

    def _step_core(self, moves: list[int], rng: np.random.Generator) -> tuple[float, bool, bool]:
        """The core's batched step at one episode, then the Python copies."""
        state = self._state
        reward, terminated, truncated = self.core.step(state, np.array([moves], dtype=np.int64), rng)
        self.flat = self.core.flat(state.positions)[0].tolist()
        self._found = state.found[0].tolist()
        self.n_found = int(self.core.found_count(state)[0])
        self.steps = int(state.steps[0])
        self._readings = state.readings[0].tolist()
        return float(reward[0]), bool(terminated[0]), bool(truncated[0])

    def _read(self, rng: np.random.Generator) -> None:
        """The drones' readings at their cells, with the draws ``SensorConfig.read`` makes (on the
        moving plume after one puff step, as the core's step)."""
        if self._puffs is not None:
            self._puffs.step()
            conc = self._puffs.read(self.flat)
        else:
            row = self._field_row
            conc = [row.item(f) for f in self.flat]
        if self._plain_sensor:
            self._readings = self._sensor.read_plain(conc, self._k, rng)
            return
        readings = self.core.sense(np.array([conc]), np.array([self.map_index]), np.array([self._k]), rng)
        self._readings = readings[0].tolist()

    def wind_heading(self) -> float:
        """The anemometer's heading now (``PlumeCore.wind_heading``), without bringing the state up to date."""
        if self._puffs is not None:
            return self._puffs.heading()
        return float(self.core.wind_heading(self._state)[0])

    def observation(self) -> np.ndarray:
        """The joint observation (obs_size,), as ``PlumeCore.observation`` builds it."""
        if self.through_core:
            return self.core.observation(self._state)[0]
        values = []
        for f, r in zip(self.flat, self._readings):
            x, rest = divmod(f, self._s0)
            y, z = divmod(rest, self._s1)
            values += (r, x, y, z)
        if self._count_found:
            values.append(self.n_found)
        return np.array(values, dtype=np.float64)

    def action_mask(self) -> np.ndarray:
        """(N, 6) bool: the moves that stay on the grid and out of no-fly cells."""
        if self.through_core:
            return self.core.action_mask(self._state)[0]
        return self.core.inside[self.flat]
