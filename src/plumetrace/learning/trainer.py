"""The trainer: owns the loop, the random streams, logging and checkpoints (Algorithm 1, batched).

    result = train(run_config("addrqn", "fast"), out="runs/addrqn-fast")

Loop: the E parallel episodes act epsilon-greedily (each agent on its own Q-values), the joint
action steps the batched PlumeCore, finished rows restart at once. How the experience reaches
the update is ``train.experience``:

- "replay" (Algorithm 1): every transition goes to the sequence replay; once T_init episodes have
  finished, ``updates_per_step`` gradient updates per joint step follow (each agent on its own
  windows). One loop iteration is one joint step.
- "rollout" (in the manner of PQN; learning/rollout.py): ``rollout_len`` joint steps of all rows,
  then ``epochs`` x ``minibatches`` updates on that rollout, which is then dropped. One loop
  iteration is one rollout. With ``overlap`` the next rollout is collected in a second thread
  while the learner updates (the actor one update round behind); with ``dagger_rows`` a teacher
  labels the states of some rows for the large-margin loss (DAgger).

Epsilon decays with Eq. (e-decay) in finished episodes, and every ``val_every`` updates the greedy
policy plays a fixed validation suite from the dataset's training maps; the best model so far is
kept as ``best.pt`` (model selection never sees the test split). With ``fresh_maps`` the episodes
run on pools of maps drawn fresh from the dataset's generator (never a test-split map), renewed
every ``fresh_every`` iterations.

Run folder: ``config.toml`` (resolved), ``metrics.csv`` (stable names, below), TensorBoard event
files, ``checkpoint.pt`` (for ``--resume``), ``best.pt`` / ``final.pt`` (model files),
``learning_curve.png`` and ``summary.json``. Stopping (Ctrl-C, time limit, early stop) writes a
checkpoint at a loop boundary, so a resumed run continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import signal
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import torch

from plumetrace.config import dumps_toml, load_toml
from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.faults import draw_failure_steps, resolve_profile
from plumetrace.envs.sensors import SensorConfig
from plumetrace.errors import PlumetraceError, check
from plumetrace.learning.checkpoint import load_checkpoint, save_checkpoint, save_model
from plumetrace.learning.config import RunConfig, from_file_dict
from plumetrace.learning.demos import DemoSet, Demonstrations, collect_demonstrations
from plumetrace.envs.core import OBS_PER_AGENT
from plumetrace.envs.features import columns_of, fine_readings
from plumetrace.learning.networks import NO_ACTION
from plumetrace.learning.policy import QPolicy
from plumetrace.learning.qlearner import QLearner, epsilon_at
from plumetrace.learning.replay import SequenceReplay
from plumetrace.learning.rollout import RolloutBatch, RolloutBuffer
from plumetrace.policies.base import TaskInfo
from plumetrace.policies.registry import make_policy
from plumetrace.progress import progress_bar
from plumetrace.files import atomic_write, write_text
from plumetrace.scenarios.dataset import MapDataset, default_dataset, generate, load
from plumetrace.seeding import Streams

COLUMNS = ("episodes", "env_steps", "updates", "wall_s", "train/episode_return", "train/steps",
           "train/success", "train/epsilon", "train/loss", "train/q_mean", "train/td_abs",
           "train/env_steps_per_s", "train/updates_per_s", "val/success_rate", "val/steps_mean",
           "val/reward_mean", "val/found_mean", "val/best_success_rate", "val/best_steps_mean",
           "train/demo_margin", "train/demo_agree")
"""metrics.csv columns, in order; empty where a row has no value (e.g. no validation)."""
PAUSES = ("interrupted", "stop_after_updates")
"""Stops that a resume continues seamlessly (no metrics row is cut short at them)."""
TIMING_COLUMNS = ("wall_s", "train/env_steps_per_s", "train/updates_per_s")
"""Columns that depend on the machine's speed, not on the seed."""


# ----------------------------------------------------------------------------- data

def training_data(config: RunConfig) -> tuple[MapDataset, MapDataset, np.ndarray, np.ndarray]:
    """(full dataset, training dataset, ids of the training maps used, ids of validation maps).

    The training dataset holds the training maps (minus held-out validation maps), mirrored
    copies when ``mirror_maps``; validation episodes use the full dataset's training maps."""
    tc = config.train
    dataset = default_dataset() if tc.dataset == "default" else load(tc.dataset)
    train_ids = dataset.split_ids("train")
    check(len(train_ids) > tc.val_holdout_maps,
          f"train val_holdout_maps={tc.val_holdout_maps} leaves no training map of {len(train_ids)}")
    val_ids = train_ids[len(train_ids) - tc.val_holdout_maps:] if tc.val_holdout_maps else train_ids
    used = train_ids[: len(train_ids) - tc.val_holdout_maps]
    sub = dataset.subset(used)
    if tc.mirror_maps:
        sub = _with_mirrors(sub)
    return dataset, sub, used, val_ids


