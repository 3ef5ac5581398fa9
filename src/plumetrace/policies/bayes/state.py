"""The planner's memory, rows = episodes: a few tables composed into ``BayesState``.

Every table is a dataclass whose fields are per-row arrays declared with ``column`` (the value a
row starts from, the dtype, the trailing shape) or nested tables; ``RowTable`` creates, resets
and selects rows over all of them, so a new field is one line in its table and nothing else.

- ``History``: what the swarm has read and where it has been (shared by both beliefs);
- ``Belief``: one belief over the next source: statistics, positive residuals, confirmations;
- ``Finds``: what the found count told (finds to place, the known source cells);
- ``Swarm``: the planner's memory of its drones (probe goals, dead reckoning under faults);
- ``BayesState.shadow``: a second ``Belief``, over the next source given the best cell's
  hypothesis (``BayesConfig.condition_prob``), reading the same history.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np

from plumetrace.policies.base import select_rows
from plumetrace.policies.bayes.config import NEG


def column(fill, dtype, *dims):
    """A per-row array field: shape (rows, *dims), ``fill`` wherever a row (re)starts. A dim is
    an int or the name of a size given to ``RowTable.empty``."""
    return field(metadata={"fill": fill, "dtype": dtype, "dims": dims})


@functools.cache
def _layout(cls) -> tuple[tuple, tuple, tuple]:
    """A table class's fields, read once: its columns (name, fill, dtype, dims), its nested tables
    (name, class) and every field's name."""
    fs = dataclasses.fields(cls)
    columns = tuple(
        (f.name, f.metadata["fill"], f.metadata["dtype"], f.metadata["dims"]) for f in fs if "fill" in f.metadata
    )
    tables = tuple((f.name, f.metadata["table"]) for f in fs if "fill" not in f.metadata)
    return columns, tables, tuple(f.name for f in fs)


class RowTable:
    """Row-wise creation, reset and selection over a dataclass's ``column`` fields and nested
    tables (a nested table may be None)."""

    @classmethod
    def empty(cls, n_rows: int, **sizes):
        columns, tables, _ = _layout(cls)
        values = {}
        for name, fill, dtype, dims in columns:
            shape = (n_rows,) + tuple(sizes[d] if isinstance(d, str) else d for d in dims)
            values[name] = np.full(shape, fill, dtype)
        for name, sub in tables:
            values[name] = sub.empty(n_rows, **sizes)
        return cls(**values)

    def reset_rows(self, rows: np.ndarray) -> None:
        columns, tables, _ = _layout(type(self))
        for name, fill, _, _ in columns:
            getattr(self, name)[rows] = fill
        for name, _ in tables:
            value = getattr(self, name)
            if value is not None:
                value.reset_rows(rows)

    def subset(self, keep: np.ndarray):
        """A copy holding the rows ``keep``, in order."""
        return type(self)(**{name: select_rows(getattr(self, name), keep) for name in _layout(type(self))[2]})


def table(cls):
    """A field holding a nested table ``cls``."""
    return field(metadata={"table": cls})


def grow(arr: np.ndarray, size: int, fill) -> np.ndarray:
    """``arr`` with at least ``size`` columns (axis 1), doubling its capacity when it grows."""
    if arr.shape[1] >= size:
        return arr
    new_cap = max(size, 2 * arr.shape[1])
    out = np.full((arr.shape[0], new_cap) + arr.shape[2:], fill, dtype=arr.dtype)
    out[:, : arr.shape[1]] = arr
    return out


@dataclass
class Stats(RowTable):
    """Per-hypothesis sufficient statistics, each (R, n_hyp) float32 (see ``belief``)."""

    lo: np.ndarray = column(np.inf, np.float32, "n_hyp")
    """Smallest residual of a positive reading (+inf: none)."""
    n: np.ndarray = column(0.0, np.float32, "n_hyp")
    """Residuals within DELTA of lo."""
    a1: np.ndarray = column(0.0, np.float32, "n_hyp")
    """Sum of (d - lo) over the cluster."""
    a2: np.ndarray = column(0.0, np.float32, "n_hyp")
    """Sum of (d - lo)^2 over the cluster."""
    zb1: np.ndarray = column(NEG, np.float32, "n_hyp")
    """Largest log g - log bound over bounded readings (NEG: none)."""
    zb2: np.ndarray = column(NEG, np.float32, "n_hyp")
    """Second largest."""


