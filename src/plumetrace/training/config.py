"""Run configs: algorithm flags x hyper-parameter preset x overrides, and the loop's settings.

    config = run_config("addrqn", "fast", n_agents=2, seed=0, overrides=["learner.lr=3e-4"])

``presets/learners.toml`` holds ``[algos.NAME]`` (the three flags of each named learner) and
``[presets.NAME.learner]`` / ``[presets.NAME.train]`` (hyper-parameters); each bundled
``presets/learners_*.toml`` adds presets of its own, and a preset with ``base = "OTHER"`` starts
from preset OTHER's tables and changes the keys it names. An override is
``key=value`` with key ``learner.FIELD``, ``train.FIELD`` or a bare FIELD name (unique across
both); the value is parsed as TOML (``true``, ``3e-4``, ``"paper"``) or taken as a string.
Unknown keys and bad values are one-line PlumetraceErrors.

Plain data only: the CLI's ``--help`` imports this module, so nothing here loads torch.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from plumetrace.config import (
    PRESETS_DIR,
    build_dataclass,
    check_at_least,
    check_finite,
    load_preset,
    load_toml,
    section,
    to_plain,
)
from plumetrace.envs.declare import DEFAULT_MISS_PENALTY, TASKS
from plumetrace.envs.faults import resolve_profile
from plumetrace.envs.moving import moving_plume
from plumetrace.envs.sensors import SENSOR_MODELS
from plumetrace.errors import PlumetraceError, check, check_sizes
from plumetrace.learning.config import LearnerConfig, network_parameters
from plumetrace.physics.puffs import PuffConfig

PRESET_FILE = "learners"
ALGOS = ("dqn", "drqn", "ddrqn", "adrqn", "addrqn")
"""The named learners (their three flags are in presets/learners.toml)."""
MAX_THREADS = 256
"""The most torch CPU threads a run may ask for (train.threads): far more than cores only slows
a run down, and tens of thousands crash torch's thread pool."""
EXPERIENCE = ("replay", "rollout")
"""How experience reaches the update (TrainConfig.experience)."""
RESUME_CHANGES = (
    "episodes",
    "time_limit_s",
    "max_updates",
    "patience",
    "stop_at_target",
    "target_success",
    "target_steps",
    "log_every",
    "checkpoint_every",
    "threads",
    "device",
    "val_every",
)
"""Train settings a resumed run may change; everything else would not fit its checkpoint."""
REMOVED = {
    "train": {
        "overlap": False,
        "dagger_rows": 0,
        "demo_episodes": 0,
        "shaping": 0.0,
        "demo_teacher": None,
        "demo_batch": None,
        "demo_max_steps": None,
    },
    "learner": {"demo_weight": None, "demo_margin": None},
}
"""Options that older run folders may still hold, with the value that meant "off" (None: any
value, the option did nothing on its own). A saved config with one of them off still loads."""
REMOVED_TAG = "experiments-before-clean-house"
"""The git tag of the last version with those options."""


