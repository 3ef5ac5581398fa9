"""One protocol for every searcher (classical, Bayesian, learned) over the batched env.

A policy acts for E episodes at once. It may keep memory (LSTM state, beliefs, sweep progress)
in the ``state`` it returns; the env never does. ``episode_start`` (E,) bool marks rows whose
episode has just begun, so the policy resets their memory. ``env_state`` is the core's state:
only privileged policies (the oracle) may read it; a fair searcher must not.

    policy = make_policy("greedy", task, rng)
    state = policy.initial_state(n_envs)
    actions, state = policy.act(observation, state, episode_start, env_state)

Every policy also gives ``select_rows(state, rows)``, its memory for a subset of the rows in
order (``select_rows`` below does it for the common memory types, and a policy deriving from
``Selectable`` gets it as its method): the evaluation runner drops finished episodes from a batch
with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from plumetrace.envs.core import OBS_PER_AGENT, CoreState, PlumeCore
from plumetrace.envs.sensors import SensorConfig
from plumetrace.physics.puffs import PuffConfig


@dataclass(frozen=True)
class TaskInfo:
    """What a searcher is told about the task (never the source cells)."""

    grid_shape: tuple[int, int, int]
    """Cells along x, y, z."""
    cell_size: float
    """Cell edge, metres."""
    n_agents: int
    """Drones in the swarm."""
    n_sources: int
    """Sources to find."""
    wind_direction: float
    """Heading the wind blows towards, degrees from +x."""
    scheme: str
    """Sigma scheme of the maps' physics."""
    max_steps: int
    """The episode step cap."""
    observe_found_count: bool
    """Whether the observation ends with the number of sources found."""
    sensor: SensorConfig = field(default_factory=SensorConfig)
    """The sensor model's form (noise range, floors, misses); a searcher may assume it."""
    faults: bool = False
    """Whether faults are on: the observation then carries alive flags and message ages
    (docs/faults.md; read them with ``fault_view``)."""
    declare: bool = False
    """Whether the count is hidden and the swarm must declare the end (the declare task,
    docs/hidden-count.md): ``n_sources`` is then only the most a map may have, and action 6
    (DECLARE) ends the episode."""
    puffs: PuffConfig | None = None
    """The moving plume's settings (meander, threshold...; docs/physics.md), None on the steady
    plume; never the puffs themselves."""

    @classmethod
    def from_core(cls, core: PlumeCore) -> TaskInfo:
        cfg = core.dataset.config
        return cls(
            grid_shape=tuple(int(n) for n in core.grid_shape),
            cell_size=cfg.grid.cell_size,
            n_agents=core.n_agents,
            n_sources=core.n_sources,
            wind_direction=cfg.wind_direction,
            scheme=cfg.scheme,
            max_steps=core.config.max_steps,
            observe_found_count=core.config.observe_found_count,
            sensor=core.config.sensor,
            faults=core.config.faults.enabled,
            declare=core.declare,
            puffs=core.config.puffs,
        )


def split_observation(observation: np.ndarray, n_agents: int) -> tuple[np.ndarray, np.ndarray]:
    """Joint observation (E, obs_size) -> readings (E, N) and integer cells (E, N, 3)."""
    per_agent = observation[:, : n_agents * OBS_PER_AGENT].reshape(observation.shape[0], n_agents, OBS_PER_AGENT)
    return per_agent[:, :, 0], np.rint(per_agent[:, :, 1:]).astype(np.int64)


def fault_view(observation: np.ndarray, n_agents: int) -> tuple[np.ndarray, np.ndarray]:
    """With faults on: which drones are alive (E, N) bool, and whose entry is current (alive
    and its message of this step arrived), from the entries after the per-agent ones."""
    start = n_agents * OBS_PER_AGENT
    alive = observation[:, start : start + n_agents] > 0.5
    current = alive & (observation[:, start + n_agents : start + 2 * n_agents] == 0)
    return alive, current


def select_rows(memory, rows: np.ndarray):
    """A policy memory for a subset of its rows, in order: None, an array, a dict of them, or an
    object with ``subset(rows)``. What a policy's ``select_rows`` returns when the runner drops
    finished episodes from a batch."""
    if memory is None:
        return None
    if isinstance(memory, np.ndarray):
        return memory[rows]
    if isinstance(memory, dict):
        return {k: select_rows(v, rows) for k, v in memory.items()}
    return memory.subset(rows)


class Selectable:
    """A policy's ``select_rows`` for memory that ``select_rows`` above handles."""

    def select_rows(self, memory, rows: np.ndarray):
        """The memory of the rows ``rows`` only, in order (the runner drops ended episodes)."""
        return select_rows(memory, rows)


@runtime_checkable
class Policy(Protocol):
    """A batched searcher."""

    def initial_state(self, n_envs: int) -> Any:
        """Memory for n_envs fresh episodes."""

    def act(
        self, observation: np.ndarray, state: Any, episode_start: np.ndarray, env_state: CoreState | None = None
    ) -> tuple[np.ndarray, Any]:
        """Joint actions (E, N) int64 for joint observations (E, obs_size), and the new memory."""

    def select_rows(self, state: Any, rows: np.ndarray) -> Any:
        """The memory of the rows ``rows`` only, in order."""
