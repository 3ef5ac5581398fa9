"""Settings of the trainer's loop (collection, budget, validation, logging)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from plumetrace.envs.sensors import SENSOR_MODELS
from plumetrace.errors import check


EXPERIENCE = ("replay", "rollout")
"""How experience reaches the update (TrainConfig.experience)."""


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
    overlap: bool = False
    """Collect the next rollout in a second thread while the learner updates on the last one
    (rollout path): the actor then acts with the parameters of one update round earlier, as in
    asynchronous actor-learner setups, and collection and updates share two cores."""
    fresh_maps: int = 0
    """Train on this many maps drawn fresh from the dataset's generator, never the test split
    (0 = the dataset's training maps, as in the paper)."""
    fresh_every: int = 64
    """Rollouts (or joint steps on the replay path) between fresh map pools; episodes in flight
    are cut there and bootstrapped (with fresh_maps)."""
    shaping: float = 0.0
    """Weight of a potential-based shaping term on the swarm's best log reading (Ng et al. 1999;
    0 = off, the paper). Training targets only: reported returns are the task's reward."""
    demo_episodes: int = 0
    """Teacher episodes to imitate with the large-margin loss (rollout path; 0 = none, the paper)."""
    demo_teacher: str = "bayes"
    """The searcher that demonstrates (a policy name; it plays training or fresh maps only)."""
    dagger_rows: int = 0
    """Env rows whose states the teacher (demo_teacher) labels with its own moves while the
    learner acts (DAgger, Ross et al. 2011; rollout path; 0 = none, the paper): the large-margin
    loss on the labelled steps pulls the learner's greedy move towards the teacher's. A resumed
    run restarts the teacher's beliefs of the episodes in flight."""
    demo_batch: int = 16
    """Demonstrated episodes in each update's demonstration batch."""
    demo_max_steps: int = 300
    """Step cap of a demonstrated episode (episodes that do not finish are not kept)."""
    replay_size: int = 200000
    """Transitions kept in the replay buffer (all parallel envs together)."""
    updates_per_step: float = 1.0
    """Gradient updates (every agent) per joint step of the whole env batch (paper: 1, one env)."""
    sensor: str = "paper"
    """Named sensor model of the training env."""
    noisy_share: float = 0.0
    """Noise injection (issue 13): the share of training episodes whose readings also pass the
    realistic sensor's floor and missed readings, drawn per episode (0 = off; docs/learning.md)."""
    init_from: str = ""
    """A model file (best.pt, model.pt) whose weights start the run: fine-tuning on other maps
    or faults; the network must have the same shape ("" = fresh weights, the paper)."""
    faults: str = "none"
    """UAV faults of the training env and its validation suite: a profile name (none, failures,
    blackouts, battery, harsh) or a TOML file (docs/faults.md); "none" is the paper's task."""
    observe_found_count: bool = False
    """Give the agents the number of sources found so far (beyond the paper)."""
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
    """Torch CPU threads (the cores to use)."""
    device: str = "cpu"
    """Torch device of the networks and their updates: "cpu", "cuda" or "cuda:N" (the paper
    preset is sized for a GPU; collection and the env stay on the CPU)."""
    log_every: int = 200
    """Joint env-batch steps between metric rows."""
    checkpoint_every: int = 5000
    """Joint env-batch steps between run checkpoints."""

    def __post_init__(self) -> None:
        for name in ("n_agents", "episodes", "max_steps", "n_envs", "replay_size", "val_episodes",
                     "val_max_steps", "threads", "log_every", "checkpoint_every", "explore_repeat"):
            value = getattr(self, name)
            check(isinstance(value, int) and value >= 1, f"train {name}={value!r} must be an integer >= 1")
        check(0 <= self.curriculum_share <= 1, f"train curriculum_share={self.curriculum_share!r} must be in [0, 1]")
        for name in ("explore_episodes", "start_curriculum", "val_every", "val_holdout_maps", "patience",
                     "max_updates"):
            value = getattr(self, name)
            check(isinstance(value, int) and value >= 0, f"train {name}={value!r} must be an integer >= 0")
        check(0 <= self.eps_min <= self.eps_max <= 1,
              f"train eps_min={self.eps_min!r} and eps_max={self.eps_max!r} need 0 <= eps_min <= eps_max <= 1")
        check(math.isfinite(self.eps_decay) and self.eps_decay > 0, f"train eps_decay={self.eps_decay!r} must be > 0")
        check(math.isfinite(self.updates_per_step) and self.updates_per_step > 0,
              f"train updates_per_step={self.updates_per_step!r} must be > 0")
        from plumetrace.envs.faults import resolve_profile
        resolve_profile(self.faults)  # a one-line error for an unknown profile or a bad file
        check(self.sensor in SENSOR_MODELS, f"train sensor={self.sensor!r} is not one of {', '.join(SENSOR_MODELS)}")
        check(math.isfinite(self.noisy_share) and 0 <= self.noisy_share <= 1,
              f"train noisy_share={self.noisy_share!r} must be in [0, 1]")
        check(self.time_limit_s >= 0, f"train time_limit_s={self.time_limit_s!r} must be >= 0")
        check(isinstance(self.device, str) and re.fullmatch(r"cpu|cuda(:\d+)?", self.device) is not None,
              f"train device={self.device!r} must be cpu, cuda or cuda:N")
        check(self.experience in EXPERIENCE, f"train experience={self.experience!r} is not one of "
                                              f"{', '.join(EXPERIENCE)}")
        for name in ("rollout_len", "minibatches", "epochs", "fresh_every"):
            value = getattr(self, name)
            check(isinstance(value, int) and value >= 1, f"train {name}={value!r} must be an integer >= 1")
        for name in ("demo_batch", "demo_max_steps"):
            value = getattr(self, name)
            check(isinstance(value, int) and value >= 1, f"train {name}={value!r} must be an integer >= 1")
        check(isinstance(self.dagger_rows, int) and 0 <= self.dagger_rows <= self.n_envs,
              f"train dagger_rows={self.dagger_rows!r} must be an integer in 0..n_envs={self.n_envs}")
        check(self.dagger_rows == 0 or self.experience == "rollout",
              "train dagger_rows needs experience=\"rollout\" (the labels train with the rollout)")
        check(isinstance(self.demo_episodes, int) and self.demo_episodes >= 0,
              f"train demo_episodes={self.demo_episodes!r} must be an integer >= 0")
        check(self.demo_episodes == 0 or self.experience == "rollout",
              "train demo_episodes needs experience=\"rollout\" (the replay path learns without a teacher)")
        from plumetrace.policies.registry import POLICIES, PRIVILEGED
        teachers = sorted(set(POLICIES) - PRIVILEGED)
        check(self.demo_teacher in teachers,
              f"train demo_teacher={self.demo_teacher!r} is not one of {', '.join(teachers)}")
        check(isinstance(self.overlap, bool), f"train overlap={self.overlap!r} must be true or false")
        check(not self.overlap or self.experience == "rollout",
              "train overlap needs experience=\"rollout\" (the replay path updates after every joint step)")
        check(isinstance(self.fresh_maps, int) and self.fresh_maps >= 0,
              f"train fresh_maps={self.fresh_maps!r} must be an integer >= 0")
        check(self.experience != "rollout" or self.minibatches <= self.n_envs,
              f"train minibatches={self.minibatches} must be <= n_envs={self.n_envs}")
        check(math.isfinite(self.shaping) and self.shaping >= 0, f"train shaping={self.shaping!r} must be >= 0")
        check(self.replay_size >= self.n_envs, f"train replay_size={self.replay_size} must be >= n_envs={self.n_envs}")
