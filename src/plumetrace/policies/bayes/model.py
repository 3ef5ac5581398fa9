"""What the planner knows of its task, fixed for a policy's life: the lattice of plume
hypotheses, the sensor model and the settings, shared by the evidence, confirmation and goal
modules."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plumetrace.envs.sensors import SensorConfig
from plumetrace.errors import check
from plumetrace.policies.base import TaskInfo
from plumetrace.policies.bayes.belief import PlumeLattice
from plumetrace.policies.bayes.config import BayesConfig
from plumetrace.policies.bayes.intermittent import HitModel, hit_model


@dataclass(frozen=True)
class Model:
    """The planner's fixed knowledge of the task."""

    config: BayesConfig
    """The planner's settings."""
    lattice: PlumeLattice
    """log g of every (class, cell) hypothesis."""
    sensor: SensorConfig
    """The sensor model the planner assumes."""
    n_src: int
    """Sources to find."""
    n_agents: int
    """Drones."""
    grid: np.ndarray
    """(3,) cells along x, y, z."""
    faults: bool
    """Whether the observation carries fault entries (alive flags, message ages)."""
    soft_zeros: bool
    """Whether a zero reading may come from a floor or a miss (not only from underflow)."""
    log_violation: float
    """Log-probability of a reading below what a hypothesis predicts (a miss, with soft zeros)."""
    hit: HitModel | None = None
    """The intermittent likelihood's tables (``likelihood="intermittent"``; the lattice's table is
    then the meandering plume's mean field); None: the steady likelihood."""

    @classmethod
    def from_task(cls, task: TaskInfo, config: BayesConfig, sensor: str | SensorConfig | None) -> Model:
        if sensor is None:
            sensor = getattr(task, "sensor", "paper")
        named = SensorConfig.named(sensor) if isinstance(sensor, str) else sensor
        check(isinstance(named, SensorConfig), f"sensor {sensor!r} must be a model name or a SensorConfig")
        lattice = PlumeLattice(task.grid_shape, task.cell_size, task.scheme, task.wind_direction)
        soft_zeros = named.relative_floor > 0 or named.detection_floor > 0 or named.miss_probability > 0
        moving = getattr(task, "puffs", None) is not None
        intermittent = config.likelihood == "intermittent" or (config.likelihood == "auto" and moving)
        hit = hit_model(task, config, lattice) if intermittent else None
        soft_zeros = soft_zeros or hit is not None  # the probes then aim above the smallest reading
        if soft_zeros:
            log_violation = float(np.log(max(named.miss_probability, 1e-3)))
        else:
            log_violation = config.belief.log_violation
        return cls(
            config=config,
            lattice=lattice,
            sensor=named,
            n_src=task.n_sources,
            n_agents=task.n_agents,
            grid=np.asarray(task.grid_shape),
            faults=bool(getattr(task, "faults", False)),
            soft_zeros=soft_zeros,
            log_violation=log_violation,
            hit=hit,
        )
