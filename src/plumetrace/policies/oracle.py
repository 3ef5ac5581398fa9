"""The oracle: knows the source cells and takes the fewest joint steps that visit them all.

Joint steps of a plan = the largest, over agents, of the moves an agent needs to visit its
sources in its order (Manhattan moves on the grid). The oracle minimises that over every
assignment of sources to agents and every visiting order, exactly:

- per agent and per subset S of sources, the shortest path from its start through S
  (Held-Karp over subsets, vectorised over episodes);
- then the best split of the sources among the agents, minimising the largest path
  (a min-max DP over subsets, O(N 3^M)).

Rule detail from the core: a source counts when an agent stands on it *after a move*. An agent
that starts on a source needs 1 step if a move off the grid is possible from there (it stays
put and the move counts), otherwise 2 (step away and back). No trajectory of any policy can find
all sources in fewer joint steps, so this is the lower bound every policy's steps are divided by.
The policy reads the core's state (``env_state``), which fair searchers never do. In the declare
task (docs/hidden-count.md) it knows the count: it declares in the step after its last find. Under faults it
takes the drones' true cells from there, and when a drone fails the survivors re-plan over the
sources not yet found (the same exact plan, from where they stand). On maps with no-fly cells the
moves between cells are shortest paths around them (breadth-first distances from each source,
``wall_distances``), in the plan, in the bound and in the oracle's own moves.
"""

from __future__ import annotations

import itertools

import numpy as np

from plumetrace.envs.core import MOVES, CoreState, PlumeCore
from plumetrace.envs.declare import DECLARE
from plumetrace.errors import check
from plumetrace.policies.base import Selectable, TaskInfo, split_observation
from plumetrace.scenarios.generate import MAX_SOURCES

MAX_EXACT_SOURCES = MAX_SOURCES  # the maps' own limit (scenarios/generate.py), so no readable map is refused here
_INF = np.iinfo(np.int64).max // 4


def start_costs(starts: np.ndarray, cells: np.ndarray, grid_shape) -> np.ndarray:
    """(E, N, M) moves agent n needs from its start to stand on source m after a move."""
    d = np.abs(starts[:, :, None, :] - cells[:, None, :, :]).sum(-1)
    shape = np.asarray(grid_shape)
    on_edge = ((starts == 0) | (starts == shape - 1)).any(-1)  # (E, N): a move off the grid exists
    return np.where(d == 0, np.where(on_edge, 1, 2)[:, :, None], d)


def _neighbours(grid_shape) -> np.ndarray:
    """(C, 6) flat cell of each move from each cell; C (a padding index) where it leaves the grid."""
    shape = np.asarray(grid_shape, dtype=np.int64)
    strides = np.array([shape[1] * shape[2], shape[2], 1])
    coords = np.stack(np.unravel_index(np.arange(int(shape.prod())), tuple(shape)), axis=-1)
    new = coords[:, None, :] + MOVES[None]
    inside = ((new >= 0) & (new < shape)).all(-1)
    return np.where(inside, new @ strides, int(shape.prod()))