@dataclass(frozen=True)
class TrainConfig:
    """Collection, exploration, budget, validation and logging of one run (defaults: the paper)."""

    n_agents: int = 2
    """Drones N in the swarm."""
    dataset: str = "default"
    """Map dataset: "default" (the paper's 40 maps, cached) or a dataset file path."""
    episodes: int = 23000
    """Training episodes in total (paper: 23000)."""
    max_steps: int = 5000
    """Training step cap; a capped episode is truncated and bootstrapped (paper: 5000)."""
    n_envs: int = 1
    """Episodes collected side by side through the batched env (paper: 1)."""
    explore_episodes: int = 22000
    """T_init: episodes with epsilon = 1 before updates and the decay start (paper: 22000)."""
    eps_max: float = 1.0
    """epsilon at the decay's start (paper: 1.0)."""
    eps_min: float = 0.05
    """epsilon floor (paper: 0.05)."""
    eps_decay: float = 100.0
    """lambda of Eq. (e-decay), in episodes (paper: 100)."""
    explore_repeat: int = 1
    """epsilon-z-greedy: a random action is held for a uniform 1..z steps (1 = the paper's epsilon-greedy)."""
    experience: str = "replay"
    """How experience reaches the update: "replay" (sequence replay, Algorithm 1) or "rollout"
    (short rollouts of all n_envs episodes, Q(lambda) targets, no replay; in the manner of PQN)."""
    rollout_len: int = 16
    """Joint steps per rollout (rollout path)."""
    minibatches: int = 4
    """Gradient updates per rollout pass, each on a share of the env rows (rollout path)."""
    epochs: int = 1
    """Passes over each rollout (rollout path)."""
    fresh_maps: int = 0
    """Train on this many maps drawn fresh from the dataset's generator, never the test split
    (0 = the dataset's training maps, as in the paper)."""
    fresh_every: int = 64
    """Rollouts (or joint steps on the replay path) between fresh map pools; episodes in flight
    are cut there and bootstrapped (with fresh_maps)."""
    replay_size: int = 200000
    """Transitions kept in the replay buffer (all parallel envs together)."""
    updates_per_step: float = 1.0
    """Gradient updates (every agent) per joint step of the whole env batch (paper: 1, one env)."""
    sensor: str = "paper"
    """Named sensor model of the training env."""
    noisy_share: float = 0.0
    """Noise injection: the share of training episodes whose readings also pass the realistic
    sensor's floor and missed readings, drawn per episode (0 = off; docs/learning.md)."""
    init_from: str = ""
    """A model file (best.pt, model.pt) whose weights start the run: fine-tuning on other maps
    or faults; the network must have the same shape ("" = fresh weights, the paper)."""
    faults: str = "none"
    """UAV faults of the training env and its validation suite: a profile name (none, failures,
    blackouts, battery, harsh) or a TOML file (docs/faults.md); "none" is the paper's task."""
    plume: str = "steady"
    """The plume of the training env and its validation suite: "steady" (the paper's) or "puff"
    (the moving plume of puffs on a meandering wind, docs/physics.md)."""
    meander: float = 10.0
    """With plume "puff": std of the wind heading's wander, degrees."""
    observe_found_count: bool = False
    """Give the agents the number of sources found so far (beyond the paper); in the declare
    task the finds so far over the most sources a map may have (the count stays hidden)."""
    task: str = "paper"
    """The task of the training env and its validation suite: "paper" (the episode ends at the
    last find) or "declare" (the count hidden, a seventh action DECLARE ends it; train on a
    dataset of varying counts, docs/hidden-count.md)."""
    miss_penalty: float = DEFAULT_MISS_PENALTY
    """Declare task: reward lost per source still unfound at the declaration."""
    declare_explore: float = 0.02
    """Declare task: the share of exploration's random actions that are DECLARE (the others are
    moves; without any, a learner would never find out what declaring is worth)."""
    mirror_maps: bool = False
    """Also train on every training map mirrored across y (the wind axis is a symmetry; beyond the paper)."""
    start_curriculum: int = 0
    """Episodes over which curriculum starts widen from 1 cell around a source to the whole grid
    (0 = off: uniform start cells, as in the paper; training only, evaluation never)."""
    curriculum_share: float = 0.5
    """Share of training episodes that use a curriculum start while the curriculum runs."""
    val_every: int = 0
    """Updates between validations on training-map episodes (0 = no validation)."""
    val_episodes: int = 200
    """Episodes of the validation suite (training maps, fixed starts and noise)."""
    val_max_steps: int = 1000
    """Step cap of the validation episodes."""
    val_holdout_maps: int = 0
    """Training maps kept out of training and used for validation only (0 = validate on all)."""
    patience: int = 0
    """Stop after this many validations without a better model (0 = never)."""
    target_success: float = 0.9597
    """Validation success rate the run aims at (the paper's ADDRQN row)."""
    target_steps: float = 52.07
    """Validation mean steps (failures at the cap) the run aims at."""
    stop_at_target: bool = False
    """Stop as soon as a validation meets both targets."""
    time_limit_s: float = 0.0
    """Stop after this many seconds of training (0 = no limit)."""
    max_updates: int = 0
    """Stop after this many gradient updates (0 = no limit): a budget of experience that, unlike
    time_limit_s, does not depend on the machine's speed or load."""
    threads: int = 2
    """Torch CPU threads (the cores to use; at most MAX_THREADS, 256)."""
    device: str = "cpu"
    """Torch device of the networks and their updates: "cpu", "cuda" or "cuda:N" (the paper
    preset is sized for a GPU; collection and the env stay on the CPU)."""
    log_every: int = 200
    """Joint env-batch steps between metric rows."""
    checkpoint_every: int = 5000
    """Joint env-batch steps between run checkpoints."""

    def puffs(self, maps) -> PuffConfig | None:
        """The moving plume of the run on ``maps`` (a MapDataset), None on the steady plume."""
        return moving_plume(maps, meander=self.meander) if self.plume == "puff" else None

    def __post_init__(self) -> None:
        check_finite(self, "train")
        self._check_counts()
        self._check_exploration()
        self._check_observations()
        self._check_resources()

    def _check_counts(self) -> None:
        """The integer settings: counts, sizes and intervals, at least 1 or at least 0."""
        at_least = {
            1: (
                "n_agents",
                "episodes",
                "max_steps",
                "n_envs",
                "replay_size",
                "val_episodes",
                "val_max_steps",
                "threads",
                "log_every",
                "checkpoint_every",
                "explore_repeat",
                "rollout_len",
                "minibatches",
                "epochs",
                "fresh_every",
            ),
            0: (
                "explore_episodes",
                "start_curriculum",
                "val_every",
                "val_holdout_maps",
                "patience",
                "max_updates",
                "fresh_maps",
            ),
        }
        check_at_least(self, "train", at_least)
        check(self.threads <= MAX_THREADS, f"train threads={self.threads} must be at most {MAX_THREADS}")

    def _check_exploration(self) -> None:
        """The curriculum, the epsilon schedule and the update rate."""
        check(0 <= self.curriculum_share <= 1, f"train curriculum_share={self.curriculum_share!r} must be in [0, 1]")
        check(
            0 <= self.eps_min <= self.eps_max <= 1,
            f"train eps_min={self.eps_min!r} and eps_max={self.eps_max!r} need 0 <= eps_min <= eps_max <= 1",
        )
        check(math.isfinite(self.eps_decay) and self.eps_decay > 0, f"train eps_decay={self.eps_decay!r} must be > 0")
        check(
            math.isfinite(self.updates_per_step) and self.updates_per_step > 0,
            f"train updates_per_step={self.updates_per_step!r} must be > 0",
        )

    def _check_observations(self) -> None:
        """The fault profile, the plume and the sensor model the agents observe through."""
        resolve_profile(self.faults)  # a one-line error for an unknown profile or a bad file
        check(self.plume in ("steady", "puff"), f"train plume={self.plume!r} is not one of steady, puff")
        check(self.task in TASKS, f"train task={self.task!r} is not one of {', '.join(TASKS)}")
        check(self.miss_penalty >= 0, f"train miss_penalty={self.miss_penalty!r} must be >= 0")
        check(0 <= self.declare_explore < 1, f"train declare_explore={self.declare_explore!r} must be in [0, 1)")
        check(0 <= self.meander < 90, f"train meander={self.meander!r} degrees must be >= 0 and < 90")
        check(self.sensor in SENSOR_MODELS, f"train sensor={self.sensor!r} is not one of {', '.join(SENSOR_MODELS)}")
        check(
            math.isfinite(self.noisy_share) and 0 <= self.noisy_share <= 1,
            f"train noisy_share={self.noisy_share!r} must be in [0, 1]",
        )

    def _check_resources(self) -> None:
        """The time limit, the device and how experience is stored and split."""
        check(self.time_limit_s >= 0, f"train time_limit_s={self.time_limit_s!r} must be >= 0")
        check(
            isinstance(self.device, str) and re.fullmatch(r"cpu|cuda(:\d+)?", self.device) is not None,
            f"train device={self.device!r} must be cpu, cuda or cuda:N",
        )
        check(
            self.experience in EXPERIENCE, f"train experience={self.experience!r} is not one of {', '.join(EXPERIENCE)}"
        )
        check(
            self.experience != "rollout" or self.minibatches <= self.n_envs,
            f"train minibatches={self.minibatches} must be <= n_envs={self.n_envs}",
        )
        check(self.replay_size >= self.n_envs, f"train replay_size={self.replay_size} must be >= n_envs={self.n_envs}")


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
        """The config as plain tables (what config.toml holds)."""
        return to_plain(self)

    @classmethod
    def from_dict(cls, data: dict) -> RunConfig:
        """The config of plain tables; unknown keys and bad values are one-line errors."""
        return build_dataclass(cls, data, where="run")


