"""Classical searchers, batched over episodes: random walk, lawnmower sweep, greedy climber,
cast-and-surge and spiral-surge.

Each works for any number of agents and sources and any wind heading it is told of (TaskInfo),
and uses only what the observation shows: every agent's reading and cell (shared over the mesh
radio). None reads the core's state. Under faults (docs/faults.md) they record only the entries
that are current (a failed drone's or a dropped message's entry is not a reading), steer a drone
out of contact by dead reckoning (``reckon``: it is taken to have flown the move it was given),
hand no probe to a failed drone, and the lawnmower splits its sweep again among the survivors; the
other searchers' exploration paths each cover the whole grid, so survivors reach a failed drone's
share. Readings are Gaussian-plume concentrations with relative
noise: zero upwind of every source (the source cell itself reads 0) and positive, often tiny,
downwind of it, so the log-reading carries the gradient far into the plume's tails.
"""

from __future__ import annotations

import numpy as np

from plumetrace.envs.core import MOVES, N_ACTIONS
from plumetrace.policies.base import TaskInfo, fault_view, split_observation


def select_rows(memory, rows: np.ndarray):
    """A policy memory for a subset of its rows (arrays, dicts of them and _SwarmMemory); what
    the runner calls to drop finished episodes from a batch."""
    if memory is None:
        return None
    if isinstance(memory, np.ndarray):
        return memory[rows]
    if isinstance(memory, dict):
        return {k: select_rows(v, rows) for k, v in memory.items()}
    return memory.subset(rows)


class _Selectable:
    """Lets the runner drop finished rows (see evaluation.runner)."""

    def select_rows(self, memory, rows: np.ndarray):
        return select_rows(memory, rows)


class RandomWalk(_Selectable):
    """The paper's baseline: every agent takes a uniformly random action each step (a move off
    the grid leaves it in place, as the env rules say). ``valid_only`` draws among the moves
    that stay on the grid instead."""

    rows_first_rng = True
    """Every draw from self.rng has the episode rows first, so the evaluation runner may key them
    per episode (evaluation.noise.EpisodeRandom): results then do not depend on the batch layout."""

    def __init__(self, task: TaskInfo, rng: np.random.Generator, valid_only: bool = False):
        self.task = task
        self.rng = rng
        self.valid_only = bool(valid_only)
        self.shape = np.asarray(task.grid_shape, dtype=np.int64)

    def initial_state(self, n_envs: int) -> None:
        return None

    def act(self, observation, state, episode_start, env_state=None):
        E, N = observation.shape[0], self.task.n_agents
        if not self.valid_only:
            return self.rng.integers(N_ACTIONS, size=(E, N)).astype(np.int64), state
        _, pos = split_observation(observation, N)
        new = pos[:, :, None, :] + MOVES
        valid = ((new >= 0) & (new < self.shape)).all(-1)  # (E, N, 6)
        score = np.where(valid, self.rng.random((E, N, N_ACTIONS)), -1.0)
        return np.argmax(score, axis=-1).astype(np.int64), state


# --- shared geometry -------------------------------------------------------------------------

_CONE_TABLE_CELLS = 8192  # larger grids compute cones on the fly (the table is C * C bytes)
_SPIRAL_TABLE_CELLS = 4096  # larger grids keep per-episode spiral orders (the table is 2 C * C bytes)

