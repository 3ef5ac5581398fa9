"""THE one place where env observations are scaled for the Q-networks, and the typed spec of them.

``FeatureSpec`` names every input option of the learner; a model file stores it, and the policy,
the Gymnasium wrappers and the evaluation of external policies all build their inputs from it.

The env's joint observation is raw: per agent (reading g/m^3, x, y, z cell), optionally followed
by the number of sources found. Readings span about 1e-300 .. 1e3 (the Gaussian plume's tails
underflow to exact zeros upwind of every source, and an exact zero is informative: "no source is
upwind of me in this row"). A network cannot use such raw numbers, so every agent's reading becomes

- ``zero``   1.0 if the reading is exactly 0, else 0.0;
- ``coarse`` log10(reading) / 300 + 1, i.e. 1e-300 -> 0, 1 -> 1 (0 for a zero reading): the
  whole dynamic range, on which log C is close to quadratic in the cross-wind offset;
- ``fine``   clip(log10(reading), -12, 4) / 8 + 0.5, i.e. 1e-12 -> -1, 1e4 -> 1 (-1 for zero):
  resolution near the plume's core where the sources are;

and every coordinate becomes cell / (cells - 1) in [0, 1] (0 on an axis of one cell). The found
count, when the task has it, becomes found / n_sources. Order per agent: zero, coarse, fine, x, y, z.

With ``delta`` (beyond the paper) every agent also gets the change of its coarse and fine values
since the previous step (x30 and x2, so one decade of concentration is about 0.1 and 0.25), 0 at
an episode's first step: the along-track gradient, which an LSTM could compute itself but learns
slowly.

With ``faults`` every drone's alive flag and message age follow (docs/faults.md): a failed
drone's reading is the sentinel -1, which the scaling above reads as "no reading" (zero flag
set), and the alive flag says why.

With ``visits`` (beyond the paper) every agent also gets, for each of its 6 moves, 1.0 if that
move leads to a cell the swarm has already stood on in this episode (or off the grid), else 0.0:
where the swarm has searched, which a drone's own log knows and an LSTM is slow to learn to
remember. The visited cells are kept by the policy (QMemory.visited). With ``visit_reach`` > 1
the visited share of the corridor 2..reach cells ahead follows, and with ``visit_global`` the
visited share of the whole half of the grid beyond the drone's plane in each move's direction
(1.0 where nothing lies beyond): where the unsearched space is, which a lone drone needs once its
neighbourhood is searched.

With ``evidence_top`` = k (beyond the paper) every agent also gets its offsets to the k cells
where a source is most likely given every reading the swarm has taken (the evidence map of
learning/evidence.py, which its caller keeps and summarises), and the swarm the likelihood gaps
between them and how spread the evidence is.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

import numpy as np

from plumetrace.envs.core import MOVES, OBS_PER_AGENT
from plumetrace.errors import PlumetraceError, check

FEATURES_PER_AGENT = 6
FINE_LOW, FINE_HIGH = -12.0, 4.0
DELTA_SCALE = (30.0, 2.0)
"""The delta features' factors for coarse and fine: one decade is about 0.1 and 0.25."""
_DRONE_COLUMN = re.compile(r"a\d+\.")
AGE_HORIZON = 16.0
"""Message ages are scaled by this many steps (and capped at 1): older news is simply old."""
_BOUNDS = {
    "zero": (0.0, 1.0),
    "coarse": (0.0, 2.0),
    "fine": (-1.0, 1.0),
    "delta_coarse": (-2 * DELTA_SCALE[0], 2 * DELTA_SCALE[0]),
    "delta_fine": (-2 * DELTA_SCALE[1], 2 * DELTA_SCALE[1]),
}
_OFFSET_COLUMN = re.compile(r"ev\d+_d[xyz]")
"""The evidence offsets' keys: in [-1, 1]."""
"""Range of a column by its key (name after the drone prefix); every other column is in [0, 1]."""


