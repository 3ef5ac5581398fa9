"""UAV faults (the paper's future work): drone failure, radio dropouts, battery, collisions.

All off by default (``FaultConfig()``), so the paper's task is unchanged and the core takes its
fault-free path. Obstacles (no-fly cells) belong to the maps (``MapDataset.blocked``, scenario
files' ``[[obstacles]]``), not to this config. The rules, sentinels and profiles are described in
docs/faults.md; in short:

- failure: ``failures`` drones of N (drawn uniformly) each fail at a step drawn uniformly in
  ``failure_step_low..failure_step_high``; a drone failing at step s does not make its move of
  step s and never moves again; its reading is lost from then on (``FAILED_READING``);
- dropouts: per step and per drone, with ``dropout_probability`` its message (reading and cell)
  does not reach the swarm; the joint observation keeps the last value that arrived and its age;
- battery: each drone may make ``battery_moves`` moves (cell changes; 0 = unlimited); right
  after its last one it fails where it stands;
- collisions: drone pairs sharing a cell after a step are counted; ``collision_rule`` "forbid"
  undoes moves into a shared cell, "penalise" subtracts ``collision_penalty`` per pair and step.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, fields
from numbers import Real
from pathlib import Path

import numpy as np

from plumetrace.errors import PlumetraceError, check

FAILED_READING = -1.0
"""The reading entry of a failed drone in the joint observation (real readings are >= 0)."""
NEVER = 0
"""A failure step of 0 means the drone does not fail in that episode."""
COLLISION_RULES = ("count", "forbid", "penalise")
MAX_COUNT = 2**62
"""The largest count or step a fault setting may hold: steps are drawn and stored as int64."""


@dataclass(frozen=True)
class FaultConfig:
    """Fault options of the batched core; every one is off by default."""

    failures: int = 0
    """Drones that fail per episode (drawn uniformly among the N; at most N)."""
    failure_step_low: int = 1
    """Earliest step a failure is drawn at (a drone failing at step s makes moves 1..s-1)."""
    failure_step_high: int = 50
    """Latest step a failure is drawn at."""
    absent: int = 0
    """Team-size variation: per episode a uniform count 0..absent (at most N - 1) of drones miss
    the whole episode (they fail at step 1); the ``failures`` then strike the others, never the last."""
    dropout_probability: float = 0.0
    """Chance, per step and drone, that its message does not reach the swarm."""
    battery_moves: int = 0
    """Moves (cell changes) each drone can make before its battery is empty; 0 = unlimited."""
    collision_rule: str = "count"
    """"count" (only counted), "forbid" (moves into a shared cell are undone) or "penalise"."""
    collision_penalty: float = 1.0
    """Reward subtracted per colliding drone pair and step under collision_rule "penalise"."""

    def __post_init__(self) -> None:
        for name in ("failures", "failure_step_low", "failure_step_high", "absent", "battery_moves"):
            value = getattr(self, name)
            check(
                isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= value <= MAX_COUNT,
                f"faults {name}={value!r} must be an integer >= 0 and at most 2**62",
            )
        check(
            1 <= self.failure_step_low <= self.failure_step_high,
            f"faults failure_step_low={self.failure_step_low!r} and failure_step_high="
            f"{self.failure_step_high!r} must satisfy 1 <= low <= high",
        )
        for name in ("dropout_probability", "collision_penalty"):
            value = getattr(self, name)
            check(
                isinstance(value, Real) and not isinstance(value, bool) and bool(np.isfinite(value)) and value >= 0,
                f"faults {name}={value!r} must be a finite number >= 0",
            )
        check(self.dropout_probability < 1, f"faults dropout_probability={self.dropout_probability!r} must be < 1")
        check(
            self.collision_rule in COLLISION_RULES,
            f"faults collision_rule={self.collision_rule!r} is not one of {', '.join(COLLISION_RULES)}",
        )

    @property
    def enabled(self) -> bool:
        """Whether any fault is on (the observation then carries the alive and age entries)."""
        return (
            self.failures > 0
            or self.absent > 0
            or self.dropout_probability > 0
            or self.battery_moves > 0
            or self.collision_rule != "count"
        )

    def to_dict(self) -> dict:
        data = asdict(self)
        if self.absent == 0:  # came after the first fault suites: left out at 0 so they keep their fingerprints
            del data["absent"]
        return data

    @classmethod
    def from_dict(cls, data, where: str = "faults") -> FaultConfig:
        """A FaultConfig from a table of its fields; unknown keys are refused, naming them."""
        check(isinstance(data, dict), f"{where} must be a table of keys, not {type(data).__name__}")
        allowed = [f.name for f in fields(cls)]
        unknown = sorted(str(k) for k in data if k not in allowed)
        if unknown:
            raise PlumetraceError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")
        return cls(**data)


PROFILES: dict[str, FaultConfig] = {
    "none": FaultConfig(),
    "failures": FaultConfig(failures=1, failure_step_low=1, failure_step_high=50),
    "blackouts": FaultConfig(dropout_probability=0.25),
    "battery": FaultConfig(battery_moves=200),
    "harsh": FaultConfig(
        failures=1, failure_step_low=1, failure_step_high=50, dropout_probability=0.25, battery_moves=200
    ),
}
"""Named fault profiles of ``plumetrace suite make --faults`` (docs/faults.md says why these values)."""


def resolve_profile(profile) -> tuple[str, FaultConfig]:
    """(label, config) of a profile name, a TOML file path, or a FaultConfig."""
    if isinstance(profile, FaultConfig):
        return ("custom" if profile != FaultConfig() else "none"), profile
    check(isinstance(profile, (str, Path)), f"fault profile {profile!r} must be a name or a TOML file")
    text = str(profile)
    if text in PROFILES:
        return text, PROFILES[text]
    path = Path(text)
    check(
        path.suffix.lower() == ".toml" and path.is_file(),
        f"fault profile {text!r} is not one of {', '.join(PROFILES)} or an existing .toml file",
    )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PlumetraceError(f"fault profile {text!r} is not valid TOML: {str(exc).splitlines()[0]}") from None
    try:
        return path.stem, FaultConfig.from_dict(data, where=f"fault profile {text!r}")
    except TypeError as exc:  # pragma: no cover - from_dict names every key first
        raise PlumetraceError(f"fault profile {text!r}: {exc}") from None


def draw_failure_steps(config: FaultConfig, n_episodes: int, n_agents: int, rng: np.random.Generator) -> np.ndarray:
    """(E, N) int64 failure step of every drone (NEVER = 0 for those that do not fail): which
    drones fail (uniformly, without replacement), then their steps (uniform, inclusive). With
    ``absent``, the absent drones are drawn first (step 1) and the failures among the rest."""
    if config.absent > 0:
        return _draw_with_absent(config, n_episodes, n_agents, rng)
    steps = np.zeros((n_episodes, n_agents), dtype=np.int64)
    k = min(config.failures, n_agents)
    if k == 0 or n_episodes == 0:
        return steps
    who = np.argsort(rng.random((n_episodes, n_agents)), axis=1)[:, :k]
    when = rng.integers(config.failure_step_low, config.failure_step_high + 1, size=(n_episodes, k))
    np.put_along_axis(steps, who, when, axis=1)
    return steps


def _draw_with_absent(config: FaultConfig, n_episodes: int, n_agents: int, rng: np.random.Generator) -> np.ndarray:
    """draw_failure_steps with absent drones: a uniform order of the drones per episode; its first
    ``absent_count`` drones are absent, the next ones (at most all but the last) fail in low..high."""
    order = np.argsort(rng.random((n_episodes, n_agents)), axis=1)
    n_absent = rng.integers(0, min(config.absent, n_agents - 1) + 1, size=n_episodes)
    when = rng.integers(config.failure_step_low, config.failure_step_high + 1, size=(n_episodes, n_agents))
    rank = np.arange(n_agents)[None, :]
    n_failing = np.minimum(config.failures, n_agents - 1 - n_absent)[:, None]
    by_rank = np.where(rank < n_absent[:, None], 1, np.where(rank < n_absent[:, None] + n_failing, when, NEVER))
    steps = np.zeros((n_episodes, n_agents), dtype=np.int64)
    np.put_along_axis(steps, order, by_rank, axis=1)
    return steps


def collision_pairs(flat: np.ndarray, counted: np.ndarray | None = None) -> np.ndarray:
    """(E,) int64: pairs of drones on one cell (flat cells (E, N)); with ``counted`` (E, N)
    bool, a pair counts when at least one of its two drones is counted (a flying drone meeting
    a wreck collides; two wrecks do not)."""
    E, N = flat.shape
    pairs = np.zeros(E, dtype=np.int64)
    for i in range(N - 1):
        for j in range(i + 1, N):
            same = flat[:, i] == flat[:, j]
            if counted is not None:
                same &= counted[:, i] | counted[:, j]
            pairs += same
    return pairs


def undo_shared_moves(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Collision rule "forbid": a drone that moved into a cell another drone also occupies after
    the step goes back to its cell, repeated until no moved drone shares a cell (each round sends
    at least one back, so at most N rounds). Drones passing through each other are not stopped."""
    new = new.copy()
    N = new.shape[1]
    off_diagonal = ~np.eye(N, dtype=bool)
    for _ in range(N):
        shared = ((new[:, :, None] == new[:, None, :]) & off_diagonal).any(axis=2)
        back = shared & (new != old)
        if not back.any():
            break
        new[back] = old[back]
    return new
