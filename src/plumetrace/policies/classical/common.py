"""What the classical searchers share: row selection for the runner (``Selectable``, from
``policies.base``), the grid and wind frame they plan in, dead reckoning under dropouts and the
move towards a target cell."""

from __future__ import annotations

import numpy as np

from plumetrace.envs.core import MOVES
from plumetrace.policies.base import Selectable, TaskInfo

__all__ = ["CONE_TABLE_CELLS", "Frame", "Selectable", "reckon", "stretches", "toward"]

CONE_TABLE_CELLS = 8192
"""Grids up to this many cells look plume cones up in a (C, C) table; larger ones compute them."""


class Frame:
    """The grid and the wind frame a searcher works in (downwind, crosswind, vertical axes)."""

    def __init__(self, task: TaskInfo):
        self.task = task
        self.shape = np.asarray(task.grid_shape, dtype=np.int64)
        nx, ny, nz = (int(n) for n in self.shape)
        self.strides = np.array([ny * nz, nz, 1], dtype=np.int64)
        self.n_cells = nx * ny * nz
        self.coords = np.stack(np.unravel_index(np.arange(self.n_cells), (nx, ny, nz)), axis=-1)
        theta = np.deg2rad(task.wind_direction)
        self.downwind = np.array([np.cos(theta), np.sin(theta), 0.0])
        self.crosswind = np.array([-np.sin(theta), np.cos(theta), 0.0])
        self.upwind_move = int(np.argmax(MOVES @ -self.downwind))
        # neighbour probing order: upwind first, downwind last (ties by action index)
        self.probe_order = np.argsort(-(MOVES @ -self.downwind), kind="stable")
        self.n_upwind = int(((MOVES @ -self.downwind) > 1e-9).sum())
        new = self.coords[:, None, :] + MOVES[None]
        inside = ((new >= 0) & (new < self.shape)).all(-1)
        self.neighbours = np.where(inside, (np.clip(new, 0, self.shape - 1) @ self.strides), -1)  # (C, 6)
        # probe cells of a climb, in priority order: with a diagonal wind the cell diagonally
        # upwind first (the plume axis runs diagonally, so the source sits diagonal to the peak),
        # then the six neighbours, upwind first
        offsets = [MOVES[m] for m in self.probe_order]
        self.n_upwind_probes = self.n_upwind
        self.source_offset = MOVES[self.upwind_move]  # where the source sits relative to the peak
        self.diagonal = min(abs(self.downwind[0]), abs(self.downwind[1])) > 0.2
        if self.diagonal:
            self.source_offset = np.array([-np.sign(self.downwind[0]), -np.sign(self.downwind[1]), 0], dtype=np.int64)
            offsets.insert(0, self.source_offset)
            self.n_upwind_probes += 1
        offsets = np.array(offsets, dtype=np.int64)
        new = self.coords[:, None, :] + offsets[None]
        inside = ((new >= 0) & (new < self.shape)).all(-1)
        self.probe_cells = np.where(inside, (np.clip(new, 0, self.shape - 1) @ self.strides), -1)  # (C, K)
        self._cones: dict[float, np.ndarray] = {}

    def flat(self, cells: np.ndarray) -> np.ndarray:
        return cells @ self.strides

    def cone(self, apex: np.ndarray, slope: float = 0.5) -> np.ndarray:
        """(R, C) cells in the plume cone downwind of each apex cell (R, 3): the cells a source
        there dominates, which a searcher stops climbing once it has found that source. Looked
        up in a (C, C) table built once per slope on grids up to CONE_TABLE_CELLS cells."""
        if self.n_cells > CONE_TABLE_CELLS:
            return self._cone_rows(apex, slope)
        key = float(slope)
        if key not in self._cones:
            table = np.zeros((self.n_cells, self.n_cells), dtype=bool)
            for lo in range(0, self.n_cells, 256):
                table[lo : lo + 256] = self._cone_rows(self.coords[lo : lo + 256], key)
            self._cones[key] = table
        return self._cones[key][self.flat(apex)]

    def _cone_rows(self, apex: np.ndarray, slope: float) -> np.ndarray:
        rel = (self.coords[None, :, :] - apex[:, None, :]).astype(np.float32)
        along = rel @ self.downwind.astype(np.float32)
        width = slope * along + 1.0
        lateral = np.abs(rel @ self.crosswind.astype(np.float32))
        return (along > 0.5) & (lateral <= width) & (np.abs(rel[..., 2]) <= width)

    def sweep_order(self) -> np.ndarray:
        """Every cell once, boustrophedon: rows along x, snaking over y, then over z."""
        nx, ny, nz = (int(n) for n in self.shape)
        cells = []
        for k in range(nz):
            ys = range(ny) if k % 2 == 0 else range(ny - 1, -1, -1)
            for r, j in enumerate(ys):
                xs = range(nx) if (r + k * ny) % 2 == 0 else range(nx - 1, -1, -1)
                cells.extend((i, j, k) for i in xs)
        return self.flat(np.array(cells, dtype=np.int64))


def reckon(pos: np.ndarray, reported: np.ndarray, guess: np.ndarray, last: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Cells (E, N, 3) to plan from under dropouts: the reported cell where ``reported`` (a current
    message, a failed drone, a new episode), else the last planned cell moved by the last command
    (``guess``, ``last``), kept on the grid. The caller stores both after acting."""
    ahead = np.clip(guess + MOVES[last], 0, shape - 1)
    return np.where(reported[..., None], pos, ahead)


def toward(diff: np.ndarray) -> np.ndarray:
    """Action reducing the first nonzero axis of diff (..., 3), x first; Forward when zero."""
    axis = np.argmax(diff != 0, axis=-1)
    sign = np.take_along_axis(diff, axis[..., None], -1)[..., 0]
    return (2 * axis + (sign < 0)).astype(np.int64)


def stretches(order: np.ndarray, n_agents: int) -> np.ndarray:
    """(N, C) the cell order split into N equal consecutive stretches, one per agent: agent a's
    path is the whole order, starting at its stretch."""
    return np.stack([np.roll(order, -((a * len(order)) // n_agents)) for a in range(n_agents)])