@dataclass
class History(RowTable):
    """Every reading the swarm has taken and the facts both beliefs share."""

    y: np.ndarray = column(0.0, np.float64, 64)
    """Readings in order (NaN: not delivered, unused), first ``length`` columns."""
    cell: np.ndarray = column(0, np.int16, 64, 3)
    """Their cells."""
    length: np.ndarray = column(0, np.int64)
    """Readings kept per row."""
    floor_log: np.ndarray = column(np.inf, np.float64)
    """Log of the smallest positive reading (the sensor's floor lies below it)."""
    visited: np.ndarray = column(False, bool, "n_cells")
    """Cells stood on after a move."""
    n_found: np.ndarray = column(-1, np.int64)
    """Sources found so far, as told (-1: not told)."""

    def append(self, rows: np.ndarray, y: np.ndarray, cells: np.ndarray) -> None:
        """Append readings y (R, N) at cells (R, N, 3) to the rows."""
        n = y.shape[1]
        need = int(self.length[rows].max()) + n
        self.y = grow(self.y, need, 0.0)
        self.cell = grow(self.cell, need, 0)
        cols = self.length[rows][:, None] + np.arange(n)
        self.y[rows[:, None], cols] = y
        self.cell[rows[:, None], cols] = cells
        self.length[rows] += n


@dataclass
class Belief(RowTable):
    """A belief over the next source given the confirmed ones."""

    stats: Stats = table(Stats)
    """The per-hypothesis statistics."""
    pos_cell: np.ndarray = column(0, np.int16, 32, 3)
    """Cells of the current positive (residual) readings, first ``n_pos`` columns."""
    pos_logy: np.ndarray = column(0.0, np.float32, 32)
    """Their log residuals."""
    n_pos: np.ndarray = column(0, np.int64)
    """Positive readings kept per row."""
    conf_hyp: np.ndarray = column(-1, np.int64, "n_src")
    """Confirmed hypotheses (-1: empty slot, ``STALE``: rebuild before use)."""
    conf_lq: np.ndarray = column(0.0, np.float64, "n_src")
    """Their log q."""
    source_floor: np.ndarray = column(np.inf, np.float64)
    """Relative floor: log of the floor the confirmed sources imply (+inf: none)."""
    absent: np.ndarray = column(0, np.int64)
    """Source slots known to be empty (a map with fewer sources than slots, its count told)."""

    def set_positives(self, rows: np.ndarray, cells: np.ndarray, logy: np.ndarray, at: np.ndarray) -> None:
        """Write positive readings (cells, log residuals) into the rows' slots ``at``."""
        need = int(np.max(at)) + 1
        self.pos_cell = grow(self.pos_cell, need, 0)
        self.pos_logy = grow(self.pos_logy, need, 0.0)
        self.pos_cell[rows, at] = cells
        self.pos_logy[rows, at] = logy


@dataclass
class Finds(RowTable):
    """What the found count told (finds of the main belief)."""

    src_cell: np.ndarray = column(-1, np.int64, "n_src")
    """Cells known to hold a found source (-1: empty)."""
    pending: np.ndarray = column(0, np.int64)
    """Finds reported this step, not yet placed on a cell."""
    banned: np.ndarray = column(False, bool, "n_cells")
    """Untold: cells that may not be confirmed again."""
    ended: np.ndarray = column(False, bool)
    """Episodes whose sources are all found."""
    p_remain: np.ndarray = column(1.0, np.float64)
    """Declare task: P(a source remains unfound) at the last plan (``count``)."""
    base: np.ndarray = column(0, np.int64)
    """The found set's count at the episode's start (its padding slots: a map with fewer
    sources than slots); finds are the rises from it."""


@dataclass
class Swarm(RowTable):
    """The planner's memory of its drones."""

    probe_goal: np.ndarray = column(-1, np.int64, "n_agents", 3)
    """Each drone's last probe goal (-1: none)."""
    guess: np.ndarray = column(0, np.int64, "n_agents", 3)
    """Faults: the cells planned from last step (dead reckoning)."""
    last_act: np.ndarray = column(0, np.int64, "n_agents")
    """Faults: the actions given last step."""
    was_alive: np.ndarray = column(True, bool, "n_agents")
    """Faults: alive before this step (so it made a move)."""
    finder: np.ndarray = column(True, bool, "n_agents")
    """Faults: the drones a find of this step may be credited to."""


@dataclass
class BayesState(RowTable):
    """Per-episode memory of the planner (rows = episodes)."""

    history: History = table(History)
    """Readings and shared facts."""
    belief: Belief = table(Belief)
    """The belief over the next unconfirmed source."""
    finds: Finds = table(Finds)
    """What the found count told."""
    swarm: Swarm = table(Swarm)
    """Memory of the drones."""
    shadow: Belief | None = table(Belief)
    """The belief given the best cell's hypothesis (``condition_prob``); None: not used."""

    @property
    def ended(self) -> np.ndarray:
        """(E,) bool: episodes whose sources are all found."""
        return self.finds.ended

    @property
    def visited(self) -> np.ndarray:
        """(E, n_cells) bool: cells stood on after a move."""
        return self.history.visited
