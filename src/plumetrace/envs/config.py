"""The task's settings and the shapes they fix: the action set, EnvConfig (with its checks) and
CoreState, the arrays of a batch of episodes.

These are declarations, not dynamics: envs/core.py (PlumeCore) is the one implementation of the
task's rules and imports everything here; ``plumetrace.envs.core.EnvConfig``, ``CoreState``,
``MOVES``, ``N_ACTIONS`` and the other names still resolve there. Kept apart so that the core
module holds the step and reset code only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from plumetrace.envs.declare import DEFAULT_MISS_PENALTY, TASKS
from plumetrace.envs.faults import FaultConfig
from plumetrace.envs.sensors import SensorConfig
from plumetrace.errors import check
from plumetrace.physics.puffs import PuffConfig, PuffState

ACTION_NAMES = ("Forward", "Backward", "Left", "Right", "Up", "Down")
MOVES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64)
N_ACTIONS = len(MOVES)
REWARD_RULES = ("default", "paper_literal")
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
    faults: FaultConfig = field(default_factory=FaultConfig)
    """UAV faults (drone failure, dropouts, battery, collisions); all off by default."""
    puffs: PuffConfig | None = None
    """The moving plume (puffs on a meandering wind, envs/moving.py); None is the maps' steady plume."""
    task: str = "paper"
    """"paper" (the episode ends at the last find) or "declare" (the count is hidden and the swarm
    ends the search with a seventh action, DECLARE: envs/declare.py)."""
    miss_penalty: float = DEFAULT_MISS_PENALTY
    """Declare task: reward lost per source still unfound when the swarm declares."""

    def __post_init__(self) -> None:
        check(
            isinstance(self.n_agents, (int, np.integer)) and self.n_agents >= 1,
            f"n_agents {self.n_agents!r} must be an integer >= 1",
        )
        check(
            isinstance(self.max_steps, (int, np.integer)) and self.max_steps >= 1,
            f"max_steps {self.max_steps!r} must be an integer >= 1",
        )
        check(
            self.reward_rule in REWARD_RULES,
            f"reward rule {self.reward_rule!r} is not one of {', '.join(REWARD_RULES)}",
        )
        check(isinstance(self.sensor, SensorConfig), f"sensor {self.sensor!r} must be a SensorConfig")
        check(isinstance(self.faults, FaultConfig), f"faults {self.faults!r} must be a FaultConfig")
        check(
            self.puffs is None or isinstance(self.puffs, PuffConfig),
            f"puffs {self.puffs!r} must be a PuffConfig or None",
        )
        check(self.task in TASKS, f"task {self.task!r} is not one of {', '.join(TASKS)}")
        check(
            isinstance(self.miss_penalty, (int, float)) and np.isfinite(self.miss_penalty) and self.miss_penalty >= 0,
            f"miss_penalty {self.miss_penalty!r} must be a finite number >= 0",
        )
        check(
            not (self.task == "declare" and self.observe_found_count),
            "observe_found_count is not allowed with task 'declare' (its bound would tell the source count)",
        )

    @property
    def n_actions(self) -> int:
        """Actions per drone: the six moves, and DECLARE in the declare task."""
        return N_ACTIONS + (self.task == "declare")

    @property
    def obs_size(self) -> int:
        """Length of the joint observation vector (with faults on: N alive flags and N message
        ages after the per-agent entries, before the found count)."""
        extra = 2 * self.n_agents if self.faults.enabled else 0
        return self.n_agents * OBS_PER_AGENT + extra + int(self.observe_found_count)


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
    # with faults on (PlumeCore.faulty), else None:
    alive: np.ndarray | None = None  # (E, N) bool
    fail_steps: np.ndarray | None = None  # (E, N) int64 failure step, NEVER (0) = no failure
    moves: np.ndarray | None = None  # (E, N) int64 moves made (cell changes: the battery's use)
    collisions: np.ndarray | None = None  # (E,) int64 colliding pairs summed over steps
    heard: np.ndarray | None = None  # (E, N, 4) last (reading, x, y, z) of each drone that arrived
    age: np.ndarray | None = None  # (E, N) int64 steps since that message
    puffs: PuffState | None = None  # the moving plume's puffs and wind, with EnvConfig.puffs
    declared: np.ndarray | None = None  # (E,) bool: the swarm declared in the last step (declare task)

    @property
    def n_envs(self) -> int:
        return self.positions.shape[0]
