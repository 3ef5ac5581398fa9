"""A stopping rule for searchers that do not infer the count (the declare task,
docs/hidden-count.md): the classical searchers search as they always do, and the swarm declares
the search complete once it has stood on a set share of the grid's cells.

    policy = CoverageStop(Lawnmower(task, rng), task, coverage=0.25)

Coverage is the one thing every searcher has: a classical searcher holds no belief over where a
source could still hide, so the rule is the sweep's own measure of having looked. Cells count
when a drone stands on them (start cells included), from the observation's cells; under faults
only the current entries count (a stale message shows an old cell, not a new visit). The
Bayesian planner has its own rule (``bayes.count``); the oracle knows the count.
"""

from __future__ import annotations

import numpy as np

from plumetrace.envs.declare import DECLARE
from plumetrace.errors import check
from plumetrace.policies.base import TaskInfo, fault_view, split_observation

DEFAULT_COVERAGE = 0.25
"""Share of the grid's cells a classical swarm visits before it declares (what a sweep of the
paper's grid by two drones covers well within the evaluation cap)."""


class CoverageStop:
    """``inner`` searches; the swarm declares once it has visited ``coverage`` of the cells."""

    def __init__(self, inner, task: TaskInfo, coverage: float = DEFAULT_COVERAGE):
        check(0 < coverage <= 1, f"coverage {coverage!r} must be > 0 and <= 1")
        self.inner, self.task, self.coverage = inner, task, float(coverage)
        nx, ny, nz = task.grid_shape
        self.strides = np.array([ny * nz, nz, 1], dtype=np.int64)
        self.n_cells = nx * ny * nz
        self.rows_first_rng = getattr(inner, "rows_first_rng", False)

    @property
    def rng(self):
        """The inner searcher's generator (the runner keys it per episode when it asks to)."""
        return getattr(self.inner, "rng", None)

    @rng.setter
    def rng(self, value) -> None:
        self.inner.rng = value

    def initial_state(self, n_envs: int) -> dict:
        return {"inner": self.inner.initial_state(n_envs), "visited": np.zeros((n_envs, self.n_cells), dtype=bool)}

    def select_rows(self, state: dict, rows: np.ndarray) -> dict:
        return {"inner": self.inner.select_rows(state["inner"], rows), "visited": state["visited"][rows]}

    def act(self, observation, state: dict, episode_start, env_state=None):
        actions, inner = self.inner.act(observation, state["inner"], episode_start, env_state)
        visited = state["visited"]
        start = np.asarray(episode_start, dtype=bool)
        visited[start] = False
        _, cells = split_observation(observation, self.task.n_agents)
        flat = cells @ self.strides  # (E, N)
        current = np.ones(flat.shape, dtype=bool)
        if self.task.faults:
            current = fault_view(observation, self.task.n_agents)[1]
        rows = np.repeat(np.arange(len(flat)), flat.shape[1])
        visited[rows[current.ravel()], flat.ravel()[current.ravel()]] = True
        done = visited.mean(axis=1) >= self.coverage
        actions = np.where(done[:, None], DECLARE, np.asarray(actions, dtype=np.int64))
        return actions, {"inner": inner, "visited": visited}
