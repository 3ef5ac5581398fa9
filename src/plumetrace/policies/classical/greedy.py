"""The greedy climber: a shared best-first climb of the log-reading."""

from __future__ import annotations

import numpy as np

from plumetrace.policies.base import TaskInfo, fault_view, split_observation
from plumetrace.policies.classical.common import Frame, Selectable, reckon, toward
from plumetrace.policies.classical.memory import SwarmMemory, explore_paths


class GreedyClimber(Selectable):
    """Shared best-first climb of the log-reading, with exploration while nothing is sensed.

    The swarm keeps every reading (shared). Each step it takes the highest-reading cell that
    still has unprobed neighbours and sends the agents, nearest first, to probe them, upwind
    first (the source cell reads 0 and the plume peaks just downwind of it, so the source is
    the upwind neighbour of the maximum; with a diagonal wind, the cell diagonally upwind). A
    cell whose probes are all done is closed; a closed local maximum with a zero reading just
    upwind was the peak below a source an agent has stood on, so that source's plume cone is
    written off and the readings taken so far are forgotten (they mix in the found plume). With
    nothing open the agents explore (see explore_paths), which also guarantees progress: every
    step visits, or heads to, an unvisited cell.

    Options: ``forget_on_find`` (default True), ``cone_slope`` (half-width of the written-off
    cone per metre downwind, default 0.5)."""

    def __init__(self, task: TaskInfo, rng: np.random.Generator, forget_on_find: bool = True, cone_slope: float = 0.5):
        self.task = task
        self.frame = Frame(task)
        self.paths = explore_paths(self.frame, task.n_agents)
        self.forget_on_find = forget_on_find
        self.cone_slope = cone_slope

    def initial_state(self, n_envs: int) -> SwarmMemory:
        return SwarmMemory(self.frame, n_envs, self.task.n_agents)

    def act(self, observation, memory: SwarmMemory, episode_start, env_state=None):
        readings, pos = split_observation(observation, self.task.n_agents)
        alive = current = None
        if self.task.faults:
            alive, current = fault_view(observation, self.task.n_agents)
            pos = reckon(pos, current | ~alive | episode_start[:, None], memory.guess, memory.last, self.frame.shape)
        memory.reset(np.flatnonzero(episode_start))
        memory.observe(self.frame.flat(pos), readings, current)
        probes = self._probes(memory)  # (E, K) cells to probe, -1 padded
        targets = memory.explore_targets(self.paths)
        targets = assign_targets(pos, probes, targets, self.frame, alive)
        actions = toward(self.frame.coords[targets] - pos)
        if self.task.faults:
            memory.guess, memory.last = pos, actions
        return actions, memory

    def _probes(self, memory: SwarmMemory, rounds: int = 4) -> np.ndarray:
        """Unprobed neighbours of the best open cell (closing exhausted cells on the way)."""
        E = memory.visited.shape[0]
        probes = np.full((E, self.frame.probe_cells.shape[1]), -1, dtype=np.int64)
        pending = np.arange(E)
        for _ in range(rounds):
            best, _ = memory.best(pending)
            has = best >= 0
            pending, best = pending[has], best[has]
            if len(pending) == 0:
                break
            nb = self.frame.probe_cells[best]  # (R, K)
            safe = np.maximum(nb, 0)
            open_nb = (nb >= 0) & ~memory.visited[pending[:, None], safe] & ~memory.suppressed[pending[:, None], safe]
            exhausted = ~open_nb.any(1)
            # order the open neighbours first, keeping the probing priority
            rank = np.argsort(~open_nb, axis=1, kind="stable")
            sorted_nb = np.take_along_axis(np.where(open_nb, nb, -1), rank, 1)
            probes[pending[~exhausted]] = sorted_nb[~exhausted]
            if not exhausted.any():
                break
            rows, cells = pending[exhausted], best[exhausted]
            memory.close(rows, cells)
            self._confirm_sources(memory, rows, cells)
            pending = rows
        return probes

    def _confirm_sources(self, memory: SwarmMemory, rows: np.ndarray, cells: np.ndarray) -> None:
        """A closed cell at or above all its neighbours with a zero reading just upwind: the
        source was that upwind cell (an agent stood on it); write its plume off."""
        nb = self.frame.probe_cells[cells]  # (R, K)
        nb_level = np.where(nb >= 0, memory.level[rows[:, None], np.maximum(nb, 0)], -np.inf)
        local_max = memory.level[rows, cells] >= nb_level.max(axis=1)
        cand = nb[:, : self.frame.n_upwind_probes]  # cells upwind of the peak
        zero = (cand >= 0) & memory.zero[rows[:, None], np.maximum(cand, 0)]
        up = np.take_along_axis(cand, np.argmax(zero, axis=1)[:, None], 1)[:, 0]
        ok = local_max & zero.any(axis=1)
        if ok.any():
            memory.suppress(rows[ok], up[ok], self.cone_slope)
            if self.forget_on_find:
                memory.forget(rows[ok])


def assign_targets(
    pos: np.ndarray, probes: np.ndarray, explore: np.ndarray, frame: Frame, alive: np.ndarray | None = None
) -> np.ndarray:
    """Targets (E, N): probe k goes to the nearest agent still free (and alive); the rest explore."""
    E, N = explore.shape
    targets = explore.copy()
    free = np.ones((E, N), dtype=bool) if alive is None else alive.copy()
    rows = np.arange(E)
    for k in range(min(N, probes.shape[1])):
        cell = probes[:, k]
        has = cell >= 0
        if not has.any():
            break
        dist = np.abs(pos - frame.coords[np.maximum(cell, 0)][:, None, :]).sum(-1)
        dist = np.where(free, dist, np.iinfo(np.int64).max)
        agent = np.argmin(dist, axis=1)
        has &= free[rows, agent]  # every drone of the row busy or failed
        targets[rows[has], agent[has]] = cell[has]
        free[rows[has], agent[has]] = False
    return targets
