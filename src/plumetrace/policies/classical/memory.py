"""The swarm's shared memory of what it has seen, and the exploration paths that read it."""

from __future__ import annotations

import numpy as np

from plumetrace.policies.classical.common import Frame, stretches

_W = 64  # cells per block of the best-reading index
SCAN = 128  # cells an exploration pointer looks ahead per pass


class SwarmMemory:
    """What the agents have seen, shared over the radio (E rows): visited cells, the first
    reading of each, cells written off as lying in an already-found source's plume, and an
    index of the best open reading (block maxima, so finding it costs O(C / 64 + 64))."""

    def __init__(self, frame: Frame, n_envs: int, n_agents: int):
        C = frame.n_cells
        self.frame = frame
        self.blocks = -(-C // _W)
        self.visited = np.zeros((n_envs, C), dtype=bool)
        self.zero = np.zeros((n_envs, C), dtype=bool)  # visited and read exactly 0
        self.suppressed = np.zeros((n_envs, C), dtype=bool)
        self.value = np.full((n_envs, self.blocks * _W), -np.inf, dtype=np.float32)  # log reading of open cells
        self.block_max = np.full((n_envs, self.blocks), -np.inf, dtype=np.float32)
        self.explore_ptr = np.zeros((n_envs, n_agents), dtype=np.int64)
        self.guess = np.zeros((n_envs, n_agents, 3), dtype=np.int64)  # dead reckoning under dropouts
        self.last = np.zeros((n_envs, n_agents), dtype=np.int64)
        self.level = np.full((n_envs, C), -np.inf, dtype=np.float32)  # first log reading of every cell
        self.peak = np.full(n_envs, -np.inf, dtype=np.float32)  # highest log reading seen
        self.floor = np.full(n_envs, -np.inf, dtype=np.float32)  # log readings below it stay closed

    _ARRAYS = (
        "visited",
        "zero",
        "suppressed",
        "value",
        "block_max",
        "explore_ptr",
        "peak",
        "floor",
        "level",
        "guess",
        "last",
    )

    def subset(self, rows: np.ndarray) -> SwarmMemory:
        new = object.__new__(SwarmMemory)
        new.frame, new.blocks = self.frame, self.blocks
        for name in self._ARRAYS:
            setattr(new, name, getattr(self, name)[rows])
        return new

    def reset(self, rows: np.ndarray) -> None:
        for arr, fill in (
            (self.visited, False),
            (self.zero, False),
            (self.suppressed, False),
            (self.value, -np.inf),
            (self.block_max, -np.inf),
            (self.explore_ptr, 0),
            (self.peak, -np.inf),
            (self.floor, -np.inf),
            (self.level, -np.inf),
        ):
            arr[rows] = fill

    def observe(self, flat: np.ndarray, readings: np.ndarray, current: np.ndarray | None = None) -> None:
        """Record the agents' cells and readings (with ``current`` (E, N), only those entries:
        under faults a failed drone's or a stale message's entry is no new reading)."""
        E, N = flat.shape
        rows = np.repeat(np.arange(E), N)
        cells = flat.ravel()
        r = readings.ravel()
        if current is not None:
            keep = current.ravel()
            rows, cells, r = rows[keep], cells[keep], r[keep]
        fresh = ~self.visited[rows, cells]
        self.visited[rows, cells] = True
        new_zero = fresh & (r <= 0)
        self.zero[rows[new_zero], cells[new_zero]] = True
        logs = np.log(np.where(r > 0, r, 1.0)).astype(np.float32)
        positive = fresh & (r > 0)
        if positive.any():
            if current is None:
                np.maximum(self.peak, np.where(positive, logs, -np.inf).reshape(E, N).max(axis=1), out=self.peak)
            else:
                np.maximum.at(self.peak, rows[positive], logs[positive])
            self.level[rows[positive], cells[positive]] = logs[positive]
        opened = positive & ~self.suppressed[rows, cells] & (logs >= self.floor[rows])
        if opened.any():
            self.set_value(rows[opened], cells[opened], logs[opened])

    def set_value(self, rows: np.ndarray, cells: np.ndarray, values: np.ndarray) -> None:
        self.value[rows, cells] = values
        blocks = cells // _W
        self.block_max[rows, blocks] = self.value.reshape(len(self.value), self.blocks, _W)[rows, blocks].max(-1)

    def close(self, rows: np.ndarray, cells: np.ndarray) -> None:
        self.set_value(rows, cells, np.full(len(rows), -np.inf, dtype=np.float32))

    def best(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Best open cell of each row in ``rows`` (-1 where none) and its log reading."""
        block = np.argmax(self.block_max[rows], axis=1)
        start = (block * _W)[:, None] + np.arange(_W)
        inner = np.argmax(self.value[rows[:, None], start], axis=1)
        value = self.block_max[rows, block]
        cell = np.where(np.isfinite(value), block * _W + inner, -1)
        return cell, value

    def suppress(self, rows: np.ndarray, apex_cells: np.ndarray, slope: float = 0.5) -> None:
        """Write off the plume cone downwind of a presumed (found) source in each row."""
        cone = self.frame.cone(self.frame.coords[apex_cells], slope)
        self.suppressed[rows] |= cone
        value = self.value[rows]
        value[:, : self.frame.n_cells][cone] = -np.inf
        self.value[rows] = value
        self.block_max[rows] = value.reshape(len(rows), self.blocks, _W).max(-1)

    def forget(self, rows: np.ndarray, drop: float | None = None) -> None:
        """Close every open cell of these rows (readings taken so far mix in the found plume);
        with ``drop``, later readings below peak - drop (in log) stay closed: the found plume's
        tails, far weaker than any plume's core."""
        self.value[rows] = -np.inf
        self.block_max[rows] = -np.inf
        if drop is not None:
            self.floor[rows] = self.peak[rows] - drop

    def explore_targets(self, paths: np.ndarray) -> np.ndarray:
        """Next unvisited cell along each agent's exploration path (paths (N, C)); (E, N)."""
        E, N = self.explore_ptr.shape
        C = paths.shape[1]
        ptr = self.explore_ptr
        agents = np.arange(N)
        current = paths[agents[None, :], ptr % C]
        stale = np.flatnonzero((self.visited[np.arange(E)[:, None], current] & (ptr < 2 * C)).any(1))
        width = 8  # a short look first: usually the next cell or two will do
        for _ in range(C // SCAN + 3):
            if len(stale) == 0:
                break
            window = (ptr[stale][..., None] + np.arange(width)) % C  # (R, N, width)
            cells = paths[agents[None, :, None], window]
            seen = self.visited[stale[:, None, None], cells]
            first = np.argmin(seen, axis=-1)
            all_seen = seen.all(-1)
            ptr[stale] = np.minimum(np.where(all_seen, ptr[stale] + width, ptr[stale] + first), 2 * C)
            stale = stale[(all_seen & (ptr[stale] < 2 * C)).any(1)]
            width = SCAN
        return paths[agents[None, :], ptr % C]


COARSE_SPACING = 4
"""Spacing of the crosswind rows an exploration flies first: every 4th plane along the wind and
every 4th layer in height (docs/evaluation.md, "The searchers")."""


def explore_paths(frame: Frame, n_agents: int) -> np.ndarray:
    """Each agent's exploration path (N, C): first the coarse lattice of crosswind rows (a plume
    is a line along the wind, so a crosswind row meets every plume upwind of it at that height),
    then every other cell in boustrophedon order; each part split into N stretches, one per agent."""
    order = frame.sweep_order()
    coords = frame.coords[order]
    w = int(np.argmax(np.abs(frame.downwind[:2])))  # grid axis closest to the wind
    c = 1 - w
    along = coords[:, w] if frame.downwind[w] > 0 else frame.shape[w] - 1 - coords[:, w]
    k = COARSE_SPACING
    coarse = (along % k == k - 1) & (coords[:, 2] % k == k // 2)
    snake = np.where((along // k + coords[:, 2] // k) % 2 == 1, -1, 1)
    rows = np.lexsort((snake * coords[:, c], along, coords[:, 2]))  # by height, plane, then along the row
    first = order[rows[coarse[rows]]]
    return np.concatenate([stretches(first, n_agents), stretches(order[~coarse], n_agents)], axis=1)