def _with_mirrors(ds: MapDataset) -> MapDataset:
    """The maps and their mirror images across the wind axis (y -> ny - 1 - y)."""
    from plumetrace.scenarios.generate import GeneratorConfig

    cells = ds.cells.copy()
    cells[:, :, 1] = ds.grid.ny - 1 - cells[:, :, 1]
    config = GeneratorConfig.from_dict({**ds.config.to_dict(), "n_maps": 2 * ds.n_maps, "n_train": 0})
    cat = np.concatenate
    return MapDataset(config, cat([ds.fields, ds.fields[:, :, ::-1, :]]), cat([ds.cells, cells]),
                      cat([ds.emission_rates] * 2), cat([ds.wind_speeds] * 2), cat([ds.stabilities] * 2))


def fresh_maps(dataset: MapDataset, n_maps: int, seed: int) -> MapDataset:
    """``n_maps`` maps drawn from ``dataset``'s generator (grid, parameter grid, heading) with
    another seed, without any map equal to one of its test-split maps (cells and parameters)."""
    from plumetrace.scenarios.generate import GeneratorConfig

    config = GeneratorConfig.from_dict({**dataset.config.to_dict(), "n_maps": n_maps, "n_train": n_maps,
                                        "seed": int(seed)})
    pool = generate(config)
    test = dataset.split_ids("test")
    keep = np.ones(pool.n_maps, dtype=bool)
    for m in test:  # a clash is astronomically rare, but the test split is never trained on
        same = (pool.cells == dataset.cells[m]).all(axis=(1, 2)) & (pool.emission_rates == dataset.emission_rates[m]).all(1) \
            & (pool.wind_speeds == dataset.wind_speeds[m]).all(1) & (pool.stabilities == dataset.stabilities[m]).all(1)
        keep &= ~same
    return pool if keep.all() else pool.subset(np.flatnonzero(keep))


def validation_suite(dataset: MapDataset, map_ids: np.ndarray, config: RunConfig):
    """A fixed suite of episodes on training maps (its own seed; never the test split)."""
    from plumetrace.evaluation.suite import Suite

    tc = config.train
    rng = Streams(config.seed).generator("eval")
    n = tc.val_episodes
    ids = rng.permutation(np.resize(map_ids, n)).astype(np.int64)
    flat = rng.integers(dataset.grid.n_cells, size=(n, tc.n_agents))
    starts = np.stack(np.unravel_index(flat, dataset.grid.shape), axis=-1).astype(np.int64)
    seeds = rng.integers(0, 2**63 - 1, size=n, dtype=np.int64)
    profile, faults = resolve_profile(tc.faults)  # model selection meets the faults training does
    fail_steps = draw_failure_steps(faults, n, tc.n_agents, rng) if faults.enabled else None
    return Suite(dataset_checksum=dataset.checksum(), dataset_label=tc.dataset, map_ids=ids, starts=starts,
                 noise_seeds=seeds, max_steps=tc.val_max_steps, n_agents=tc.n_agents, sensor=tc.sensor,
                 split="train", seed=config.seed, grid_shape=tuple(int(g) for g in dataset.grid.shape),
                 faults=faults, fault_profile=profile if faults.enabled else "none", fail_steps=fail_steps)


# ----------------------------------------------------------------------------- the trainer

@dataclass
class TrainResult:
    """What a finished (or stopped) run reports."""

    out: Path
    episodes: int
    env_steps: int
    updates: int
    wall_s: float
    stopped: str
    best: dict
    rows: list


