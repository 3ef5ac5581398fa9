"""The training loop: collect -> learn -> validate -> log, until a budget or a stop.

    result = train(run_config("addrqn", "fast"), out="runs/addrqn-fast")

The E parallel episodes act epsilon-greedily (each agent on its own Q-values), the joint action
steps the batched PlumeCore, finished rows restart at once. How the experience reaches the
update is ``train.experience`` (training/collectors.py): "replay" (Algorithm 1; one loop
iteration is one joint step) or "rollout" (in the manner of PQN; one iteration is one rollout).

Epsilon decays with Eq. (e-decay) in finished episodes, and every ``val_every`` updates the greedy
policy plays a fixed validation suite from the dataset's training maps; the best model so far is
kept as ``best.pt`` (model selection never sees the test split). With ``fresh_maps`` the episodes
run on pools of maps drawn fresh from the dataset's generator (never a test-split map), renewed
every ``fresh_every`` iterations.

Everything that changes while the run trains is one LoopState (training/state.py), checkpointed
whole with the learner and the replay buffer. Stopping (Ctrl-C, time limit, early stop) writes a
checkpoint at a loop boundary, so a resumed run continues exactly as an uninterrupted one. The
run folder's files: training/run_folder.py.
"""

from __future__ import annotations

import json
import signal
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from plumetrace.envs.core import N_ACTIONS
from plumetrace.errors import PlumetraceError, check
from plumetrace.evaluation.runner import run_suite
from plumetrace.learning.checkpoint import fit_error, save_model
from plumetrace.learning.frame import WindFrame
from plumetrace.learning.policy import QPolicy
from plumetrace.learning.qlearner import QLearner, learner_features
from plumetrace.progress import progress_bar
from plumetrace.seeding import Streams
from plumetrace.training.collectors import COLLECTORS
from plumetrace.training.config import (
    RESUME_CHANGES,
    RunConfig,
    apply_override,
    check_run_size,
    from_file_dict,
    load_run_config,
)
from plumetrace.training.data import training_data, validation_suite
from plumetrace.training.episodes import EpisodeBatch
from plumetrace.training.run_folder import TIMING_COLUMNS, RunFolder
from plumetrace.training.state import LoopState, restore, to_data

__all__ = ["PAUSES", "TIMING_COLUMNS", "TrainResult", "Trainer", "load_run_config", "resume", "train"]

PAUSES = ("interrupted", "stop_after_updates")
"""Stops that a resume continues seamlessly (no metrics row is cut short at them)."""
STREAMS = ("starts", "noise", "exploration", "replay", "maps", "injection")
"""The run's named random streams (seeding.Streams of the run's seed)."""


@dataclass
class TrainResult:
    """What a finished (or stopped) run reports."""

    out: Path
    """The run folder."""
    episodes: int
    """Episodes finished."""
    env_steps: int
    """Single-episode steps taken."""
    updates: int
    """Gradient updates made."""
    wall_s: float
    """Wall seconds of training, summed over the run's resumes."""
    stopped: str
    """Why it stopped: episodes, time_limit, max_updates, target, patience, or a pause (PAUSES)."""
    best: dict
    """The best validation: success_rate, steps_mean, updates, ... (None values without one)."""
    rows: list
    """Every metrics row."""