SIZED = (
    "learner.hidden",
    "learner.batch_size",
    "train.replay_size",
    "train.rollout_len",
    "train.n_envs",
    "train.val_episodes",
)
"""The settings the memory a run needs grows with (check_run_size)."""


def run_bytes(config: RunConfig, n_features: int, n_cells: int, **sizes: int) -> float:
    """About how many bytes a run's largest arrays take: the networks with their optimizer, the
    replay buffer and its sampled windows (or a rollout and its update), the acting state and the
    validation suite; ``sizes`` replace the settings of SIZED (keys with "." as "__")."""
    lc, tc = config.learner, config.train
    v = {
        name: sizes.get(name.replace(".", "__"), getattr(config.learner if name[0] == "l" else tc, name.split(".")[1]))
        for name in SIZED
    }
    h, N, F, E = v["learner.hidden"], tc.n_agents, n_features, v["train.n_envs"]
    width = lc.embed + lc.action_embed
    per_row = 4.0 * (6 * h + 2 * width + F)  # one input row's activations kept for the backward pass (about)
    # online, target, gradient, Adam's two moments and a saved copy
    total = 6 * 4.0 * network_parameters(lc, N, F, hidden=h)
    total += E * (16.0 * N * h + 16.0 * F + n_cells)  # acting memory, inputs and visited cells per row
    if lc.evidence_top:
        total += E * 3 * 4.0 * n_cells  # the evidence map per row, its next value and the summary's mask
    if tc.experience == "replay":
        window = lc.burn_in + lc.seq_len + 1
        capacity = max(window, v["train.replay_size"] // E)
        total += float(E) * capacity * (8 * F + 8 * N + 10)  # SequenceReplay's columns
        total += float(v["learner.batch_size"]) * N * window * (8 * F + 64 + per_row)
    else:
        T = v["train.rollout_len"]
        total += 2.0 * T * E * (4 * F + 64 * N + 16)  # the steps, then their stacked batch
        total += float(T) * -(-E // tc.minibatches) * N * per_row
    if tc.val_every:
        total += float(v["train.val_episodes"]) * (N * 3 * (48 + 8 * 24) + 64 + n_cells)
    return total


def check_run_size(config: RunConfig, n_features: int, n_cells: int) -> None:
    """Refuse a run whose arrays would not fit in memory, before any is made (errors.check_sizes:
    the one-line error names the setting to lower and its largest value here)."""
    values = {name: getattr(config.learner if name[0] == "l" else config.train, name.split(".")[1]) for name in SIZED}
    check_sizes(values, lambda **sizes: run_bytes(config, n_features, n_cells, **sizes))


def preset_names() -> list[str]:
    """The hyper-parameter presets of presets/learners.toml and presets/learners_*.toml."""
    return sorted(learner_presets())


def learner_presets() -> dict:
    """Every hyper-parameter preset by name: those of presets/learners.toml, then those of each
    presets/learners_*.toml (a name used twice is refused in one line)."""
    presets = section(load_preset(PRESET_FILE), "presets")
    for path in sorted(PRESETS_DIR.glob(f"{PRESET_FILE}_*.toml")):
        for name, table in section(load_toml(path), "presets").items():
            check(name not in presets, f"preset {name!r} of {path.name} is already defined")
            presets[name] = table
    return presets


def preset_tables(presets: dict, name: str, seen: tuple = ()) -> tuple[dict, dict]:
    """The learner and train tables of preset ``name``, over those of its ``base`` if it has one."""
    check(name in presets, f"preset {name!r} is not one of {', '.join(sorted(presets))}")
    check(name not in seen, f"preset {name!r} is its own base")
    table = presets[name]
    learner, train = {}, {}
    if "base" in table:
        learner, train = preset_tables(presets, str(table["base"]), (*seen, name))
    learner = {**learner, **section(table, "learner", required=False)}
    train = {**train, **section(table, "train", required=False)}
    return learner, train


def run_config(
    algo: str,
    preset: str = "fast",
    n_agents: int | None = None,
    seed: int = 0,
    overrides: list[str] | tuple[str, ...] = (),
) -> RunConfig:
    """The resolved config of a run (see the module docstring)."""
    algos = section(load_preset(PRESET_FILE), "algos")
    check(algo in algos, f"algo {algo!r} is not one of {', '.join(algos)}")
    learner, train = preset_tables(learner_presets(), preset)
    learner = {**learner, **algos[algo]}
    if n_agents is not None:
        train["n_agents"] = n_agents
    tables = {"learner": learner, "train": train}
    for item in overrides:
        apply_override(tables, item)
    return RunConfig(
        algo=algo,
        preset=preset,
        seed=seed,
        learner=build_dataclass(LearnerConfig, tables["learner"], where="learner"),
        train=build_dataclass(TrainConfig, tables["train"], where="train"),
    )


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
        check(
            len(hits) == 1,
            f"unknown config key {key!r}"
            if not hits
            else f"config key {key!r} is ambiguous; write {' or '.join(h + '.' + key for h in hits)}",
        )
        table, name = hits[0], key
    check(
        name_in(owners[table], name),
        f"unknown config key {table}.{name} (allowed: {', '.join(f.name for f in dataclasses.fields(owners[table]))})",
    )
    tables[table][name] = parse_value(text)


def name_in(cls, name: str) -> bool:
    """Whether dataclass ``cls`` has a field ``name``."""
    return name in {f.name for f in dataclasses.fields(cls)}


def parse_value(text: str):
    """A TOML scalar (true, 3, 3e-4, "x") or, failing that, the text itself."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def from_file_dict(data: dict) -> RunConfig:
    """A RunConfig from a saved config table (config.toml of a run, a checkpoint's config).
    Removed options at their "off" value are dropped; on, they are refused in one line."""
    check(isinstance(data, dict), f"saved run config is not a table ({type(data).__name__})")
    data = dict(data)
    for table, removed in REMOVED.items():
        if not isinstance(data.get(table), dict):
            continue
        kept = dict(data[table])
        for name, off in removed.items():
            if name in kept:
                value = kept.pop(name)
                check(
                    off is None or value == off,
                    f"saved run config sets {table}.{name}={value!r}, an option this plumetrace no longer has "
                    f"(git tag {REMOVED_TAG} has it)",
                )
        data[table] = kept
    try:
        return RunConfig.from_dict(data)
    except PlumetraceError as exc:
        raise PlumetraceError(f"saved run config is invalid: {exc}") from None


def load_run_config(out) -> RunConfig:
    """The resolved config of the run in folder ``out`` (its config.toml)."""
    return from_file_dict(load_toml(Path(out) / "config.toml"))