def wall_distances(blocked: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(K, C) fewest moves from every cell to each target cell (flat, (K,)) through cells that are
    not ``blocked`` ((nx, ny, nz) bool); _INF where a wall cuts the cell off (or it is blocked)."""
    grid_shape = blocked.shape
    nb = _neighbours(grid_shape)
    C = nb.shape[0]
    free = ~blocked.reshape(-1)
    dist = np.full((len(targets), C), _INF, dtype=np.int64)
    frontier = np.zeros((len(targets), C + 1), dtype=bool)
    dist[np.arange(len(targets)), targets] = 0
    frontier[np.arange(len(targets)), targets] = True
    d = 0
    while frontier.any():
        d += 1
        new = frontier[:, nb].any(axis=-1) & free & (dist == _INF)
        dist[new] = d
        frontier[:, :C] = new
    return dist


def wall_costs(starts: np.ndarray, cells: np.ndarray, map_ids: np.ndarray, blocked: np.ndarray):
    """start_costs (E, N, M) and source-to-source moves (E, M, M) around no-fly cells: ``blocked``
    (n_maps, nx, ny, nz) of the maps ``map_ids`` (E,) index, ``cells`` (E, M, 3) their sources."""
    grid_shape = blocked.shape[1:]
    strides = np.array([grid_shape[1] * grid_shape[2], grid_shape[2], 1])
    nb = _neighbours(grid_shape)
    start_flat, cell_flat = starts @ strides, cells @ strides  # (E, N), (E, M)
    E, N = start_flat.shape
    M = cell_flat.shape[1]
    d0 = np.zeros((E, N, M), dtype=np.int64)
    dss = np.zeros((E, M, M), dtype=np.int64)
    for map_id in np.unique(map_ids):
        rows = np.flatnonzero(map_ids == map_id)
        fields = wall_distances(blocked[map_id], cell_flat[rows[0]])  # (M, C): the map's sources
        d0[rows] = fields[:, start_flat[rows]].transpose(1, 2, 0)
        dss[rows] = fields[:, cell_flat[rows]].transpose(1, 2, 0)
        # standing on a source: a move that stays put (off the grid or into a wall) makes it 1 move
        stays = (nb[start_flat[rows]] == nb.shape[0]) | np.append(blocked[map_id].reshape(-1), True)[
            nb[start_flat[rows]]
        ]
        d0[rows] = np.where(d0[rows] == 0, np.where(stays.any(-1), 1, 2)[:, :, None], d0[rows])
    return d0, dss


def _path_costs(d0: np.ndarray, dss: np.ndarray):
    """Held-Karp: cost (E, N, 2^M) of the shortest path from each start through each subset,
    and, for backtracking, best (E, N, 2^M, M) costs ending at each source."""
    E, N, M = d0.shape
    full = 1 << M
    best = np.full((E, N, full, M), _INF, dtype=np.int64)
    for m in range(M):
        best[:, :, 1 << m, m] = d0[:, :, m]
    for subset in range(1, full):
        members = [m for m in range(M) if subset >> m & 1]
        if len(members) < 2:
            continue
        for last in members:
            prev = subset ^ (1 << last)
            cand = best[:, :, prev, :] + dss[:, None, :, last]  # via each previous end p
            mask = np.array([(prev >> p) & 1 == 1 for p in range(M)])
            cand[:, :, ~mask] = _INF
            best[:, :, subset, last] = cand.min(axis=-1)
    cost = best.min(axis=-1)
    cost[:, :, 0] = 0
    return cost, best


def _split(cost: np.ndarray):
    """Min-max split of the sources among agents: value (E,) and, per agent, the chosen subsets."""
    E, N, full = cost.shape
    value = cost[:, 0, :].copy()  # agents 0..a cover subset S
    choices = []
    for a in range(1, N):
        new = np.full((E, full), _INF, dtype=np.int64)
        pick = np.zeros((E, full), dtype=np.int64)
        for subset in range(full):
            sub = subset
            while True:  # every submask T of subset goes to agent a
                cand = np.maximum(value[:, subset ^ sub], cost[:, a, sub])
                better = cand < new[:, subset]
                new[better, subset] = cand[better]
                pick[better, subset] = sub
                if sub == 0:
                    break
                sub = (sub - 1) & subset
        choices.append(pick)
        value = new
    full_set = full - 1
    subsets = np.zeros((E, N), dtype=np.int64)
    remaining = np.full(E, full_set, dtype=np.int64)
    for a in range(N - 1, 0, -1):
        subsets[:, a] = choices[a - 1][np.arange(E), remaining]
        remaining = remaining ^ subsets[:, a]
    subsets[:, 0] = remaining
    return value[:, full_set], subsets


def plan(starts: np.ndarray, cells: np.ndarray, grid_shape, costs=None) -> tuple[np.ndarray, np.ndarray]:
    """Optimal joint steps (E,) and each agent's visiting order (E, N, M), padded with -1;
    ``costs`` = (start costs, source-to-source moves) replaces the Manhattan ones (wall_costs)."""
    starts = np.asarray(starts, dtype=np.int64)
    cells = np.asarray(cells, dtype=np.int64)
    E, N, _ = starts.shape
    M = cells.shape[1]
    check(M <= MAX_EXACT_SOURCES, f"the oracle plans exactly for at most {MAX_EXACT_SOURCES} sources, not {M}")
    d0, dss = costs if costs is not None else _manhattan_costs(starts, cells, grid_shape)
    cost, best = _path_costs(d0, dss)
    value, subsets = _split(cost)
    orders = np.full((E, N, M), -1, dtype=np.int64)
    for e in range(E):
        for a in range(N):
            orders[e, a, : bin(int(subsets[e, a])).count("1")] = _backtrack(best[e, a], dss[e], int(subsets[e, a]))
    return value, orders


def _backtrack(best: np.ndarray, dss: np.ndarray, subset: int) -> list[int]:
    """The visiting order of ``subset`` achieving Held-Karp's optimum (best: (2^M, M))."""
    order: list[int] = []
    if subset == 0:
        return order
    last = int(np.argmin(best[subset]))
    while True:
        order.append(last)
        prev = subset ^ (1 << last)
        if prev == 0:
            break
        members = [p for p in range(best.shape[1]) if prev >> p & 1]
        target = best[subset, last]
        last = next(p for p in members if best[prev, p] + dss[p, last] == target)
        subset = prev
    return order[::-1]


def _manhattan_costs(starts: np.ndarray, cells: np.ndarray, grid_shape):
    return start_costs(starts, cells, grid_shape), np.abs(cells[:, :, None, :] - cells[:, None, :, :]).sum(-1)


def oracle_steps(starts: np.ndarray, cells: np.ndarray, grid_shape, blocked=None, map_ids=None) -> np.ndarray:
    """The lower bound alone: fewest joint steps to find every source, (E,); with ``blocked``
    (n_maps, nx, ny, nz) and the episodes' ``map_ids``, around the no-fly cells."""
    starts = np.asarray(starts, dtype=np.int64)
    cells = np.asarray(cells, dtype=np.int64)
    if blocked is None:
        d0, dss = _manhattan_costs(starts, cells, grid_shape)
    else:
        d0, dss = wall_costs(starts, cells, np.asarray(map_ids), blocked)
    check(
        cells.shape[1] <= MAX_EXACT_SOURCES,
        f"the oracle plans exactly for at most {MAX_EXACT_SOURCES} sources, not {cells.shape[1]}",
    )
    cost, _ = _path_costs(d0, dss)
    return _split(cost)[0]


def brute_force_steps(start: np.ndarray, cells: np.ndarray, grid_shape) -> int:
    """Reference for tests: enumerate every assignment and order for one episode."""
    N, M = len(start), len(cells)
    d0 = start_costs(np.asarray(start)[None], np.asarray(cells)[None], grid_shape)[0]
    best = _INF
    for assign in itertools.product(range(N), repeat=M):
        for perm in itertools.permutations(range(M)):
            longest = 0
            for a in range(N):
                seq = [m for m in perm if assign[m] == a]
                length, prev = 0, None
                for m in seq:
                    length += d0[a, m] if prev is None else int(np.abs(cells[prev] - cells[m]).sum())
                    prev = m
                longest = max(longest, length)
            best = min(best, longest)
    return int(best)


class OraclePolicy(Selectable):
    """Moves every agent along the optimal plan (x first, then y, then z towards each target;
    around no-fly cells, to the neighbour closest to the target by breadth-first distance)."""

    def __init__(
        self,
        task: TaskInfo,
        rng: np.random.Generator,
        core: PlumeCore | None = None,
        source_cells: np.ndarray | None = None,
    ):
        check(
            core is not None or source_cells is not None,
            "the oracle needs the env core (core=...) or the source cells of its maps (source_cells=...)",
        )
        self.task = task
        self.cells = np.asarray(core.source_cells if source_cells is None else source_cells, dtype=np.int64)
        self.grid = np.asarray(task.grid_shape, dtype=np.int64)
        blocked = None if core is None else core.blocked  # (n_maps, C) no-fly cells, or None
        self.blocked = None if blocked is None else blocked.reshape(len(blocked), *self.task.grid_shape)
        if self.blocked is not None:
            self._nb = _neighbours(self.task.grid_shape)
            self._stuck = np.concatenate(
                [self.blocked.reshape(len(blocked), -1), np.ones((len(blocked), 1), dtype=bool)], axis=1
            )  # + off the grid
            self._fields: dict[int, np.ndarray] = {}  # map -> (M, C + 1) moves to each source

    def _costs(self, pos, cells, map_index):
        """The plan's move counts: Manhattan, or around the no-fly cells."""
        return None if self.blocked is None else wall_costs(pos, cells, map_index, self.blocked)

    def _wall_moves(self, pos, current, map_index) -> tuple[np.ndarray, np.ndarray]:
        """Moves towards the targets around no-fly cells (E, N), and a move that stays put (-1: none)."""
        for m in np.unique(map_index):
            if int(m) not in self._fields:
                flat = self.cells[m] @ np.array([self.grid[1] * self.grid[2], self.grid[2], 1])
                field = wall_distances(self.blocked[m], flat)
                self._fields[int(m)] = np.concatenate([field, np.full((len(flat), 1), _INF)], axis=1)
        fields = np.stack([self._fields[int(m)] for m in map_index])  # (E, M, C + 1)
        which = (self.cells[map_index][:, None, :, :] == current[:, :, None, :]).all(-1).argmax(-1)  # (E, N)
        nb = self._nb[pos @ np.array([self.grid[1] * self.grid[2], self.grid[2], 1])]  # (E, N, 6)
        ahead = np.take_along_axis(fields, which[..., None], 1)  # (E, N, C + 1)
        moves = np.argmin(np.take_along_axis(ahead, nb, 2), axis=-1)
        stuck = self._stuck[map_index[:, None, None], nb]
        return moves, np.where(stuck.any(-1), np.argmax(stuck, -1), -1)

    def initial_state(self, n_envs: int) -> dict:
        N, M = self.task.n_agents, self.task.n_sources
        return {
            "targets": np.zeros((n_envs, N, M, 3), dtype=np.int64),
            "length": np.zeros((n_envs, N), dtype=np.int64),
            "pointer": np.zeros((n_envs, N), dtype=np.int64),
            "moved": np.zeros((n_envs, N), dtype=bool),
            "team": np.full(n_envs, N, dtype=np.int64),
        }

    def act(self, observation, state, episode_start, env_state: CoreState | None = None):
        check(env_state is not None, "the oracle needs env_state (the core's state) to act")
        if env_state.alive is None:
            _, pos = split_observation(observation, self.task.n_agents)
        else:  # the true cells: the observation may hold stale messages
            pos = env_state.positions
        rows = np.flatnonzero(episode_start)
        if len(rows):
            self._plan_rows(state, rows, pos[rows], env_state.map_index[rows])
            state["team"][rows] = self.task.n_agents
        if env_state.alive is not None:
            team = env_state.alive.sum(axis=1)
            for row in np.flatnonzero(team < state["team"]):
                self._replan_survivors(state, int(row), pos[row], env_state)
            state["team"] = team
        E, N = pos.shape[:2]
        targets, length, pointer, moved = state["targets"], state["length"], state["pointer"], state["moved"]
        last = targets.shape[2] - 1
        for _ in range(targets.shape[2]):  # advance past targets reached by the last move
            current = np.take_along_axis(targets, np.minimum(pointer, last)[..., None, None], 2)[:, :, 0]
            reached = moved & (pointer < length) & (current == pos).all(-1)
            if not reached.any():
                break
            pointer += reached
        current = np.take_along_axis(targets, np.minimum(pointer, last)[..., None, None], 2)[:, :, 0]
        done = pointer >= length
        diff = current - pos
        if self.blocked is None:
            actions = _toward(diff)
            blocked = _blocked_move(pos, self.grid)  # -1 where every move stays on the grid
        else:
            actions, blocked = self._wall_moves(pos, current, env_state.map_index)
        at_target = (diff == 0).all(-1)  # only before the first move: start on a source
        stay = np.where(blocked >= 0, blocked, np.where(pos[..., 0] > 0, 1, 0))
        actions = np.where(at_target | done, stay, actions)
        if getattr(self.task, "declare", False):  # every source found (padding slots start found)
            actions[env_state.found.all(axis=1)] = DECLARE
        state["moved"] = np.ones_like(moved)
        return actions.astype(np.int64), state

    def _replan_survivors(self, state, row: int, pos: np.ndarray, env_state: CoreState) -> None:
        """After a failure: the live drones' optimal plan over the sources not yet found."""
        alive = np.flatnonzero(env_state.alive[row])
        cells = self.cells[env_state.map_index[row]][~env_state.found[row]]
        for key in ("length", "pointer"):
            state[key][row] = 0
        state["moved"][row] = False
        if len(alive) == 0 or len(cells) == 0:
            return
        _, orders = plan(
            pos[alive][None],
            cells[None],
            self.grid,
            self._costs(pos[alive][None], cells[None], env_state.map_index[row : row + 1]),
        )
        for i, agent in enumerate(alive):
            order = orders[0, i][orders[0, i] >= 0]
            state["targets"][row, agent, : len(order)] = cells[order]
            state["length"][row, agent] = len(order)

    def _plan_rows(self, state, rows, pos, map_index) -> None:
        _, orders = plan(pos, self.cells[map_index], self.grid, self._costs(pos, self.cells[map_index], map_index))
        for key in ("targets", "length", "pointer", "moved"):
            state[key][rows] = 0
        valid = orders >= 0
        cells = self.cells[map_index]  # (R, M, 3)
        state["targets"][rows] = np.take_along_axis(cells[:, None, :, :], np.maximum(orders, 0)[..., None], 2)
        state["length"][rows] = valid.sum(-1)


def _toward(diff: np.ndarray) -> np.ndarray:
    """Action that reduces the first nonzero axis of diff (E, N, 3): x, then y, then z."""
    axis = np.argmax(diff != 0, axis=-1)
    sign = np.take_along_axis(diff, axis[..., None], -1)[..., 0]
    return 2 * axis + (sign < 0)


def _blocked_move(pos: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """A move that would leave the grid (so the agent stays put), or -1 if none."""
    new = pos[..., None, :] + MOVES  # (E, N, 6, 3)
    off = ((new < 0) | (new >= grid)).any(-1)
    return np.where(off.any(-1), np.argmax(off, -1), -1)