@dataclass(frozen=True)
class FeatureSpec:
    """What a learner sees: the options of its input columns (see the module docstring)."""

    found_count: bool = False
    """The number of sources found / M follows the drones' columns (the task tells the count)."""
    delta: bool = False
    """Each drone's change of coarse and fine reading since the previous step."""
    visits: bool = False
    """Per drone and move: whether the move leads to a cell the swarm has stood on (or off the grid)."""
    visit_reach: int = 1
    """With visits and > 1: also the visited share of the cells 2..visit_reach moves away per move."""
    visit_global: bool = False
    """With visits: also the visited share of the half-grid beyond the drone's plane per move."""
    faults: bool = False
    """Every drone's alive flag and message age (all alive and current on a task without faults)."""
    wind_frame: bool = False
    """Cells are seen, and moves taken, in the wind's frame (the wind along +x; envs/frame.py)."""
    evidence_top: int = 0
    """Per drone its offsets to this many most likely source cells of the swarm's evidence map (0 = off)."""

    def __post_init__(self) -> None:
        check(
            isinstance(self.visit_reach, int) and self.visit_reach >= 1,
            f"feature visit_reach={self.visit_reach!r} must be an integer >= 1",
        )
        check(self.visits or not self.visit_global, "feature visit_global=true needs visits=true")
        check(
            isinstance(self.evidence_top, int) and self.evidence_top >= 0,
            f"feature evidence_top={self.evidence_top!r} must be an integer >= 0",
        )

    def to_dict(self) -> dict:
        """Plain values for a model file."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> FeatureSpec:
        """The spec a model file stores; an unknown key is refused in one line."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise PlumetraceError(f"unknown feature option {unknown[0]!r} (allowed: {', '.join(sorted(known))})")
        return cls(**data)

    @property
    def visit_groups(self) -> tuple[str, ...]:
        """The visit columns' groups per drone, 6 moves each (none without visits)."""
        if not self.visits:
            return ()
        return ("near",) + (("far",) if self.visit_reach > 1 else ()) + (("half",) if self.visit_global else ())

    def names(self, n_agents: int) -> list[str]:
        """The name of every column of ``scale``'s output for an N-drone task, in order (what lets
        a model trained with fewer options start a run with more: train.init_from matches columns
        by name)."""
        agents = range(n_agents)
        names = [f"a{i}.{k}" for i in agents for k in ("zero", "coarse", "fine", "x", "y", "z")]
        if self.delta:
            names += [f"a{i}.delta_{k}" for i in agents for k in ("coarse", "fine")]
        names += [f"a{i}.visit_{g}{m}" for i in agents for g in self.visit_groups for m in range(len(MOVES))]
        if self.faults:
            names += [f"a{i}.alive" for i in agents] + [f"a{i}.age" for i in agents]
        if self.evidence_top:
            k = self.evidence_top
            names += [f"a{i}.ev{j}_d{axis}" for i in agents for j in range(k) for axis in "xyz"]
            names += [f"ev{j}_gap" for j in range(1, k)] + ["ev_share"]
        return names + (["found"] if self.found_count else [])

    def size(self, n_agents: int) -> int:
        """Length of the scaled joint observation of an N-drone task."""
        return len(self.names(n_agents))

    def bounds(self, n_agents: int) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) float32 of every column (a Gymnasium Box's bounds)."""
        keys = [_DRONE_COLUMN.sub("", name, count=1) for name in self.names(n_agents)]
        ranges = [(-1.0, 1.0) if _OFFSET_COLUMN.fullmatch(key) else _BOUNDS.get(key, (0.0, 1.0)) for key in keys]
        low, high = np.array(ranges, dtype=np.float32).reshape(-1, 2).T
        return low.copy(), high.copy()

    def scale(
        self,
        obs: np.ndarray,
        n_agents: int,
        grid_shape,
        n_sources: int,
        found: np.ndarray | None = None,
        previous: np.ndarray | None = None,
        first: np.ndarray | None = None,
        visits: np.ndarray | None = None,
        evidence: np.ndarray | None = None,
    ) -> np.ndarray:
        """Raw joint observations (E, obs_size) -> the spec's features (E, size) float32.

        ``found`` (E,) sources found, given exactly with ``found_count``; ``previous`` (E,
        obs_size) the raw observations of the step before, exactly with ``delta`` (rows where
        ``first`` (E,) is True get zero deltas); ``visits`` (neighbour_visits of the swarm's
        visited cells), exactly with ``visits``; ``evidence`` (the evidence map's summary,
        learning/evidence.py), exactly with ``evidence_top``. Cells are taken as given: a
        wind-frame model's caller turns them first."""
        wanted = (self.found_count, self.delta, self.visits, bool(self.evidence_top))
        names = ("found", "previous", "visits", "evidence")
        for name, value, want in zip(names, (found, previous, visits, evidence), wanted):
            if (value is not None) != want:
                raise PlumetraceError(f"features {self}: {name} must be given exactly when the spec has it")
        return scale_observation(
            obs, n_agents, grid_shape, n_sources, found, previous, first, visits, self.faults, evidence
        )

    def scale_raw(
        self,
        raw: np.ndarray,
        n_agents: int,
        grid_shape,
        n_sources: int,
        previous: np.ndarray | None = None,
        first: np.ndarray | None = None,
    ) -> np.ndarray:
        """``scale`` with what the raw observations (E, obs_size) themselves tell: the found count
        is their last entry (with ``found_count``), and with ``delta`` a missing ``previous`` means
        every row's first step (``raw`` itself, zero deltas); ``first`` (E,) marks the rows that
        start an episode. For the specs of the Gymnasium wrappers and external policies (no visits)."""
        found = raw[:, -1] if self.found_count else None
        before = (raw if previous is None else previous) if self.delta else None
        return self.scale(raw, n_agents, grid_shape, n_sources, found=found, previous=before, first=first)


@dataclass(frozen=True)
class TeamLayout:
    """Where a permutation-invariant network finds each drone's block among the feature columns."""

    keys: tuple[str, ...]
    """The per-drone feature names, in block order (zero, coarse, ..., alive, age)."""
    blocks: np.ndarray
    """(N, len(keys)) int64: drone i's columns, in ``keys`` order."""
    swarm: tuple[str, ...]
    """The names of the swarm's own columns (the found count), after the blocks."""
    swarm_columns: np.ndarray
    """(len(swarm),) int64: their columns."""

    @property
    def alive(self) -> int:
        """The place of ``alive`` in a block, -1 without fault features (every drone counts)."""
        return self.keys.index("alive") if "alive" in self.keys else -1


def team_layout(names: list[str], n_agents: int) -> TeamLayout:
    """The TeamLayout of the columns ``names`` (FeatureSpec.names) of an N-drone task."""
    keys = tuple(name.split(".", 1)[1] for name in names if name.startswith("a0."))
    index = {name: i for i, name in enumerate(names)}
    missing = [f"a{i}.{k}" for i in range(n_agents) for k in keys if f"a{i}.{k}" not in index]
    if missing:
        raise PlumetraceError(f"feature columns lack {missing[0]!r}: every drone needs the same block")
    blocks = np.array([[index[f"a{i}.{k}"] for k in keys] for i in range(n_agents)], dtype=np.int64)
    swarm = tuple(name for name in names if not _DRONE_COLUMN.match(name))
    return TeamLayout(
        keys, blocks.reshape(n_agents, len(keys)), swarm, np.array([index[name] for name in swarm], dtype=np.int64)
    )


def fault_features(observation: np.ndarray, n_agents: int) -> np.ndarray:
    """(E, 2N) float32: every drone's alive flag, then its message age / AGE_HORIZON (capped at
    1), read after the per-agent entries of a faulty task's observation (docs/faults.md); a
    fault-free observation (4N or 4N + 1 entries) means every drone alive and current."""
    E, start = observation.shape[0], n_agents * OBS_PER_AGENT
    if observation.shape[1] < start + 2 * n_agents:
        return np.concatenate([np.ones((E, n_agents)), np.zeros((E, n_agents))], axis=1).astype(np.float32)
    alive = observation[:, start : start + n_agents] > 0.5
    age = np.minimum(observation[:, start + n_agents : start + 2 * n_agents] / AGE_HORIZON, 1.0)
    return np.concatenate([alive, age], axis=1).astype(np.float32)


def mark_visited(visited: np.ndarray, cells: np.ndarray, grid_shape, copy: bool = True) -> np.ndarray:
    """``visited`` (E, n_cells) bool with every agent's cell of ``cells`` (E, N, 3) set (a copy,
    or ``visited`` itself with ``copy=False``)."""
    out = visited.copy() if copy else visited
    flat = np.ravel_multi_index(tuple(np.moveaxis(cells, -1, 0)), tuple(grid_shape))  # (E, N)
    out[np.arange(len(out))[:, None], flat] = True
    return out


def neighbour_visits(
    visited: np.ndarray, cells: np.ndarray, grid_shape, move_order=None, reach: int = 1, half: bool = False
) -> np.ndarray:
    """(E, N * 6) float32: 1 where an agent's move (in ``move_order``, world action indices; default
    0..5) leads to a visited cell or off the grid, else 0 (see the module docstring). With
    ``reach`` > 1, per agent 6 more values follow: the share of visited (or off-grid) cells 2..reach
    cells away in each move's direction (how searched the corridor ahead is). With ``half``, 6 more:
    the visited share of the half-grid beyond the agent's plane in each move's direction."""
    order = np.arange(len(MOVES)) if move_order is None else np.asarray(move_order)
    groups = [_seen_at(visited, cells, grid_shape, order, 1)]
    if reach > 1:
        groups.append(
            np.mean([_seen_at(visited, cells, grid_shape, order, d) for d in range(2, reach + 1)], axis=0).astype(
                np.float32
            )
        )
    if half:
        groups.append(_half_seen(visited, cells, grid_shape, order))
    return np.concatenate(groups, axis=-1).reshape(len(visited), -1)


def _half_seen(visited, cells, grid_shape, order) -> np.ndarray:
    """(E, N, 6) float32: the visited share of the cells beyond each agent's plane in each move's
    direction (1.0 where the agent is on the grid's last plane that way)."""
    E, grid = len(visited), tuple(int(n) for n in grid_shape)
    cube = visited.reshape((E,) + grid)
    planes = [cube.sum(axis=tuple(a + 1 for a in range(3) if a != axis)) for axis in range(3)]  # (E, n_axis)
    out = np.empty(cells.shape[:2] + (len(order),), np.float32)
    for j, move in enumerate(MOVES[order]):
        axis = int(np.flatnonzero(move)[0])
        per_plane = planes[axis]
        if move[axis] < 0:  # count from the other end: beyond plane c is then planes 0..c-1
            per_plane = per_plane[:, ::-1]
        coord = cells[:, :, axis] if move[axis] > 0 else grid[axis] - 1 - cells[:, :, axis]
        after = np.cumsum(per_plane[:, ::-1], axis=1)[:, ::-1]  # after[:, c]: visited in planes c..end
        after = np.concatenate([after, np.zeros((E, 1), after.dtype)], axis=1)
        beyond = np.take_along_axis(after, coord + 1, axis=1)  # planes coord+1..end
        size = (grid[axis] - 1 - coord) * (np.prod(grid) // grid[axis])
        out[:, :, j] = np.where(size > 0, beyond / np.maximum(size, 1), 1.0)
    return out


def _seen_at(visited, cells, grid_shape, order, distance: int) -> np.ndarray:
    """(E, N, 6) float32: the cell ``distance`` moves away in each direction is visited or off-grid."""
    grid = np.asarray(grid_shape)
    new = cells[:, :, None, :] + distance * MOVES[order][None, None]  # (E, N, 6, 3)
    inside = ((new >= 0) & (new < grid)).all(axis=-1)
    flat = np.ravel_multi_index(tuple(np.moveaxis(np.clip(new, 0, grid - 1), -1, 0)), tuple(grid))
    seen = np.take_along_axis(visited, flat.reshape(len(visited), -1), axis=1).reshape(inside.shape)
    return (seen | ~inside).astype(np.float32)


def scale_observation(
    obs: np.ndarray,
    n_agents: int,
    grid_shape,
    n_sources: int,
    found: np.ndarray | None = None,
    previous: np.ndarray | None = None,
    first: np.ndarray | None = None,
    visits: np.ndarray | None = None,
    faults: bool = False,
    evidence: np.ndarray | None = None,
) -> np.ndarray:
    """Raw joint observations (E, obs_size) -> network features (E, F) float32.

    The kernel of FeatureSpec.scale. ``found`` (E,) is the number of sources found, appended when
    given. ``previous`` (E, obs_size) raw observations of the step before add the delta features;
    rows where ``first`` (E,) is True get zero deltas. ``visits`` (E, V) are appended as given,
    ``faults`` adds every drone's alive flag and message age, and ``evidence`` (E, K) follows as
    given.
    """
    out = _scale(obs, n_agents, grid_shape)
    if previous is not None:
        before = _scale(previous, n_agents, grid_shape)
        E = obs.shape[0]
        now3 = out.reshape(E, n_agents, FEATURES_PER_AGENT)
        delta = (now3[:, :, 1:3] - before.reshape(E, n_agents, FEATURES_PER_AGENT)[:, :, 1:3]) * np.array(DELTA_SCALE)
        if first is not None:
            delta[np.asarray(first, dtype=bool)] = 0.0
        out = np.concatenate([out, delta.reshape(E, -1)], axis=1)
    if visits is not None:
        out = np.concatenate([out, visits], axis=1)
    if faults:
        out = np.concatenate([out, fault_features(obs, n_agents)], axis=1)
    if evidence is not None:
        out = np.concatenate([out, evidence], axis=1)
    if found is not None:
        out = np.concatenate([out, (np.asarray(found, dtype=np.float64) / n_sources)[:, None]], axis=1)
    return out.astype(np.float32)


def _scale(obs: np.ndarray, n_agents: int, grid_shape) -> np.ndarray:
    E = obs.shape[0]
    per = obs[:, : n_agents * OBS_PER_AGENT].reshape(E, n_agents, OBS_PER_AGENT)
    reading = per[:, :, 0]
    zero = reading <= 0.0
    with np.errstate(divide="ignore"):
        log = np.log10(np.where(zero, 1.0, reading))
    coarse = np.where(zero, 0.0, np.clip(log / 300.0 + 1.0, 0.0, 2.0))
    fine = _fine(log, zero)
    span = np.maximum(np.asarray(grid_shape, dtype=np.float64) - 1.0, 1.0)
    pos = per[:, :, 1:] / span
    out = np.concatenate([zero[:, :, None], coarse[:, :, None], fine[:, :, None], pos], axis=-1)
    return out.reshape(E, n_agents * FEATURES_PER_AGENT)


def fine_readings(readings: np.ndarray) -> np.ndarray:
    """Raw readings (any shape) on the ``fine`` scale: 1e-12 -> -1 .. 1e4 -> 1, -1 for zero."""
    zero = readings <= 0.0
    with np.errstate(divide="ignore"):
        return _fine(np.log10(np.where(zero, 1.0, readings)), zero)


def _fine(log: np.ndarray, zero: np.ndarray) -> np.ndarray:
    return np.where(
        zero,
        -1.0,
        np.clip(log, FINE_LOW, FINE_HIGH) / (FINE_HIGH - FINE_LOW) * 2.0
        - (FINE_HIGH + FINE_LOW) / (FINE_HIGH - FINE_LOW),
    )


def action_masks(obs: np.ndarray, n_agents: int, grid_shape) -> np.ndarray:
    """(E, N, 6) bool: each agent's moves that stay on the grid, from the cells in the observation."""
    E = obs.shape[0]
    cells = np.rint(obs[:, : n_agents * OBS_PER_AGENT].reshape(E, n_agents, OBS_PER_AGENT)[:, :, 1:])
    new = cells[:, :, None, :] + MOVES[None, None]
    return ((new >= 0) & (new < np.asarray(grid_shape)[None, None, None])).all(axis=-1)
