"""THE dynamics of plume tracing, written once and batched over parallel episodes.

Every shell (Gymnasium, PettingZoo, vector) and every runner (evaluation, training) steps this
core; none has task logic of its own. Arrays have a leading axis of episodes E and, where it
applies, agents N. All randomness comes from the Generator passed in.

Actions (per agent): 0 Forward (+x), 1 Backward (-x), 2 Left (+y), 3 Right (-y), 4 Up (+z),
5 Down (-z); one cell, and a move off the grid leaves the agent where it is.

Rules (DESIGN.md): a source is found when an agent stands on its cell after a move (start cells
do not count); the found set is shared. One global reward per joint step: +10 for each source
found for the first time in that step, otherwise -1 ("default"). "paper_literal" also pays 0
while an agent stands on an already-found source; as a global reward that makes parking on a
found source better than searching, and learners find that out. An episode terminates when all
sources are found and is truncated at ``max_steps``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plumetrace.envs.sensors import SensorConfig
from plumetrace.errors import check
from plumetrace.scenarios.dataset import MapDataset

ACTION_NAMES = ("Forward", "Backward", "Left", "Right", "Up", "Down")
MOVES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64)
N_ACTIONS = len(MOVES)
REWARD_RULES = ("default", "paper_literal")
FIND_REWARD = 10.0
STEP_PENALTY = -1.0
OBS_PER_AGENT = 4  # reading, x, y, z


@dataclass(frozen=True)
class EnvConfig:
    """Settings of the plume-tracing task (the maps come separately, as a MapDataset)."""

    n_agents: int = 2
    """Drones N in the swarm."""
    max_steps: int = 5000
    """Step cap; the episode is truncated when it is reached (the paper's Max Epochs)."""
    reward_rule: str = "default"
    """"default" (+10 per new source, else -1) or "paper_literal" (also 0 on a found source)."""
    sensor: SensorConfig = field(default_factory=SensorConfig)
    """The sensor model."""
    observe_found_count: bool = False
    """Append the number of sources found so far to the observation (beyond the paper)."""

    def __post_init__(self) -> None:
        check(isinstance(self.n_agents, (int, np.integer)) and self.n_agents >= 1,
              f"n_agents {self.n_agents!r} must be an integer >= 1")
        check(isinstance(self.max_steps, (int, np.integer)) and self.max_steps >= 1,
              f"max_steps {self.max_steps!r} must be an integer >= 1")
        check(self.reward_rule in REWARD_RULES,
              f"reward rule {self.reward_rule!r} is not one of {', '.join(REWARD_RULES)}")
        check(isinstance(self.sensor, SensorConfig), f"sensor {self.sensor!r} must be a SensorConfig")

    @property
    def obs_size(self) -> int:
        """Length of the joint observation vector."""
        return self.n_agents * OBS_PER_AGENT + int(self.observe_found_count)


@dataclass
class CoreState:
    """Batched state of E episodes. Mutated in place by reset/step."""

    map_index: np.ndarray  # (E,) index into the core's maps
    positions: np.ndarray  # (E, N, 3) int64 cell coordinates
    found: np.ndarray  # (E, M) bool
    steps: np.ndarray  # (E,) int64 joint steps taken
    noise_k: np.ndarray  # (E,) per-episode relative noise level
    readings: np.ndarray  # (E, N) float64 latest sensor readings
    visited: np.ndarray | None = None  # (E, n_cells) bool, when tracked

    @property
    def n_envs(self) -> int:
        return self.positions.shape[0]


class PlumeCore:
    """Batched dynamics over a fixed set of maps."""

    def __init__(self, dataset: MapDataset, config: EnvConfig | None = None, map_ids=None,
                 track_visits: bool = False):
        self.config = config or EnvConfig()
        self.dataset = dataset
        self.map_ids = np.arange(dataset.n_maps) if map_ids is None else np.asarray(map_ids, dtype=np.int64)
        check(len(self.map_ids) >= 1, "the env needs at least one map")
        for m in self.map_ids:
            dataset.check_map_id(int(m))
        self.grid_shape = np.array(dataset.grid.shape, dtype=np.int64)
        nx, ny, nz = dataset.grid.shape
        self.strides = np.array([ny * nz, nz, 1], dtype=np.int64)
        self.fields = np.ascontiguousarray(dataset.fields[self.map_ids].reshape(len(self.map_ids), -1))
        self.field_max = self.fields.max(axis=1)
        self.source_cells = dataset.cells[self.map_ids]  # (n_maps, M, 3)
        self.source_flat = self.source_cells @ self.strides  # (n_maps, M)
        self.n_sources = dataset.n_sources
        self.track_visits = track_visits

    @property
    def n_agents(self) -> int:
        return self.config.n_agents

    def flat(self, positions: np.ndarray) -> np.ndarray:
        return positions @ self.strides

    def reset(self, n_envs: int, rng: np.random.Generator, map_index=None, starts=None,
              noise_k=None) -> CoreState:
        """A fresh batch; map_index, starts (E, N, 3) and noise_k (E,) are drawn when not given."""
        n_agents = self.config.n_agents
        state = CoreState(
            map_index=np.zeros(n_envs, dtype=np.int64),
            positions=np.zeros((n_envs, n_agents, 3), dtype=np.int64),
            found=np.zeros((n_envs, self.n_sources), dtype=bool),
            steps=np.zeros(n_envs, dtype=np.int64),
            noise_k=np.zeros(n_envs),
            readings=np.zeros((n_envs, n_agents)),
            visited=np.zeros((n_envs, self.fields.shape[1]), dtype=bool) if self.track_visits else None,
        )
        self.reset_where(state, np.ones(n_envs, dtype=bool), rng, map_index, starts, noise_k)
        return state

    def reset_where(self, state: CoreState, mask: np.ndarray, rng: np.random.Generator,
                    map_index=None, starts=None, noise_k=None) -> None:
        """Start new episodes in the rows where mask is True (for autoreset)."""
        rows = np.flatnonzero(mask)
        n = len(rows)
        if n == 0:
            return
        n_agents = self.config.n_agents
        if map_index is None:
            map_index = rng.integers(len(self.map_ids), size=n)
        if starts is None:
            flat = rng.integers(self.fields.shape[1], size=(n, n_agents))
            starts = np.stack(np.unravel_index(flat, tuple(self.grid_shape)), axis=-1)
        if noise_k is None:
            noise_k = self.config.sensor.draw_noise_level(n, rng)
        state.map_index[rows] = map_index
        state.positions[rows] = starts
        state.found[rows] = False
        state.steps[rows] = 0
        state.noise_k[rows] = noise_k
        if state.visited is not None:
            visited = np.zeros((n, state.visited.shape[1]), dtype=bool)
            state.visited[rows] = _mark(visited, self.flat(state.positions[rows]))
        state.readings[rows] = self._read(state.map_index[rows], state.positions[rows],
                                          state.noise_k[rows], rng)

    def _read(self, map_index, positions, noise_k, rng) -> np.ndarray:
        conc = self.fields[map_index[:, None], self.flat(positions)]
        return self.config.sensor.read(conc, noise_k, self.field_max[map_index], rng)

    def step(self, state: CoreState, actions: np.ndarray, rng: np.random.Generator):
        """Apply joint actions (E, N); returns reward (E,), terminated (E,), truncated (E,)."""
        new = state.positions + MOVES[actions]
        inside = ((new >= 0) & (new < self.grid_shape)).all(axis=-1, keepdims=True)
        np.copyto(state.positions, new, where=inside)
        flat = self.flat(state.positions)  # (E, N)
        sources = self.source_flat[state.map_index]  # (E, M)
        on_source = flat[:, :, None] == sources[:, None, :]  # (E, N, M)
        hit = on_source.any(axis=1)
        new_found = hit & ~state.found
        state.found |= hit
        n_new = new_found.sum(axis=1)
        reward = np.where(n_new > 0, FIND_REWARD * n_new, STEP_PENALTY)
        if self.config.reward_rule == "paper_literal":
            parked = (n_new == 0) & hit.any(axis=1)
            reward = np.where(parked, 0.0, reward)
        state.steps += 1
        terminated = state.found.all(axis=1)
        truncated = (state.steps >= self.config.max_steps) & ~terminated
        if state.visited is not None:
            state.visited = _mark(state.visited, flat)
        state.readings = self._read(state.map_index, state.positions, state.noise_k, rng)
        return reward, terminated, truncated

    def observation(self, state: CoreState) -> np.ndarray:
        """Joint observation (E, obs_size): per agent (reading, x, y, z), then optionally the
        number of sources found. Raw values; scaling belongs to wrappers or networks."""
        per_agent = np.concatenate([state.readings[:, :, None], state.positions.astype(np.float64)], axis=-1)
        obs = per_agent.reshape(state.n_envs, -1)
        if self.config.observe_found_count:
            obs = np.concatenate([obs, state.found.sum(axis=1, keepdims=True).astype(np.float64)], axis=1)
        return obs

    def action_mask(self, state: CoreState) -> np.ndarray:
        """(E, N, 6) bool: the moves that stay on the grid."""
        new = state.positions[:, :, None, :] + MOVES[None, None]
        return ((new >= 0) & (new < self.grid_shape)).all(axis=-1)


def _mark(visited: np.ndarray, flat: np.ndarray) -> np.ndarray:
    rows = np.repeat(np.arange(visited.shape[0]), flat.shape[1])
    visited[rows, flat.ravel()] = True
    return visited