class Trainer:
    """One run's parts: maps, episodes, learner, collector, validation suite and loop state."""

    def __init__(self, config: RunConfig, out: str | Path, progress: bool = True):
        tc, lc = config.train, config.learner
        self.config, self.folder, self.progress = config, RunFolder(out), progress
        torch.set_num_threads(tc.threads)
        check(
            not tc.device.startswith("cuda") or torch.cuda.is_available(),
            f"train device={tc.device!r}: this torch build sees no CUDA GPU (use device=cpu)",
        )
        self.data = training_data(config)
        streams = Streams(config.seed)
        rng = {name: streams.generator(name) for name in STREAMS}
        map_seed = int(rng["maps"].integers(2**31)) if tc.fresh_maps else None
        self.features = learner_features(lc, tc.observe_found_count)
        columns = self.features.names(tc.n_agents)
        self.n_features = len(columns)
        check_run_size(config, self.n_features, self.data.dataset.grid.n_cells)  # before any array is made
        check(
            not lc.source_head or tc.experience == "rollout",
            'learner source_head > 0 needs train.experience="rollout" (the replay path has no source targets)',
        )
        frame = WindFrame(self.data.dataset.config.wind_direction, self.data.dataset.grid.shape, lc.wind_frame)
        self.n_actions = N_ACTIONS + int(tc.task == "declare")  # DECLARE in the declare task
        self.learner = QLearner(
            lc,
            tc.n_agents,
            self.n_features,
            config.seed,
            tc.device,
            columns,
            grid_shape=frame.grid_shape,
            n_actions=self.n_actions,
        )
        if tc.init_from:
            self.learner.start_from(tc.init_from, columns, declare_q=-lc.reward_scale * tc.miss_penalty)
        self.episodes = EpisodeBatch(
            config, self.data, self.learner.online, self.features, rng["exploration"], map_seed
        )
        core, self.task = self.episodes.core, self.episodes.task
        self.collector = COLLECTORS[tc.experience](config, self.episodes, self.learner, self.n_features)
        self.val_suite = validation_suite(self.data, config) if tc.val_every else None
        env = core.reset(tc.n_envs, rng["starts"])
        everything = np.ones(tc.n_envs, dtype=bool)
        self.state = LoopState(
            env=env,
            memory=self.episodes.actor.initial_state(tc.n_envs),
            rng=rng,
            episode_start=everything,
            ep_return=np.zeros(tc.n_envs),
            noisy=np.zeros(tc.n_envs, dtype=bool),
            map_seed=map_seed,
            next_val=tc.val_every,
        )
        self.episodes.restart(self.state, everything)

    # ---------------------------------------------------------------- checkpoints

    def checkpoint(self, wall: float) -> dict:
        """The run as checkpoint data: config, learner, replay buffer and the loop state, whose
        wall time so far is carried into the resumed run."""
        return {
            "config": self.config.to_dict(),
            "learner": to_data(self.learner.state_dict()),
            "replay": self.collector.state_dict(),
            "loop": to_data(replace(self.state, wall=wall)),
        }

    def load_checkpoint(self, data: dict) -> None:
        """Continue from ``checkpoint()``'s data (of a run with this config)."""
        for key in ("learner", "replay", "loop"):
            check(key in data, f"the checkpoint has no {key!r}")
        state = restore(self.state, data["loop"], "the checkpoint's loop state")
        check(
            state.map_seed is None or (type(state.map_seed) is int and state.map_seed >= 0),
            "the checkpoint's loop state.map_seed must be an integer >= 0 or None",
        )
        if state.map_seed is not None:  # the fresh pool it ran on, drawn again
            self.episodes.use_maps(state.map_seed)
        self.state = state
        self.collector.load_state_dict(data["replay"])
        try:
            self.learner.load_state_dict(data["learner"])
        except (KeyError, RuntimeError, ValueError, TypeError) as exc:
            if isinstance(exc, PlumetraceError):
                raise
            raise PlumetraceError(f"the checkpoint's learner does not fit this run ({fit_error(exc)})") from None

    # ---------------------------------------------------------------- the loop

    def run(self, stop_after_updates: int | None = None) -> TrainResult:
        """Train until the episode budget, a stop condition or ``stop_after_updates`` updates."""
        tc, state, folder = self.config.train, self.state, self.folder
        folder.write_config(self.config.to_dict())
        folder.open_tensorboard(purge_step=state.env_steps)
        start, interrupted = time.perf_counter(), _InterruptFlag()
        speed = _Speed(start, state.env_steps, self.learner.n_updates)
        bar_total, bar_done = self._budget(start)
        with (
            interrupted,
            progress_bar(
                bar_total,
                desc=f"train {self.config.algo}",
                unit="s" if tc.time_limit_s else "ep",
                enabled=self.progress,
                initial=bar_done(),
            ) as bar,
        ):
            while True:
                before = bar_done()
                experience = self.collector.collect(state)
                state.losses += self.collector.learn(state, experience)
                if tc.fresh_maps and (state.iterations + 1) % tc.fresh_every == 0:
                    self.episodes.new_map_pool(state)
                state.iterations += 1
                bar.update(bar_done() - before)
                wall = state.wall + time.perf_counter() - start
                val = self.validate() if self.val_suite is not None and self.learner.n_updates >= state.next_val else {}
                stopped = self._stop_reason(wall, val, stop_after_updates, interrupted.hit)
                if state.iterations % tc.log_every == 0 or val or (stopped and stopped not in PAUSES):
                    row = self.row(wall, {**val, **speed.since(state.env_steps, self.learner.n_updates)})
                    bar.set_postfix(
                        ep=state.episodes,
                        eps=f"{self.episodes.epsilon(state):.3f}",
                        succ=f"{_recent_success(state):.2f}",
                        val=_fmt(state.best["success_rate"]),
                        sps=f"{row['train/env_steps_per_s']:.0f}",
                    )
                if stopped or state.iterations % tc.checkpoint_every == 0:
                    folder.save_checkpoint(self.checkpoint(wall))
                if stopped:
                    break
        self.finish(stopped, wall)
        return TrainResult(
            folder.out, state.episodes, state.env_steps, self.learner.n_updates, wall, stopped, state.best, state.rows
        )

    def _budget(self, start: float):
        """The progress bar's total and a function of what is done: seconds with a time limit, else episodes."""
        tc, state = self.config.train, self.state
        if tc.time_limit_s:
            return int(tc.time_limit_s), lambda: int(min(state.wall + time.perf_counter() - start, tc.time_limit_s))
        return tc.episodes, lambda: min(state.episodes, tc.episodes)

    def _stop_reason(self, wall: float, val: dict, stop_after_updates: int | None, interrupted: bool) -> str:
        tc, updates = self.config.train, self.learner.n_updates
        reasons = (
            ("interrupted", interrupted),
            ("stop_after_updates", stop_after_updates is not None and updates >= stop_after_updates),
            ("episodes", self.state.episodes >= tc.episodes),
            ("time_limit", bool(tc.time_limit_s) and wall >= tc.time_limit_s),
            ("max_updates", bool(tc.max_updates) and updates >= tc.max_updates),
            (
                "target",
                bool(val)
                and tc.stop_at_target
                and val["val/success_rate"] >= tc.target_success
                and val["val/steps_mean"] <= tc.target_steps,
            ),
            ("patience", bool(val) and bool(tc.patience) and self.state.bad_vals >= tc.patience),
        )
        return next((name for name, hit in reasons if hit), "")

    # ---------------------------------------------------------------- validation and logging

    def validate(self) -> dict:
        """Play the validation suite greedily; keep best.pt when it is the best so far."""
        state = self.state
        state.next_val += self.config.train.val_every
        policy = QPolicy(self.learner.policy_network, self.task, self.features, self.config.learner.mask_invalid)
        res = run_suite(
            policy, self.val_suite, self.data.dataset, batch_size=self.val_suite.n_episodes, progress=False, name="val"
        )
        val = {
            "val/success_rate": float(res.success.mean()),
            "val/steps_mean": float(res.steps.mean()),
            "val/reward_mean": float(res.reward.mean()),
            "val/found_mean": float(res.found.mean()),
        }
        score = (val["val/success_rate"], -val["val/steps_mean"])
        if state.best["score"] is None or score > tuple(state.best["score"]):
            state.best = {
                "score": list(score),
                "success_rate": val["val/success_rate"],
                "steps_mean": val["val/steps_mean"],
                "updates": self.learner.n_updates,
                "episodes": state.episodes,
            }
            self.save_model("best.pt", val)
            state.bad_vals = 0
        else:
            state.bad_vals += 1
        val["val/best_success_rate"] = state.best["success_rate"]
        val["val/best_steps_mean"] = state.best["steps_mean"]
        return val

    def row(self, wall: float, extra: dict) -> dict:
        """The metrics row of the episodes and updates since the last one; written out."""
        state = self.state
        row = {
            "episodes": state.episodes,
            "env_steps": state.env_steps,
            "updates": self.learner.n_updates,
            "wall_s": round(wall, 3),
            "train/epsilon": self.episodes.epsilon(state),
        }
        if state.window:
            arr = np.array(state.window, dtype=np.float64)
            row.update(
                {
                    "train/episode_return": float(arr[:, 0].mean()),
                    "train/steps": float(arr[:, 1].mean()),
                    "train/success": float(arr[:, 2].mean()),
                }
            )
        if state.losses:
            for key in ("loss", "q_mean", "td_abs", "source_loss"):
                if key in state.losses[0]:
                    row[f"train/{key}"] = float(np.mean([m[key] for m in state.losses]))
        row.update(extra)
        state.window, state.losses = [], []
        state.rows.append(row)
        self.folder.append_row(row, first=len(state.rows) == 1, env_steps=state.env_steps)
        return row

    def save_model(self, name: str, val: dict | None = None) -> None:
        cfg = self.config
        save_model(
            self.folder.out / name,
            self.learner.policy_network.state_dict(),
            cfg.learner.__dict__,
            cfg.train.n_agents,
            self.n_features,
            cfg.train.observe_found_count,
            self.task.grid_shape,
            features=self.features,
            n_actions=self.n_actions,
            extra={
                "config": json.dumps(cfg.to_dict()),
                "updates": self.learner.n_updates,
                "episodes": self.state.episodes,
                "val": json.dumps(val or {}),
            },
        )

    def finish(self, stopped: str, wall: float) -> None:
        """final.pt (and best.pt without a validation), summary.json and the learning curve."""
        cfg, state = self.config, self.state
        self.save_model("final.pt")
        if self.val_suite is None or state.best["updates"] is None:
            self.save_model("best.pt")
        self.folder.write_summary(
            {
                "algo": cfg.algo,
                "preset": cfg.preset,
                "seed": cfg.seed,
                "stopped": stopped,
                "episodes": state.episodes,
                "env_steps": state.env_steps,
                "updates": self.learner.n_updates,
                "wall_s": wall,
                "best": state.best,
                "threads": cfg.train.threads,
            }
        )
        if stopped != "interrupted":  # drawing takes about a second; SIGTERM must stop within 2 s
            self.folder.draw_learning_curve(state.rows, f"{cfg.algo} ({cfg.preset})")