class _Frame:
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
        up in a (C, C) table built once per slope on grids up to _CONE_TABLE_CELLS cells."""
        if self.n_cells > _CONE_TABLE_CELLS:
            return self._cone_rows(apex, slope)
        key = float(slope)
        if key not in self._cones:
            table = np.zeros((self.n_cells, self.n_cells), dtype=bool)
            for lo in range(0, self.n_cells, 256):
                table[lo:lo + 256] = self._cone_rows(self.coords[lo:lo + 256], key)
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


def reckon(pos: np.ndarray, reported: np.ndarray, guess: np.ndarray, last: np.ndarray,
           shape: np.ndarray) -> np.ndarray:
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


class Lawnmower(_Selectable):
    """Boustrophedon sweep of the whole grid, split into N equal consecutive stretches, one per
    agent; an agent first flies to the start of its stretch, then follows it (and starts over
    when done). Ignores the readings: the coverage baseline."""

    def __init__(self, task: TaskInfo, rng: np.random.Generator):
        self.task = task
        self.frame = _Frame(task)
        order = self.frame.sweep_order()
        n = task.n_agents
        self.path = np.stack([np.roll(order, -((a * len(order)) // n)) for a in range(n)])  # (N, C)
        if task.faults:  # team_paths[k, r]: survivor r's stretch of a sweep split among k drones
            self.team_paths = np.zeros((n + 1, n, len(order)), dtype=np.int64)
            for k in range(1, n + 1):
                self.team_paths[k, :k] = [np.roll(order, -((r * len(order)) // k)) for r in range(k)]

    def initial_state(self, n_envs: int):
        if self.task.faults:
            n = self.task.n_agents
            return {"pointer": np.zeros((n_envs, n), dtype=np.int64), "team": np.full(n_envs, n, dtype=np.int64),
                    "guess": np.zeros((n_envs, n, 3), dtype=np.int64), "last": np.zeros((n_envs, n), dtype=np.int64)}
        return np.zeros((n_envs, self.task.n_agents), dtype=np.int64)

    def act(self, observation, state, episode_start, env_state=None):
        if self.task.faults:
            return self._act_with_faults(observation, state, episode_start), state
        _, pos = split_observation(observation, self.task.n_agents)
        state[episode_start] = 0
        flat = self.frame.flat(pos)
        agents = np.arange(self.task.n_agents)
        target = self.path[agents, state % self.path.shape[1]]
        state += flat == target  # reached: next cell of the stretch
        target = self.path[agents, state % self.path.shape[1]]
        return toward(self.frame.coords[target] - pos), state

    def _act_with_faults(self, observation, state: dict, episode_start) -> np.ndarray:
        """The sweep split among the live drones; when one fails, the survivors start over on
        their new, longer stretches. A drone out of contact is steered by dead reckoning."""
        _, pos = split_observation(observation, self.task.n_agents)
        alive, current = fault_view(observation, self.task.n_agents)
        pos = reckon(pos, current | ~alive | episode_start[:, None], state["guess"], state["last"], self.frame.shape)
        pointer = state["pointer"]
        pointer[episode_start] = 0
        team = alive.sum(axis=1)
        pointer[team != state["team"]] = 0
        state["team"] = team
        rank = np.maximum(np.cumsum(alive, axis=1) - 1, 0)
        k = np.maximum(team, 1)[:, None]
        length = self.team_paths.shape[2]
        flat = self.frame.flat(pos)
        target = self.team_paths[k, rank, pointer % length]
        pointer += flat == target
        target = self.team_paths[k, rank, pointer % length]
        actions = toward(self.frame.coords[target] - pos)
        state["guess"], state["last"] = pos, actions
        return actions


# --- shared memory of what the swarm has seen ------------------------------------------------

_W = 64  # cells per block of the best-reading index
_SCAN = 128  # cells an exploration pointer looks ahead per pass


class _SwarmMemory:
    """What the agents have seen, shared over the radio (E rows): visited cells, the first
    reading of each, cells written off as lying in an already-found source's plume, and an
    index of the best open reading (block maxima, so finding it costs O(C / 64 + 64))."""

    def __init__(self, frame: _Frame, n_envs: int, n_agents: int):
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

    _ARRAYS = ("visited", "zero", "suppressed", "value", "block_max", "explore_ptr", "peak", "floor", "level",
               "guess", "last")

    def subset(self, rows: np.ndarray) -> "_SwarmMemory":
        new = object.__new__(_SwarmMemory)
        new.frame, new.blocks = self.frame, self.blocks
        for name in self._ARRAYS:
            setattr(new, name, getattr(self, name)[rows])
        return new

    def reset(self, rows: np.ndarray) -> None:
        for arr, fill in ((self.visited, False), (self.zero, False), (self.suppressed, False),
                          (self.value, -np.inf), (self.block_max, -np.inf), (self.explore_ptr, 0),
                          (self.peak, -np.inf), (self.floor, -np.inf), (self.level, -np.inf)):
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
        for _ in range(C // _SCAN + 3):
            if len(stale) == 0:
                break
            window = (ptr[stale][..., None] + np.arange(width)) % C  # (R, N, width)
            cells = paths[agents[None, :, None], window]
            seen = self.visited[stale[:, None, None], cells]
            first = np.argmin(seen, axis=-1)
            all_seen = seen.all(-1)
            ptr[stale] = np.minimum(np.where(all_seen, ptr[stale] + width, ptr[stale] + first), 2 * C)
            stale = stale[(all_seen & (ptr[stale] < 2 * C)).any(1)]
            width = _SCAN
        return paths[agents[None, :], ptr % C]


COARSE_SPACING = 4
"""Spacing of the crosswind rows an exploration flies first: every 4th plane along the wind and
every 4th layer in height (chosen on train-split suites; 3 and 5 did worse)."""


def _explore_paths(frame: _Frame, n_agents: int) -> np.ndarray:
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
    split = lambda o: np.stack([np.roll(o, -((a * len(o)) // n_agents)) for a in range(n_agents)])  # noqa: E731
    return np.concatenate([split(first), split(order[~coarse])], axis=1)


class GreedyClimber(_Selectable):
    """Shared best-first climb of the log-reading, with exploration while nothing is sensed.

    The swarm keeps every reading (shared). Each step it takes the highest-reading cell that
    still has unprobed neighbours and sends the agents, nearest first, to probe them, upwind
    first (the source cell reads 0 and the plume peaks just downwind of it, so the source is
    the upwind neighbour of the maximum; with a diagonal wind, the cell diagonally upwind). A
    cell whose probes are all done is closed; a closed local maximum with a zero reading just
    upwind was the peak below a source an agent has stood on, so that source's plume cone is
    written off and the readings taken so far are forgotten (they mix in the found plume). With
    nothing open the agents explore (see _explore_paths), which also guarantees progress: every
    step visits, or heads to, an unvisited cell.

    Options: ``forget_on_find`` (default True), ``cone_slope`` (half-width of the written-off
    cone per metre downwind, default 0.5), ``drop`` (after a find, keep readings more than
    ``drop`` below the peak in log closed; default None: 6, 12 and 20 all did worse)."""

    def __init__(self, task: TaskInfo, rng: np.random.Generator, forget_on_find: bool = True,
                 cone_slope: float = 0.5, drop: float | None = None):
        self.task = task
        self.frame = _Frame(task)
        self.paths = _explore_paths(self.frame, task.n_agents)
        self.forget_on_find = forget_on_find
        self.cone_slope = cone_slope
        self.drop = drop

    def initial_state(self, n_envs: int) -> _SwarmMemory:
        return _SwarmMemory(self.frame, n_envs, self.task.n_agents)

    def act(self, observation, memory: _SwarmMemory, episode_start, env_state=None):
        readings, pos = split_observation(observation, self.task.n_agents)
        alive = current = None
        if self.task.faults:
            alive, current = fault_view(observation, self.task.n_agents)
            pos = reckon(pos, current | ~alive | episode_start[:, None], memory.guess, memory.last, self.frame.shape)
        memory.reset(np.flatnonzero(episode_start))
        memory.observe(self.frame.flat(pos), readings, current)
        probes = self._probes(memory)  # (E, K) cells to probe, -1 padded
        targets = memory.explore_targets(self.paths)
        targets = _assign(pos, probes, targets, self.frame, alive)
        actions = toward(self.frame.coords[targets] - pos)
        if self.task.faults:
            memory.guess, memory.last = pos, actions
        return actions, memory

    def _probes(self, memory: _SwarmMemory, rounds: int = 4) -> np.ndarray:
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

    def _confirm_sources(self, memory: _SwarmMemory, rows: np.ndarray, cells: np.ndarray) -> None:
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
                memory.forget(rows[ok], self.drop)


def _assign(pos: np.ndarray, probes: np.ndarray, explore: np.ndarray, frame: _Frame,
            alive: np.ndarray | None = None) -> np.ndarray:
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


# --- surge searchers: acquire, surge upwind, re-acquire when lost ---------------------------

EXPLORE, SURGE, REACQUIRE = 0, 1, 2


class _SurgeSearcher(_Selectable):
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
        self.frame = _Frame(task)
        self.pattern = self._pattern()  # (P, 3) offsets from the anchor
        if self.frame.diagonal:  # the source sits diagonal to the peak: look there first
            self.pattern = np.concatenate([self.frame.source_offset[None], self.pattern])

    def _pattern(self) -> np.ndarray:
        raise NotImplementedError

    def _explore(self, memory: _SwarmMemory, state: dict, pos: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def initial_state(self, n_envs: int) -> dict:
        N = self.task.n_agents
        return {"memory": _SwarmMemory(self.frame, n_envs, N),
                "mode": np.zeros((n_envs, N), dtype=np.int64), "ref": np.zeros((n_envs, N)),
                "anchor": np.zeros((n_envs, N, 3), dtype=np.int64), "index": np.zeros((n_envs, N), dtype=np.int64),
                "acc": np.zeros((n_envs, N, 2)), "busy": np.zeros((n_envs, N), dtype=np.int64),
                "last": np.zeros((n_envs, N, 3), dtype=np.int64), "prev": np.full((n_envs, N, 3), -1, dtype=np.int64),
                "guess": np.zeros((n_envs, N, 3), dtype=np.int64), "command": np.zeros((n_envs, N), dtype=np.int64)}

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
            pos = reckon(pos, current | ~alive | episode_start[:, None], state["guess"], state["command"],
                         self.frame.shape)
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


class CastAndSurge(_SurgeSearcher):
    """Moth-inspired (Li et al. 2006): surge upwind while in the plume; when it is lost, cast
    crosswind (and vertically, the plume is 3-D) with growing amplitude around the last cell
    in the plume. Acquisition: a sweep of unvisited cells, as the lawnmower."""

    amplitudes = 4
    drop = 10.0

    def __init__(self, task: TaskInfo, rng: np.random.Generator):
        super().__init__(task, rng)
        self.paths = _explore_paths(self.frame, task.n_agents)

    def _pattern(self) -> np.ndarray:
        lateral = np.rint(self.frame.crosswind).astype(np.int64)
        vertical = np.array([0, 0, 1])
        offsets = []
        for a in range(1, self.amplitudes + 1):
            offsets += [a * lateral, -a * lateral, a * vertical, -a * vertical]
        return np.array(offsets, dtype=np.int64)

    def _explore(self, memory, state, pos) -> np.ndarray:
        return self.frame.coords[memory.explore_targets(self.paths)]


class SpiralSurge(_SurgeSearcher):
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
        self._table = C <= _SPIRAL_TABLE_CELLS  # else each episode keeps its own orders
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
            order = state.setdefault("order", np.zeros(state["mode"].shape + (self.frame.n_cells,),
                                                       dtype=self._spirals.dtype))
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
        for _ in range(C // _SCAN + 3):
            if len(stale) == 0:
                break
            window = np.minimum(ptr[stale][..., None] + np.arange(width), C - 1)  # (R, N, width)
            cells = spirals[origin[stale][..., None], window]
            seen = memory.visited[stale[:, None, None], cells]
            first = np.argmin(seen, axis=-1)
            all_seen = seen.all(-1)
            ptr[stale] = np.minimum(np.where(all_seen, ptr[stale] + width, ptr[stale] + first), C - 1)
            stale = stale[(all_seen & (ptr[stale] < C - 1)).any(1)]
            width = _SCAN
        return self.frame.coords[spirals[origin, ptr]]
