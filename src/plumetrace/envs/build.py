"""Turn the shells' keyword arguments into a PlumeCore (shared by the Gymnasium, PettingZoo and
vector shells, so all three accept exactly the same settings)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.declare import DEFAULT_MISS_PENALTY
from plumetrace.envs.faults import FaultConfig, resolve_profile
from plumetrace.envs.moving import moving_plume
from plumetrace.envs.sensors import SENSOR_MODELS, SensorConfig
from plumetrace.errors import check
from plumetrace.physics.puffs import PuffConfig
from plumetrace.scenarios.dataset import SPLITS, MapDataset, default_dataset, load


@dataclass(frozen=True)
class EnvSettings:
    """The settings every shell takes as keyword arguments."""

    n_agents: int = 2
    """Drones N in the swarm."""
    dataset: MapDataset | str | Path | None = None
    """A MapDataset, a path to a dataset file (.npz), or None for the default (paper) dataset."""
    split: str | None = None
    """"train", "test" or "all"; None means "train" when the dataset has train maps, else "all"."""
    map_ids: tuple[int, ...] | None = None
    """Dataset map ids to draw episodes from (overrides split)."""
    sensor: str | SensorConfig = "paper"
    """"paper", "ideal", "realistic" or a SensorConfig."""
    max_steps: int = 5000
    """Step cap (truncation)."""
    reward_rule: str = "default"
    """"default" or "paper_literal" (see docs/envs.md for the caveat)."""
    observe_found_count: bool = False
    """Append the number of sources found so far to the observation."""
    scenario: str | Path | None = None
    """A TOML/JSON scenario file with the user's own sources (instead of dataset)."""
    faults: str | Path | FaultConfig | None = None
    """UAV faults: a FaultConfig, a profile name ("none", "failures", "blackouts", "battery",
    "harsh") or a TOML file of FaultConfig fields; None = no faults (docs/faults.md)."""
    plume: str | PuffConfig | None = None
    """"steady" (None: the maps' own fields), "puff" (the moving plume of envs/moving.moving_plume)
    or a PuffConfig (docs/physics.md)."""
    task: str = "paper"
    """"paper" (the episode ends at the last find) or "declare" (hidden count: a seventh action
    DECLARE ends it; docs/hidden-count.md)."""
    miss_penalty: float = DEFAULT_MISS_PENALTY
    """Declare task: reward lost per source unfound at the declaration."""


PLUMES = ("steady", "puff")


def resolve_plume(plume, dataset: MapDataset) -> PuffConfig | None:
    """The core's PuffConfig (None: steady) from a shell's ``plume`` argument."""
    if plume is None or isinstance(plume, PuffConfig):
        return plume
    check(
        isinstance(plume, str) and plume in PLUMES,
        f"plume {plume!r} is not one of {', '.join(PLUMES)} or a PuffConfig",
    )
    return moving_plume(dataset) if plume == "puff" else None


def resolve_sensor(sensor) -> SensorConfig:
    """A SensorConfig from a model name or a SensorConfig."""
    if isinstance(sensor, SensorConfig):
        return sensor
    check(
        isinstance(sensor, str) and sensor in SENSOR_MODELS,
        f"sensor {sensor!r} is not one of {', '.join(SENSOR_MODELS)} or a SensorConfig",
    )
    return SensorConfig.named(sensor)


def resolve_dataset(dataset, scenario) -> MapDataset:
    """The MapDataset named by the dataset/scenario arguments."""
    check(dataset is None or scenario is None, "give either dataset or scenario, not both")
    if scenario is not None:
        from plumetrace.scenarios.scenario_file import load_scenario

        return load_scenario(scenario)
    if dataset is None:
        return default_dataset()
    if isinstance(dataset, (str, Path)):
        return load(dataset)
    check(isinstance(dataset, MapDataset), f"dataset {dataset!r} must be a MapDataset or a file path")
    return dataset


def resolve_map_ids(dataset: MapDataset, split, map_ids) -> np.ndarray:
    """Dataset map ids for the episodes: map_ids if given, else the split's ids."""
    if map_ids is not None:
        ids = np.asarray(map_ids).reshape(-1)
        check(ids.size >= 1 and ids.dtype.kind in "iu", f"map_ids {map_ids!r} must be a non-empty list of integers")
        for m in ids:
            dataset.check_map_id(int(m))
        return ids.astype(np.int64)
    if split is None:
        split = "train" if dataset.config.n_train > 0 else "all"
    check(split in SPLITS, f"split {split!r} is not one of {', '.join(SPLITS)}")
    ids = dataset.split_ids(split)
    check(len(ids) >= 1, f"split {split!r} of this dataset has no maps")
    return ids


def build_core(settings: EnvSettings, track_visits: bool = False) -> PlumeCore:
    """The core for a shell's settings; bad values raise PlumetraceError naming the value."""
    check(
        isinstance(settings.n_agents, (int, np.integer))
        and not isinstance(settings.n_agents, bool)
        and settings.n_agents >= 1,
        f"n_agents {settings.n_agents!r} must be an integer >= 1",
    )
    dataset = resolve_dataset(settings.dataset, settings.scenario)
    config = EnvConfig(
        n_agents=int(settings.n_agents),
        max_steps=settings.max_steps,
        reward_rule=settings.reward_rule,
        sensor=resolve_sensor(settings.sensor),
        observe_found_count=bool(settings.observe_found_count),
        faults=FaultConfig() if settings.faults is None else resolve_profile(settings.faults)[1],
        puffs=resolve_plume(settings.plume, dataset),
        task=settings.task,
        miss_penalty=settings.miss_penalty,
    )
    return PlumeCore(
        dataset, config, resolve_map_ids(dataset, settings.split, settings.map_ids), track_visits=track_visits
    )


RESET_OPTIONS = ("map_index", "starts", "noise_k", "fail_steps")
"""The reset options every shell takes; the core checks their values and shapes (fail_steps:
each drone's failure step, 0 = never; only used with faults on)."""


def episode_options(options, extra: tuple[str, ...] = ()) -> dict:
    """map_index, starts, noise_k and fail_steps from a shell's reset ``options`` (None when not given).

    The same in all three shells: options that are not a dict are refused, the known keys'
    values are checked by the core, and unknown keys are ignored with a warning naming them.
    (Unknown keys cannot be refused: PettingZoo's api_test resets with ``{"options": 1}``.)"""
    if options is None:
        return dict.fromkeys(RESET_OPTIONS)
    check(isinstance(options, dict), f"reset options {options!r} must be a dict")
    known = RESET_OPTIONS + tuple(extra)
    unknown = sorted(str(k) for k in options if k not in known)
    if unknown:
        warnings.warn(
            f"reset options {unknown} are not known and are ignored (known: {', '.join(known)})", stacklevel=3
        )
    return {key: options.get(key) for key in RESET_OPTIONS}


def shell_core(render_mode, render_modes, **settings) -> PlumeCore:
    """The core behind a shell: checks its render mode, then builds from EnvSettings(**settings)."""
    check(
        render_mode is None or render_mode in render_modes,
        f"render_mode {render_mode!r} is not one of None, {', '.join(render_modes)}",
    )
    return build_core(EnvSettings(**settings))