class Trainer:
    """One run: env batch, replay, learner, logging (see the module docstring)."""

    def __init__(self, config: RunConfig, out: str | Path, progress: bool = True):
        self.config, self.out, self.progress = config, Path(out), progress
        tc, lc = config.train, config.learner
        torch.set_num_threads(tc.threads)
        check(not tc.device.startswith("cuda") or torch.cuda.is_available(),
              f"train device={tc.device!r}: this torch build sees no CUDA GPU (use device=cpu)")
        self.dataset, self.train_ds, self.train_ids, self.val_ids = training_data(config)
        env_cfg = EnvConfig(n_agents=tc.n_agents, max_steps=tc.max_steps, sensor=SensorConfig.named(tc.sensor),
                            observe_found_count=tc.observe_found_count, faults=resolve_profile(tc.faults)[1])
        self.env_cfg = env_cfg
        streams = Streams(config.seed)
        self.rng = {name: streams.generator(name)
                    for name in ("starts", "noise", "exploration", "replay", "maps", "injection")}
        self.noisy = np.zeros(tc.n_envs, dtype=bool)  # the episodes under noise injection (noisy_share)
        # the realistic sensor's floor and misses only: the run's own sensor has drawn the noise
        self.injected = replace(SensorConfig.named("realistic"), noise_low=0.0, noise_high=0.0)
        self.map_seed = int(self.rng["maps"].integers(2**31)) if tc.fresh_maps else None
        self.core = self.new_core()
        self.task = TaskInfo.from_core(self.core)
        columns = columns_of(lc.__dict__, tc.n_agents, tc.observe_found_count)
        self.n_features = len(columns)
        self.learner = QLearner(lc, tc.n_agents, self.n_features, seed=config.seed, device=tc.device, columns=columns)
        if tc.init_from:
            self.learner.start_from(tc.init_from, columns)
        # with overlap the actor acts with its own copy while the learner updates the online network
        self.acting_net = copy.deepcopy(self.learner.online) if tc.overlap else self.learner.online
        self.collector = ThreadPoolExecutor(1, thread_name_prefix="collector") if tc.overlap else None
        self.pending: RolloutBatch | None = None  # overlap: the rollout collected, not yet learned
        self.actor = QPolicy.of(self.acting_net, self.task, lc.__dict__, tc.observe_found_count, epsilon=1.0,
                                rng=self.rng["exploration"], explore_repeat=tc.explore_repeat)
        self.rollout = RolloutBuffer() if tc.experience == "rollout" else None
        self.teacher = self.teacher_memory = None  # DAgger: labels the first dagger_rows rows
        if tc.dagger_rows:
            self.teacher = make_policy(tc.demo_teacher, self.task, Streams(config.seed).generator("policy"))
            self.teacher_memory = self.teacher.initial_state(tc.dagger_rows)
        self.teacher_restart = False
        self.demo_set = None  # demonstrations, prepared when the run starts
        self.replay = None
        if tc.experience == "replay":
            capacity = max(lc.burn_in + lc.seq_len + 1, tc.replay_size // tc.n_envs)
            self.replay = SequenceReplay(tc.n_envs, capacity, tc.n_agents, self.n_features)
        self.val_suite = validation_suite(self.dataset, self.val_ids, config) if tc.val_every else None
        # loop state
        self.env_state = self.core.reset(tc.n_envs, self.rng["starts"])
        self.episodes = 0
        self.reset_rows(np.ones(tc.n_envs, dtype=bool))
        self.memory = self.actor.initial_state(tc.n_envs)
        self.episode_start = np.ones(tc.n_envs, dtype=bool)
        self.ep_return = np.zeros(tc.n_envs)
        self.episodes = self.env_steps = self.iterations = self.rollouts = 0
        self.update_credit = 0.0
        self.next_val = tc.val_every
        self.best = {"score": None, "success_rate": None, "steps_mean": None, "updates": None}
        self.bad_vals = 0
        self.rows: list[dict] = []
        self.recent = deque(maxlen=100)  # (return, steps, success) of recent episodes
        self.window: list = []  # episodes finished since the last row
        self.losses: list = []
        self.wall_before = 0.0  # wall time of earlier sessions of this run

    # ---------------------------------------------------------------- collection and updates

    def epsilon(self) -> float:
        tc = self.config.train
        return epsilon_at(self.episodes, tc.explore_episodes, tc.eps_max, tc.eps_min, tc.eps_decay)

    def new_core(self) -> PlumeCore:
        """The env core: on the training maps, or on the fresh pool of ``map_seed`` (fresh_maps)."""
        tc = self.config.train
        if not tc.fresh_maps:
            return PlumeCore(self.train_ds, self.env_cfg)
        return PlumeCore(fresh_maps(self.dataset, tc.fresh_maps, self.map_seed), self.env_cfg)

    def iterate(self) -> None:
        """One loop iteration: a joint step and its updates (replay), or a rollout's updates.
        With ``overlap`` the next rollout is collected in the collector thread meanwhile, by the
        acting copy of the network, which is synced to the online one before it starts."""
        tc = self.config.train
        if self.replay is not None:
            self.collect()
            self.learn()
            if tc.fresh_maps and (self.iterations + 1) % tc.fresh_every == 0:
                self.new_map_pool()
        elif not tc.overlap:
            self.learn_rollout(self.collect_rollout())
        else:
            if self.pending is None:  # the run's first rollout
                self.pending = self.collect_rollout()
            self.acting_net.load_state_dict(self.learner.online.state_dict())
            ahead = self.collector.submit(self.collect_rollout)
            try:
                self.learn_rollout(self.pending)
            finally:  # the collector finishes before anything else reads the loop state
                self.pending = ahead.result()

    def collect_rollout(self) -> RolloutBatch:
        """``rollout_len`` joint steps of every row, as one batch with the bootstrap inputs of
        the state it stopped in; the fresh map pool is renewed every ``fresh_every`` rollouts."""
        tc, actor = self.config.train, self.actor
        self.rollout.begin(self.memory.h, self.memory.c)
        for _ in range(tc.rollout_len):
            self.collect()
        state = self.env_state
        feats, masks = actor.inputs(self.core.observation(state), self.memory, self.episode_start, state)
        last_q = actor.q_values(feats, masks, self.memory, self.episode_start)
        prev = np.where(self.episode_start[:, None], NO_ACTION, self.memory.prev_action)
        batch = self.rollout.batch(feats, prev, self.episode_start, last_q, masks)
        self.rollouts += 1
        if tc.fresh_maps and self.rollouts % tc.fresh_every == 0:
            self.new_map_pool()
        return batch

    def collect(self) -> None:
        """One joint step of every env row into the replay or the rollout; autoreset."""
        core, state, actor = self.core, self.env_state, self.actor
        obs = core.observation(state)
        feats, masks = actor.inputs(obs, self.memory, self.episode_start, state)
        prev = np.where(self.episode_start[:, None], NO_ACTION, self.memory.prev_action)
        t_in = state.steps.copy()
        actor.epsilon = self.epsilon()
        labels = self.teacher_labels(obs, state) if self.teacher is not None else None
        actions, q, self.memory = actor.act_features(feats, masks, self.memory, self.episode_start, obs, with_q=True)
        sense = self.sensed if self.config.train.noisy_share else None
        reward, terminated, truncated = core.step(state, actor.frame.to_world(actions), self.rng["noise"], sense=sense)
        end = terminated | truncated
        next_obs = core.observation(state)
        train_reward = reward + self.shaping(obs, next_obs, terminated) if self.config.train.shaping else reward
        if self.replay is not None:
            next_feats, next_masks = actor.inputs(next_obs, self.memory, np.zeros(len(end), dtype=bool), state)
            self.replay.add(feats, prev, actions, train_reward, terminated, end, next_feats, next_masks, t_in)
        else:
            end_q = np.zeros_like(q)
            if truncated.any():  # bootstrap from the real last state, which the autoreset replaces
                rows = np.flatnonzero(truncated)
                memory = actor.select_rows(self.memory, rows)
                last_feats, last_masks = actor.inputs(next_obs[rows], memory, np.zeros(len(rows), dtype=bool),
                                                      _rows_of(state, rows))
                end_q[rows] = actor.q_values(last_feats, last_masks, memory)
            self.rollout.add(feats, prev, self.episode_start, actions, train_reward, terminated, end, q, masks,
                             end_q, labels)
        self.ep_return += reward
        for i in np.flatnonzero(end):
            record = (float(self.ep_return[i]), int(state.steps[i]), bool(terminated[i]))
            self.recent.append(record)
            self.window.append(record)
        self.episodes += int(end.sum())
        self.env_steps += len(end)
        self.ep_return[end] = 0.0
        self.reset_rows(end)
        self.episode_start = end

    def teacher_labels(self, obs: np.ndarray, state) -> np.ndarray:
        """(E, N) the teacher's moves in the learner's frame for the first dagger_rows rows, fed
        the observations of the episodes the learner plays; -1 in every other row."""
        k = self.config.train.dagger_rows
        rows = np.arange(k)
        start = self.episode_start[:k] | self.teacher_restart  # a resumed run's teacher starts afresh
        moves, self.teacher_memory = self.teacher.act(obs[:k], self.teacher_memory, start, _rows_of(state, rows))
        self.teacher_restart = False
        labels = np.full((len(obs), self.config.train.n_agents), -1, dtype=np.int64)
        labels[:k] = self.actor.frame.to_frame(np.asarray(moves, dtype=np.int64))
        return labels

    def shaping(self, obs: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray) -> np.ndarray:
        """gamma Phi(o') - Phi(o), Phi = shaping x the swarm's best fine log reading (features.py,
        -1 .. 1), Phi = 0 after the last source (Ng et al. 1999: the optimal policy is unchanged)."""
        tc, lc = self.config.train, self.config.learner
        def phi(o):
            return tc.shaping * best_fine_reading(o, tc.n_agents)
        return lc.gamma * np.where(terminated, 0.0, phi(next_obs)) - phi(obs)

    def sensed(self, state, rows: np.ndarray | None = None) -> np.ndarray:
        """Readings (E, N) for the core's ``sense`` hook under noise injection: the run's sensor at
        ``rows`` (all by default; the others keep theirs), then for the injected episodes the
        realistic sensor's floor (a share of the map's maximum) and missed readings."""
        core, out = self.core, state.readings.copy()
        rows = np.arange(len(out)) if rows is None else np.flatnonzero(rows)
        fresh = core.read(state, rows, self.rng["noise"])
        noisy = self.noisy[rows]
        if noisy.any():  # the shared sensor code: floor (relative to each map's maximum), then misses
            hit = rows[noisy]
            fresh[noisy] = self.injected.read(fresh[noisy], state.noise_k[hit], core.field_max[state.map_index[hit]],
                                              self.rng["injection"])
        out[rows] = fresh
        return out

    def reset_rows(self, rows: np.ndarray) -> None:
        """New episodes in ``rows``: uniform starts, or curriculum starts near a source; with
        noise injection each new episode is drawn noisy or not."""
        tc, core, rng = self.config.train, self.core, self.rng["starts"]
        n = int(rows.sum())
        sense = None
        if tc.noisy_share and n:
            self.noisy[rows] = self.rng["injection"].random(n) < tc.noisy_share
            sense = (lambda state: self.sensed(state, rows))
        if not tc.start_curriculum or n == 0:
            core.reset_where(self.env_state, rows, rng, sense=sense)
            return
        grid = core.grid_shape
        maps = rng.integers(len(core.map_ids), size=n)
        flat = rng.integers(core.n_cells, size=(n, tc.n_agents))
        starts = np.stack(np.unravel_index(flat, tuple(grid)), axis=-1)
        radius = 1 + (grid.max() - 1) * min(1.0, self.episodes / tc.start_curriculum)
        pick = rng.integers(core.n_sources, size=(n, tc.n_agents))
        offset = np.rint(rng.uniform(-radius, radius, size=(n, tc.n_agents, 3))).astype(np.int64)
        near = np.clip(core.source_cells[maps[:, None], pick] + offset, 0, grid - 1)
        use = (rng.random(n) < tc.curriculum_share) & (self.episodes < tc.start_curriculum)
        starts = np.where(use[:, None, None], near, starts)
        core.reset_where(self.env_state, rows, rng, map_index=maps, starts=starts, sense=sense)

    def learn(self) -> None:
        """The updates due after this step (none during the T_init exploration episodes)."""
        tc, lc = self.config.train, self.config.learner
        if self.episodes < tc.explore_episodes or self.replay.filled < 2:
            return
        self.update_credit += tc.updates_per_step
        while self.update_credit >= 1.0:
            self.update_credit -= 1.0
            batch = self.replay.sample(lc.batch_size, lc.seq_len, lc.burn_in, self.rng["replay"])
            self.losses.append(self.learner.update(batch))

    def learn_rollout(self, batch: RolloutBatch) -> None:
        """``epochs`` passes of ``minibatches`` updates on a collected rollout."""
        tc = self.config.train
        rng = self.rng["replay"]
        for _ in range(tc.epochs):
            order = torch.from_numpy(rng.permutation(tc.n_envs))
            for idx in torch.tensor_split(order, tc.minibatches):
                demos = self.demo_set.sample(tc.demo_batch, rng) if self.demo_set is not None else None
                self.losses.append(self.learner.update_rollout(batch.rows(idx), demos))

    def prepare_demonstrations(self) -> float:
        """The teacher's episodes (demos.npz in the run folder, collected on first use); returns the
        seconds spent collecting, which count as training time."""
        tc = self.config.train
        if not tc.demo_episodes or self.demo_set is not None:
            return 0.0
        path = self.out / "demos.npz"
        if path.exists():  # a resumed run: its collection time is in the run's earlier wall time
            self.demo_set = DemoSet(Demonstrations.load(path), self.actor)
            return 0.0
        start = time.perf_counter()
        rng = Streams(self.config.seed).generator("policy")
        core = PlumeCore(fresh_maps(self.dataset, tc.fresh_maps, int(rng.integers(2**31))), self.env_cfg) \
            if tc.fresh_maps else self.core
        teacher = make_policy(tc.demo_teacher, TaskInfo.from_core(core), rng)
        with progress_bar(tc.demo_episodes, desc=f"demonstrations ({tc.demo_teacher})", unit="ep",
                          enabled=self.progress) as bar:
            demos = collect_demonstrations(core, teacher, tc.demo_episodes, tc.demo_max_steps, rng,
                                           progress=bar.update)
        demos.save(path)
        self.demo_set = DemoSet(demos, self.actor)
        return time.perf_counter() - start

    def new_map_pool(self) -> None:
        """Renew the fresh map pool; the episodes in flight are cut (their last rollout step was
        bootstrapped) and every row starts anew on the new maps."""
        self.map_seed = int(self.rng["maps"].integers(2**31))
        self.core = self.new_core()
        everything = np.ones(self.config.train.n_envs, dtype=bool)
        self.ep_return[:] = 0.0
        self.reset_rows(everything)
        self.episode_start = everything

    # ---------------------------------------------------------------- validation and logging

    def validate(self) -> dict:
        from plumetrace.evaluation.runner import run_suite

        lc = self.config.learner
        policy = QPolicy.of(self.learner.policy_network, self.task, lc.__dict__, self.config.train.observe_found_count)
        res = run_suite(policy, self.val_suite, self.dataset, batch_size=self.val_suite.n_episodes,
                        progress=False, name="val")
        val = {"val/success_rate": float(res.success.mean()), "val/steps_mean": float(res.steps.mean()),
               "val/reward_mean": float(res.reward.mean()), "val/found_mean": float(res.found.mean())}
        score = (val["val/success_rate"], -val["val/steps_mean"])
        if self.best["score"] is None or score > tuple(self.best["score"]):
            self.best = {"score": list(score), "success_rate": val["val/success_rate"],
                         "steps_mean": val["val/steps_mean"], "updates": self.learner.n_updates,
                         "episodes": self.episodes}
            self.save_model(self.out / "best.pt", val)
            self.bad_vals = 0
        else:
            self.bad_vals += 1
        val["val/best_success_rate"] = self.best["success_rate"]
        val["val/best_steps_mean"] = self.best["steps_mean"]
        return val

    def row(self, wall: float, extra: dict | None = None) -> dict:
        row = {"episodes": self.episodes, "env_steps": self.env_steps, "updates": self.learner.n_updates,
               "wall_s": round(wall, 3), "train/epsilon": self.epsilon()}
        if self.window:
            arr = np.array(self.window, dtype=np.float64)
            row.update({"train/episode_return": arr[:, 0].mean(), "train/steps": arr[:, 1].mean(),
                        "train/success": arr[:, 2].mean()})
        if self.losses:
            for key in ("loss", "q_mean", "td_abs", "demo_margin", "demo_agree"):
                if key in self.losses[0]:
                    row[f"train/{key}"] = float(np.mean([m[key] for m in self.losses]))
        row.update(extra or {})
        self.window, self.losses = [], []
        return row

    def save_model(self, path: Path, val: dict | None = None) -> None:
        cfg = self.config
        save_model(path, self.learner.policy_network.state_dict(), cfg.learner.__dict__, cfg.train.n_agents,
                   self.n_features, cfg.train.observe_found_count, self.task.grid_shape,
                   extra={"config": json.dumps(cfg.to_dict()), "updates": self.learner.n_updates,
                          "episodes": self.episodes, "val": json.dumps(val or {})})

    # ---------------------------------------------------------------- checkpoints

    def state_dict(self, wall: float) -> dict:
        s = self.env_state
        return {"config": self.config.to_dict(), "learner": self.learner.state_dict(),
                "replay": None if self.replay is None else self.replay.state_dict(),
                "env": {f.name: getattr(s, f.name) for f in fields(s) if getattr(s, f.name) is not None},  # faults too
                "memory": {"h": self.memory.h, "c": self.memory.c, "prev_action": self.memory.prev_action,
                           "hold": self.memory.hold, "prev_obs": self.memory.prev_obs,
                           "visited": self.memory.visited},
                "rng": {k: g.bit_generator.state for k, g in self.rng.items()},
                "loop": {"episode_start": self.episode_start, "ep_return": self.ep_return,
                         "episodes": self.episodes, "env_steps": self.env_steps, "iterations": self.iterations,
                         "update_credit": self.update_credit, "next_val": self.next_val, "best": self.best,
                         "map_seed": self.map_seed,
                         "bad_vals": self.bad_vals, "recent": list(self.recent), "window": self.window,
                         "losses": self.losses, "wall": wall, "rollouts": self.rollouts, "noisy": self.noisy},
                "pending": None if self.pending is None else self.pending.__dict__,
                "rows": self.rows}

    def load_state_dict(self, data: dict) -> None:
        self.learner.load_state_dict(data["learner"])
        if self.replay is not None:
            self.replay.load_state_dict(data["replay"])
        self.map_seed = data["loop"].get("map_seed")
        if self.map_seed is not None:
            self.core = self.new_core()
        for k, v in data["env"].items():
            setattr(self.env_state, k, np.array(v))
        m = data["memory"]
        self.memory.h, self.memory.c, self.memory.prev_action = m["h"], m["c"], np.array(m["prev_action"])
        self.memory.hold = np.array(m["hold"])
        self.memory.prev_obs = None if m["prev_obs"] is None else np.array(m["prev_obs"])
        self.memory.visited = None if m.get("visited") is None else np.array(m["visited"])
        for k, st in data["rng"].items():
            self.rng[k].bit_generator.state = st
        loop = data["loop"]
        self.episode_start, self.ep_return = np.array(loop["episode_start"]), np.array(loop["ep_return"])
        self.noisy = np.array(loop.get("noisy", self.noisy))
        for key in ("episodes", "env_steps", "iterations", "update_credit", "next_val", "best", "bad_vals",
                    "window", "losses"):
            setattr(self, key, loop[key])
        self.rollouts = int(loop.get("rollouts", loop["iterations"]))  # older checkpoints: one rollout an iteration
        self.pending = None if data.get("pending") is None else RolloutBatch(**data["pending"])
        self.teacher_restart = True  # the teacher's beliefs are not in the checkpoint
        self.recent = deque(loop["recent"], maxlen=100)
        self.wall_before = float(loop["wall"])
        self.rows = list(data["rows"])

    # ---------------------------------------------------------------- the loop

    def run(self, stop_after_updates: int | None = None) -> TrainResult:
        """Train until the episode budget, a stop condition or ``stop_after_updates`` updates."""
        tc = self.config.train
        self.out.mkdir(parents=True, exist_ok=True)
        write_text(self.out / "config.toml",
                     dumps_toml(self.config.to_dict()))
        self.wall_before += self.prepare_demonstrations()
        writer = _tensorboard(self.out, purge_step=self.env_steps)
        start, stopped = time.perf_counter(), ""
        last = (start, self.env_steps, self.learner.n_updates)
        interrupted = _InterruptFlag()
        timed = bool(tc.time_limit_s)  # the bar follows the budget that will stop the run
        total, done = (int(tc.time_limit_s), lambda: int(min(self.wall_before + time.perf_counter() - start,
                                                                 tc.time_limit_s))) if timed else \
            (tc.episodes, lambda: min(self.episodes, tc.episodes))
        with interrupted, progress_bar(total, desc=f"train {self.config.algo}", unit="s" if timed else "ep",
                                       enabled=self.progress, initial=done()) as bar:
            while True:
                before = done()
                self.iterate()
                self.iterations += 1
                bar.update(done() - before)
                wall = self.wall_before + time.perf_counter() - start
                extra = {}
                if self.val_suite is not None and self.learner.n_updates >= self.next_val:
                    self.next_val += tc.val_every
                    extra = self.validate()
                stopped = self._stop_reason(wall, extra, stop_after_updates, interrupted.hit)
                final = stopped and stopped not in PAUSES
                if self.iterations % tc.log_every == 0 or extra or final:
                    now = time.perf_counter()
                    dt = max(now - last[0], 1e-9)
                    extra["train/env_steps_per_s"] = (self.env_steps - last[1]) * 1.0 / dt
                    extra["train/updates_per_s"] = (self.learner.n_updates - last[2]) / dt
                    last = (now, self.env_steps, self.learner.n_updates)
                    self._write_row(self.row(wall, extra), writer)
                    bar.set_postfix(ep=self.episodes, eps=f"{self.epsilon():.3f}", succ=f"{self._recent_success():.2f}",
                                    val=_fmt(self.best["success_rate"]),
                                    sps=f"{extra['train/env_steps_per_s']:.0f}")
                if stopped or self.iterations % tc.checkpoint_every == 0:
                    save_checkpoint(self.out / "checkpoint.pt", self.state_dict(wall))
                if stopped:
                    break
        writer.close()
        if self.collector is not None:
            self.collector.shutdown()
        self.finish(stopped, wall)
        return TrainResult(self.out, self.episodes, self.env_steps, self.learner.n_updates, wall, stopped,
                           self.best, self.rows)

    def _stop_reason(self, wall, val, stop_after_updates, interrupted) -> str:
        tc = self.config.train
        if interrupted:
            return "interrupted"
        if stop_after_updates is not None and self.learner.n_updates >= stop_after_updates:
            return "stop_after_updates"
        if self.episodes >= tc.episodes:
            return "episodes"
        if tc.time_limit_s and wall >= tc.time_limit_s:
            return "time_limit"
        if tc.max_updates and self.learner.n_updates >= tc.max_updates:
            return "max_updates"
        if val and tc.stop_at_target and val["val/success_rate"] >= tc.target_success \
                and val["val/steps_mean"] <= tc.target_steps:
            return "target"
        if val and tc.patience and self.bad_vals >= tc.patience:
            return "patience"
        return ""

    def _recent_success(self) -> float:
        return float(np.mean([r[2] for r in self.recent])) if self.recent else 0.0

    def _write_row(self, row: dict, writer) -> None:
        self.rows.append(row)
        path = self.out / "metrics.csv"
        new = not path.exists() or len(self.rows) == 1
        buffer = io.StringIO()  # the row goes out in one write: a kill leaves a whole row or none
        w = csv.DictWriter(buffer, fieldnames=COLUMNS, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow({k: _csv(row.get(k)) for k in COLUMNS})
        with open(path, "w" if new else "a", newline="") as f:
            f.write(buffer.getvalue())
            f.flush()
        if writer is not None:
            for k, v in row.items():
                if "/" in k and v is not None and not (isinstance(v, float) and math.isnan(v)):
                    writer.add_scalar(k, v, self.env_steps)

    def rewrite_metrics(self) -> None:
        """metrics.csv exactly as the rows held (used on resume, after a crash left extra rows)."""
        def write(tmp):
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
                w.writeheader()
                for row in self.rows:
                    w.writerow({k: _csv(row.get(k)) for k in COLUMNS})
        atomic_write(self.out / "metrics.csv", write)

    def finish(self, stopped: str, wall: float) -> None:
        """final.pt, the learning curve and summary.json."""
        self.save_model(self.out / "final.pt")
        if self.val_suite is None or self.best["updates"] is None:
            self.save_model(self.out / "best.pt")
        summary = {"algo": self.config.algo, "preset": self.config.preset, "seed": self.config.seed,
                   "stopped": stopped, "episodes": self.episodes, "env_steps": self.env_steps,
                   "updates": self.learner.n_updates, "wall_s": wall, "best": self.best,
                   "threads": self.config.train.threads}
        write_text(self.out / "summary.json",
                     json.dumps(summary, indent=2))
        try:
            from plumetrace.reports.curves import learning_curve
            learning_curve(self.rows, self.out / "learning_curve.png", title=f"{self.config.algo} ({self.config.preset})")
        except Exception as exc:  # noqa: BLE001 - a figure must never lose a finished run
            print(f"plumetrace: learning curve not written ({type(exc).__name__}: {exc})")


RESUME_CHANGES = ("episodes", "time_limit_s", "max_updates", "patience", "stop_at_target", "target_success", "target_steps",
                  "log_every", "checkpoint_every", "threads", "device", "val_every")
"""Train settings a resumed run may change; everything else would not fit its checkpoint."""


def train(config: RunConfig, out, progress: bool = True, stop_after_updates: int | None = None) -> TrainResult:
    """Start a fresh run in ``out`` (an existing run there is replaced, once the new one is set up)."""
    out = Path(out)
    trainer = Trainer(config, out, progress)  # every setting and file checked before the disk is touched
    with run_lock(out):
        for name in ("metrics.csv", "checkpoint.pt", "best.pt", "final.pt", "demos.npz"):
            (out / name).unlink(missing_ok=True)
        for old in out.glob("events.out.tfevents.*"):
            old.unlink()
        return trainer.run(stop_after_updates)


def resume(out, progress: bool = True, overrides=(), stop_after_updates: int | None = None) -> TrainResult:
    """Continue the run in ``out`` from its checkpoint (``overrides`` of RESUME_CHANGES change its config)."""
    out = Path(out)
    data = load_checkpoint(out / "checkpoint.pt")
    config = from_file_dict(data["config"])
    if overrides:
        from plumetrace.learning.config import apply_override
        tables = {"learner": config.learner.__dict__.copy(), "train": config.train.__dict__.copy()}
        for item in overrides:
            apply_override(tables, item)
        changed = [f"{t}.{k}" for t in tables for k, v in tables[t].items()
                   if v != getattr(getattr(config, t), k) and not (t == "train" and k in RESUME_CHANGES)]
        check(not changed, f"train --resume cannot change {', '.join(changed)} (the checkpoint was made with "
                           f"other values); a resumed run may change train.{', train.'.join(RESUME_CHANGES)}")
        config = from_file_dict({**config.to_dict(), **tables})
    trainer = Trainer(config, out, progress)
    with run_lock(out):
        trainer.load_state_dict(data)
        trainer.rewrite_metrics()
        return trainer.run(stop_after_updates)


class run_lock:
    """An exclusive lock on a run folder (``.lock``, flock'ed): a second process that trains into
    the same folder stops at once with a one-line error. The OS drops the lock when a process
    dies, so a killed run leaves no stale lock."""

    def __init__(self, out: Path):
        self.out, self.handle = Path(out), None

    def __enter__(self):
        import fcntl

        check(not self.out.exists() or self.out.is_dir(), f"run folder {str(self.out)!r} is a file")
        self.out.mkdir(parents=True, exist_ok=True)
        self.handle = open(self.out / ".lock", "a+")
        try:
            fcntl.flock(self.handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.handle.close()
            raise PlumetraceError(f"run folder {str(self.out)!r} is in use by another training process "
                                  "(wait for it, or train into another --out)") from None
        return self

    def __exit__(self, *exc):
        self.handle.close()  # closing releases the flock
        return False


def load_run_config(out) -> RunConfig:
    return from_file_dict(load_toml(Path(out) / "config.toml"))


# ----------------------------------------------------------------------------- helpers

def best_fine_reading(obs: np.ndarray, n_agents: int) -> np.ndarray:
    """(E,) the swarm's highest reading on the features' fine scale (-1 for zero .. 1)."""
    return fine_readings(obs[:, : n_agents * OBS_PER_AGENT:OBS_PER_AGENT]).max(axis=1)


def _rows_of(state, rows: np.ndarray):
    """A view of the env state's found sets for ``rows`` (what QPolicy.inputs reads)."""
    from types import SimpleNamespace

    return SimpleNamespace(found=state.found[rows])


class _InterruptFlag:
    """Turn Ctrl-C into a flag the loop checks at its boundary (then it checkpoints and stops)."""

    def __init__(self):
        self.hit = False
        self._old = None

    def __enter__(self):
        try:
            self._old = signal.signal(signal.SIGINT, self._handle)
        except ValueError:  # not the main thread
            self._old = None
        return self

    def _handle(self, *_):
        self.hit = True

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


def _tensorboard(out: Path, purge_step: int):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is a dependency; a broken install must not stop training
        return None
    return SummaryWriter(log_dir=str(out), purge_step=purge_step if purge_step else None)


def _csv(value):
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.2f}"

