"""The surge searchers: acquire a plume, surge upwind in it, re-acquire it when lost
(cast-and-surge and spiral-surge)."""

from __future__ import annotations

import numpy as np

from plumetrace.policies.base import TaskInfo, fault_view, split_observation
from plumetrace.policies.classical.common import Frame, Selectable, reckon, toward
from plumetrace.policies.classical.memory import SCAN, SwarmMemory, explore_paths

SPIRAL_TABLE_CELLS = 4096
"""Grids up to this many cells share a (C, C) table of spiral orders; larger ones keep an order
per episode and drone."""

EXPLORE, SURGE, REACQUIRE = 0, 1, 2
"""A drone's mode in the surge searchers' state machine."""


class SurgeSearcher(Selectable):
    """Per-agent state machine shared by cast-and-surge and spiral-surge.

    - explore (acquire) until a reading > 0 outside written-off cones;
    - surge: step upwind (a Bresenham line along any heading) while the reading holds (>= 75%
      of the last one; the relative noise is 5-10%);
    - lost: run the re-acquisition pattern around the last good cell; a reading above that
      cell's resumes the surge. When the pattern ends without one, the last good cell was the
      peak just downwind of a source, i.e. the source was its upwind neighbour, which the surge
      stood on: write that source's plume cone off (shared) and explore again.
    An agent busy tracking for more than ``patience`` steps is sent exploring, so no agent is
    stuck for ever."""

    lost_ratio = 0.75
    patience = 300
    drop: float | None = None
    """After a source is written off, readings below (peak - drop) in log no longer start a
    surge: the found plume's tails reach far and would draw the agent back into it."""

    def __init__(self, task: TaskInfo, rng: np.random.Generator):
        self.task = task
        self.frame = Frame(task)
        self.pattern = self._pattern()  # (P, 3) offsets from the anchor
        if self.frame.diagonal:  # the source sits diagonal to the peak: look there first
            self.pattern = np.concatenate([self.frame.source_offset[None], self.pattern])

    def _pattern(self) -> np.ndarray:
        raise NotImplementedError

    def _explore(self, memory: SwarmMemory, state: dict, pos: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def initial_state(self, n_envs: int) -> dict:
        N = self.task.n_agents
        return {
            "memory": SwarmMemory(self.frame, n_envs, N),
            "mode": np.zeros((n_envs, N), dtype=np.int64),
            "ref": np.zeros((n_envs, N)),
            "anchor": np.zeros((n_envs, N, 3), dtype=np.int64),
            "index": np.zeros((n_envs, N), dtype=np.int64),
            "acc": np.zeros((n_envs, N, 2)),
            "busy": np.zeros((n_envs, N), dtype=np.int64),
            "last": np.zeros((n_envs, N, 3), dtype=np.int64),
            "prev": np.full((n_envs, N, 3), -1, dtype=np.int64),
            "guess": np.zeros((n_envs, N, 3), dtype=np.int64),
            "command": np.zeros((n_envs, N), dtype=np.int64),
        }

    def act(self, observation, state: dict, episode_start, env_state=None):
        readings, pos = split_observation(observation, self.task.n_agents)
        rows = np.flatnonzero(episode_start)
        if len(rows):
            state["memory"].reset(rows)
            for key in ("mode", "ref", "index", "acc", "busy"):
                state[key][rows] = 0
            state["prev"][rows] = -1
            self._on_reset(state, rows, pos[rows])
        memory = state["memory"]
        alive = current = None
        if self.task.faults:
            alive, current = fault_view(observation, self.task.n_agents)
            pos = reckon(
                pos, current | ~alive | episode_start[:, None], state["guess"], state["command"], self.frame.shape
            )
        flat = self.frame.flat(pos)
        memory.observe(flat, readings, current)
        self._update_modes(state, memory, pos, flat, readings, current)
        if alive is not None:
            state["mode"][~alive] = EXPLORE  # a failed drone tracks nothing (and writes no source off)
        actions = self._moves(state, memory, pos)
        if self.task.faults:
            state["guess"], state["command"] = pos, actions
        return actions, state

    def _on_reset(self, state, rows, pos) -> None:
        pass

    def _update_modes(self, state, memory, pos, flat, r, current=None) -> None:
        """Mode changes; with ``current`` (faults) only drones whose entry is current change."""
        heard = True if current is None else current
        mode, ref, index = state["mode"], state["ref"], state["index"]
        E = len(mode)
        suppressed = memory.suppressed[np.arange(E)[:, None], flat]
        contact = (r > 0) & ~suppressed
        state["busy"] = np.where(mode == EXPLORE, 0, state["busy"] + 1)
        # explore -> surge on contact (above the floor set once a source is written off)
        level = np.log(np.where(r > 0, r, 1.0))
        strong = level >= memory.floor[:, None]
        start = (mode == EXPLORE) & contact & strong & heard
        # surge: holds, or lost (-> re-acquire around the last good cell), or blocked upwind
        surging = mode == SURGE
        holds = surging & contact & (r >= self.lost_ratio * ref) & heard
        lost = surging & ~holds & heard
        blocked = surging & holds & (pos == state["prev"]).all(-1)  # the upwind move left the grid
        state["prev"] = pos.copy() if current is None else np.where(current[..., None], pos, state["prev"])
        # re-acquire: a better reading resumes the surge; the pattern's end writes a source off
        reacq = mode == REACQUIRE
        better = reacq & contact & (r > ref) & heard
        anchor = state["anchor"]
        target = np.clip(anchor + self.pattern[np.minimum(index, len(self.pattern) - 1)], 0, self.frame.shape - 1)
        reached = reacq & ~better & (target == pos).all(-1) & heard
        index += reached
        failed = reacq & ~better & (index >= len(self.pattern))
        tired = (mode != EXPLORE) & (state["busy"] > self.patience)

        new_surge = start | better | holds
        ref[new_surge] = r[new_surge]
        state["last"][new_surge] = pos[new_surge]
        mode[start | better] = SURGE
        go_reacq = lost | blocked
        anchor[go_reacq] = state["last"][go_reacq]
        index[go_reacq] = 0
        mode[go_reacq] = REACQUIRE
        if failed.any():
            e, a = np.nonzero(failed)
            cell = anchor[e, a] + self.frame.source_offset
            ok = ((cell >= 0) & (cell < self.frame.shape)).all(-1)
            src = self.frame.flat(np.clip(cell, 0, self.frame.shape - 1))
            memory.suppress(e[ok], src[ok])
            if self.drop is not None:
                memory.forget(np.unique(e[ok]), self.drop)
        mode[failed | tired] = EXPLORE

    def _moves(self, state, memory, pos) -> np.ndarray:
        mode = state["mode"]
        actions = toward(self._explore(memory, state, pos) - pos)
        # surge: accumulate the upwind heading, step along the axis with the larger share
        up = -self.frame.downwind[:2]
        acc = state["acc"]
        acc[mode != SURGE] = 0.0
        acc[mode == SURGE] += up
        axis = np.argmax(np.abs(acc), axis=-1)
        sign = np.take_along_axis(acc, axis[..., None], -1)[..., 0]
        surge_action = 2 * axis + (sign < 0)
        step = np.zeros(acc.shape)
        np.put_along_axis(step, axis[..., None], np.where(sign < 0, -1.0, 1.0)[..., None], -1)
        acc[mode == SURGE] -= step[mode == SURGE]
        actions = np.where(mode == SURGE, surge_action, actions)
        index = np.minimum(state["index"], len(self.pattern) - 1)
        target = np.clip(state["anchor"] + self.pattern[index], 0, self.frame.shape - 1)
        diff = target - pos
        reacq_action = np.where((diff == 0).all(-1), self.frame.upwind_move, toward(diff))
        actions = np.where(mode == REACQUIRE, reacq_action, actions)
        return actions.astype(np.int64)


class CastAndSurge(SurgeSearcher):
    """Moth-inspired (Li et al. 2006): surge upwind while in the plume; when it is lost, cast
    crosswind (and vertically, the plume is 3-D) with growing amplitude around the last cell
    in the plume. Acquisition: a sweep of unvisited cells, as the lawnmower."""

    amplitudes = 4
    drop = 10.0

    def __init__(self, task: TaskInfo, rng: np.random.Generator):
        super().__init__(task, rng)
        self.paths = explore_paths(self.frame, task.n_agents)

    def _pattern(self) -> np.ndarray:
        lateral = np.rint(self.frame.crosswind).astype(np.int64)
        vertical = np.array([0, 0, 1])
        offsets = []
        for a in range(1, self.amplitudes + 1):
            offsets += [a * lateral, -a * lateral, a * vertical, -a * vertical]
        return np.array(offsets, dtype=np.int64)

    def _explore(self, memory, state, pos) -> np.ndarray:
        return self.frame.coords[memory.explore_targets(self.paths)]


class SpiralSurge(SurgeSearcher):
    """Hayes et al. (2002): an outward spiral from the start acquires the plume (here a 3-D
    one: cells in growing shells around the start, ring by ring in the horizontal plane), surge
    upwind while in it, and a small outward spiral around the last good cell when it is lost."""

    rings = 3

    def _pattern(self) -> np.ndarray:
        offsets = []
        for r in range(1, self.rings + 1):
            ring = [(dx, dy) for dx in range(-r, r + 1) for dy in range(-r, r + 1) if max(abs(dx), abs(dy)) == r]
            ring.sort(key=lambda c: np.arctan2(c[1], c[0]))
            offsets += [(dx, dy, 0) for dx, dy in ring] + [(0, 0, r), (0, 0, -r)]
        return np.array(offsets, dtype=np.int64)

    def __init__(self, task: TaskInfo, rng: np.random.Generator):
        super().__init__(task, rng)
        shape = self.frame.shape
        span = [np.arange(-(n - 1), n) for n in shape]
        rel = np.stack(np.meshgrid(*span, indexing="ij"), -1)  # every offset between two cells
        shell = np.maximum(np.abs(rel[..., :2]).max(-1), 2 * np.abs(rel[..., 2]))
        angle = np.arctan2(rel[..., 1], rel[..., 0])
        # nearest shells first; within a shell by height, then round the horizontal ring
        self._key = shell * 16.0 + np.abs(rel[..., 2]) * 0.5 + (angle + np.pi) / (2 * np.pi) * 0.25
        C = self.frame.n_cells
        self._table = C <= SPIRAL_TABLE_CELLS  # else each episode keeps its own orders
        self._spirals = np.zeros((C, C) if self._table else (0, C), dtype=np.int16 if C < 2**15 else np.int32)
        self._ready = np.zeros(C, dtype=bool)

    def _order(self, start: int) -> np.ndarray:
        """Every cell, in spiral order around ``start``."""
        rel = self.frame.coords - self.frame.coords[start] + (self.frame.shape - 1)
        return np.argsort(self._key[rel[:, 0], rel[:, 1], rel[:, 2]], kind="stable")

    def _on_reset(self, state, rows, pos) -> None:
        flat = self.frame.flat(pos)
        if self._table:
            for start in np.unique(flat[~self._ready[flat]]):
                self._spirals[start] = self._order(start)
                self._ready[start] = True
            state.setdefault("origin", np.zeros(state["mode"].shape, dtype=np.int64))[rows] = flat
        else:
            order = state.setdefault(
                "order", np.zeros(state["mode"].shape + (self.frame.n_cells,), dtype=self._spirals.dtype)
            )
            for r, row in enumerate(rows):
                for a, start in enumerate(flat[r]):
                    order[row, a] = self._order(start)

    def _paths(self, state) -> tuple[np.ndarray, np.ndarray]:
        """(table of spiral orders, each agent's row in it)."""
        if self._table:
            return self._spirals, state["origin"]
        E, N, C = state["order"].shape
        return state["order"].reshape(E * N, C), np.arange(E * N).reshape(E, N)

    def _explore(self, memory, state, pos) -> np.ndarray:
        """Next unvisited cell of each agent's outward spiral around its start."""
        spirals, origin = self._paths(state)
        E, N = origin.shape
        C = self.frame.n_cells
        ptr = memory.explore_ptr
        rows = np.arange(E)[:, None]
        current = spirals[origin, np.minimum(ptr, C - 1)]
        stale = np.flatnonzero((memory.visited[rows, current] & (ptr < C - 1)).any(1))
        width = 8
        for _ in range(C // SCAN + 3):
            if len(stale) == 0:
                break
            window = np.minimum(ptr[stale][..., None] + np.arange(width), C - 1)  # (R, N, width)
            cells = spirals[origin[stale][..., None], window]
            seen = memory.visited[stale[:, None, None], cells]
            first = np.argmin(seen, axis=-1)
            all_seen = seen.all(-1)
            ptr[stale] = np.minimum(np.where(all_seen, ptr[stale] + width, ptr[stale] + first), C - 1)
            stale = stale[(all_seen & (ptr[stale] < C - 1)).any(1)]
            width = SCAN
        return self.frame.coords[spirals[origin, ptr]]
