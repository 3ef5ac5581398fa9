"""Run configs of the learners: algorithm flags x hyper-parameter preset x overrides.

    config = run_config("addrqn", "fast", n_agents=2, seed=0, overrides=["learner.lr=3e-4"])

``presets/learners.toml`` holds ``[algos.NAME]`` (the three flags of each named learner) and
``[presets.NAME.learner]`` / ``[presets.NAME.train]`` (hyper-parameters). An override is
``key=value`` with key ``learner.FIELD``, ``train.FIELD`` or a bare FIELD name (unique across
both); the value is parsed as TOML (``true``, ``3e-4``, ``"paper"``) or taken as a string.
Unknown keys and bad values are one-line PlumetraceErrors.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field

from plumetrace.config import build_dataclass, load_preset, section, to_plain
from plumetrace.errors import PlumetraceError, check
from plumetrace.learning.qlearner import LearnerConfig
from plumetrace.learning.trainer_config import TrainConfig

PRESET_FILE = "learners"
ALGOS = ("dqn", "drqn", "ddrqn", "adrqn", "addrqn")


@dataclass(frozen=True)
class RunConfig:
    """Everything one training run is made of (saved beside the run as config.toml)."""

    algo: str = "addrqn"
    """Named learner: dqn, drqn, ddrqn, adrqn or addrqn."""
    preset: str = "fast"
    """Hyper-parameter preset it started from."""
    seed: int = 0
    """Root seed of every random stream."""
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    """Network and update settings."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """Collection, budget, validation and logging settings."""

    def to_dict(self) -> dict:
        return to_plain(self)

    @classmethod
    def from_dict(cls, data: dict) -> "RunConfig":
        return build_dataclass(cls, data, where="run")


def preset_names() -> list[str]:
    return sorted(section(load_preset(PRESET_FILE), "presets"))


def run_config(algo: str, preset: str = "fast", n_agents: int | None = None, seed: int = 0,
               overrides: list[str] | tuple[str, ...] = ()) -> RunConfig:
    """The resolved config of a run (see the module docstring)."""
    data = load_preset(PRESET_FILE)
    algos, presets = section(data, "algos"), section(data, "presets")
    check(algo in algos, f"algo {algo!r} is not one of {', '.join(algos)}")
    check(preset in presets, f"preset {preset!r} is not one of {', '.join(presets)}")
    learner = {**section(presets[preset], "learner", required=False), **algos[algo]}
    train = dict(section(presets[preset], "train", required=False))
    if n_agents is not None:
        train["n_agents"] = n_agents
    tables = {"learner": learner, "train": train}
    for item in overrides:
        apply_override(tables, item)
    return RunConfig(algo=algo, preset=preset, seed=seed,
                     learner=build_dataclass(LearnerConfig, tables["learner"], where="learner"),
                     train=build_dataclass(TrainConfig, tables["train"], where="train"))


def apply_override(tables: dict, item: str) -> None:
    """Apply one ``key=value`` override to {"learner": {...}, "train": {...}} in place."""
    check("=" in item, f"override {item!r} must look like key=value")
    key, text = (s.strip() for s in item.split("=", 1))
    owners = {"learner": LearnerConfig, "train": TrainConfig}
    if "." in key:
        table, name = key.split(".", 1)
        check(table in owners, f"unknown config key {key!r} (tables: learner, train)")
    else:
        hits = [t for t, cls in owners.items() if name_in(cls, key)]
        check(len(hits) == 1, f"unknown config key {key!r}" if not hits else
              f"config key {key!r} is ambiguous; write {' or '.join(h + '.' + key for h in hits)}")
        table, name = hits[0], key
    check(name_in(owners[table], name), f"unknown config key {table}.{name} (allowed: "
                                       f"{', '.join(f.name for f in dataclasses.fields(owners[table]))})")
    tables[table][name] = parse_value(text)


def name_in(cls, name: str) -> bool:
    return name in {f.name for f in dataclasses.fields(cls)}


def parse_value(text: str):
    """A TOML scalar (true, 3, 3e-4, "x") or, failing that, the text itself."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def from_file_dict(data: dict) -> RunConfig:
    """A RunConfig from a saved config table (config.toml of a run)."""
    try:
        return RunConfig.from_dict(data)
    except PlumetraceError as exc:
        raise PlumetraceError(f"saved run config is invalid: {exc}") from None