def train(config: RunConfig, out, progress: bool = True, stop_after_updates: int | None = None) -> TrainResult:
    """Start a fresh run in ``out`` (an existing run there is replaced, once the new one is set up)."""
    trainer = Trainer(config, out, progress)  # every setting and file checked before the disk is touched
    with trainer.folder:
        trainer.folder.clear()
        return trainer.run(stop_after_updates)


def resume(out, progress: bool = True, overrides=(), stop_after_updates: int | None = None) -> TrainResult:
    """Continue the run in ``out`` from its checkpoint (``overrides`` of RESUME_CHANGES change its config)."""
    data = RunFolder(out).load_checkpoint()
    check("config" in data, "the checkpoint has no 'config'")
    for table in ("learner", "train"):  # a table left out would take defaults that do not fit the rest
        check(
            isinstance(data["config"], dict) and isinstance(data["config"].get(table), dict),
            f"the checkpoint's config has no {table!r} table",
        )
    config = from_file_dict(data["config"])
    if overrides:
        tables = {"learner": config.learner.__dict__.copy(), "train": config.train.__dict__.copy()}
        for item in overrides:
            apply_override(tables, item)
        changed = [
            f"{t}.{k}"
            for t in tables
            for k, v in tables[t].items()
            if v != getattr(getattr(config, t), k) and not (t == "train" and k in RESUME_CHANGES)
        ]
        check(
            not changed,
            f"train --resume cannot change {', '.join(changed)} (the checkpoint was made with "
            f"other values); a resumed run may change train.{', train.'.join(RESUME_CHANGES)}",
        )
        config = from_file_dict({**config.to_dict(), **tables})
    trainer = Trainer(config, out, progress)
    with trainer.folder:
        trainer.load_checkpoint(data)
        trainer.folder.rewrite_metrics(trainer.state.rows)
        return trainer.run(stop_after_updates)


# ----------------------------------------------------------------------------- helpers


def _recent_success(state: LoopState) -> float:
    return float(np.mean([r[2] for r in state.recent])) if state.recent else 0.0


class _Speed:
    """Env steps and updates per second since the last metrics row."""

    def __init__(self, now: float, env_steps: int, updates: int):
        self.last = (now, env_steps, updates)

    def since(self, env_steps: int, updates: int) -> dict:
        now = time.perf_counter()
        dt = max(now - self.last[0], 1e-9)
        speeds = {
            "train/env_steps_per_s": (env_steps - self.last[1]) / dt,
            "train/updates_per_s": (updates - self.last[2]) / dt,
        }
        self.last = (now, env_steps, updates)
        return speeds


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


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.2f}"
