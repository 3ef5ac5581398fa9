"""The E training episodes run side by side: the env core, the epsilon-greedy actor, and how
rows start anew (uniform or curriculum starts, noise injection, fresh map pools).

Both collectors step them the same way: ``step`` acts and moves the env (the rows are not yet
reset, so a collector can read the state each episode ended in), then ``finish`` books the
finished episodes and restarts their rows.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from types import SimpleNamespace

import numpy as np

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.faults import resolve_profile
from plumetrace.envs.features import FeatureSpec
from plumetrace.envs.sensors import SensorConfig
from plumetrace.learning.networks import NO_ACTION, QNetwork
from plumetrace.learning.policy import QPolicy
from plumetrace.learning.qlearner import epsilon_at
from plumetrace.policies.base import TaskInfo
from plumetrace.training.config import RunConfig
from plumetrace.training.data import TrainingData, fresh_maps
from plumetrace.training.state import LoopState


@dataclass
class Step:
    """One joint step of every row, as the collectors record it."""

    feats: np.ndarray
    """(E, F) network input before the step."""
    masks: np.ndarray
    """(E, N, 6) legal moves before the step."""
    prev: np.ndarray
    """(E, N) previous actions (NO_ACTION at an episode start)."""
    start: np.ndarray
    """(E,) bool: the step is its episode's first."""
    t_in: np.ndarray
    """(E,) the step's index within its episode."""
    actions: np.ndarray
    """(E, N) actions in the learner's frame."""
    q: np.ndarray
    """(E, N, 6) the acting Q-values."""
    reward: np.ndarray
    """(E,) the task's reward."""
    terminated: np.ndarray
    """(E,) bool: all sources found."""
    truncated: np.ndarray
    """(E,) bool: the step cap was reached."""
    next_obs: np.ndarray
    """(E, obs) raw observation after the step (before any restart)."""
    sources: np.ndarray | None = None
    """(E, M, 3) cells of the sources not yet found before the step, in the learner's frame, -1
    where found (with learner.source_head: the privileged targets of the source head)."""

    @property
    def end(self) -> np.ndarray:
        """(E,) bool: the episode ended at this step."""
        return self.terminated | self.truncated


class EpisodeBatch:
    """The env rows and the actor of a run (see the module docstring)."""

    def __init__(
        self,
        config: RunConfig,
        data: TrainingData,
        network: QNetwork,
        features: FeatureSpec,
        rng: np.random.Generator,
        map_seed: int | None,
    ):
        """The rows run on the maps of ``map_seed`` (``use_maps``); the actor plays ``network``
        epsilon-greedily on ``features``, exploring with ``rng``."""
        tc = config.train
        self.config, self.data = config, data
        self.env_config = EnvConfig(
            n_agents=tc.n_agents,
            max_steps=tc.max_steps,
            sensor=SensorConfig.named(tc.sensor),
            observe_found_count=tc.observe_found_count and tc.task == "paper",  # declare: the actor counts finds
            faults=resolve_profile(tc.faults)[1],
            puffs=tc.puffs(data.dataset),
            task=tc.task,
            miss_penalty=tc.miss_penalty,
        )
        # the realistic sensor's floor and misses only: the run's own sensor has drawn the noise
        self.injected = replace(SensorConfig.named("realistic"), noise_low=0.0, noise_high=0.0)
        self.core = self.use_maps(map_seed)
        self.task = TaskInfo.from_core(self.core)
        """The task the actor is built for (every map pool of a run has the same grid and team)."""
        self.actor = QPolicy(
            network,
            self.task,
            features,
            config.learner.mask_invalid,
            epsilon=1.0,
            rng=rng,
            explore_repeat=tc.explore_repeat,
            declare_explore=tc.declare_explore if tc.task == "declare" else 0.0,
        )

    def use_maps(self, map_seed: int | None) -> PlumeCore:
        """Run on the training maps (None) or on the fresh pool drawn with ``map_seed``."""
        maps = (
            self.data.train
            if map_seed is None
            else fresh_maps(self.data.dataset, self.config.train.fresh_maps, map_seed)
        )
        self.core = PlumeCore(maps, self.env_config)
        return self.core

    def epsilon(self, state: LoopState) -> float:
        """Eq. (e-decay) after the episodes finished so far."""
        tc = self.config.train
        return epsilon_at(state.episodes, tc.explore_episodes, tc.eps_max, tc.eps_min, tc.eps_decay)

    def step(self, state: LoopState) -> Step:
        """Act epsilon-greedily in every row and step the env (no row is restarted yet)."""
        core, env, actor = self.core, state.env, self.actor
        obs = core.observation(env)
        feats, masks = actor.inputs(obs, state.memory, state.episode_start, env)
        prev = np.where(state.episode_start[:, None], NO_ACTION, state.memory.prev_action)
        t_in = env.steps.copy()
        sources = self.unfound_sources(state) if self.config.learner.source_head else None
        actor.epsilon = self.epsilon(state)
        actions, q, state.memory = actor.act_features(feats, masks, state.memory, state.episode_start, obs, with_q=True)
        sense = (lambda s: self.sensed(state, s)) if self.config.train.noisy_share else None
        reward, terminated, truncated = core.step(env, actor.frame.to_world(actions), state.rng["noise"], sense=sense)
        return Step(
            feats,
            masks,
            prev,
            state.episode_start,
            t_in,
            actions,
            q,
            reward,
            terminated,
            truncated,
            core.observation(env),
            sources,
        )

    def unfound_sources(self, state: LoopState) -> np.ndarray:
        """(E, M, 3) int64 cells of every row's sources not yet found, in the actor's frame, -1
        where found (training only: the evaluation never sees a source's cell)."""
        cells = self.actor.frame.cells(self.core.source_cells[state.env.map_index])
        return np.where(state.env.found[:, :, None], -1, cells)

    def last_q(self, state: LoopState, step: Step) -> np.ndarray:
        """(E, N, 6) Q-values of the state each truncated episode ended in (zero elsewhere): its
        bootstrap value, which the restart would replace."""
        end_q = np.zeros_like(step.q)
        if step.truncated.any():
            rows = np.flatnonzero(step.truncated)
            memory = self.actor.select_rows(state.memory, rows)
            feats, masks = self.actor.inputs(
                step.next_obs[rows],
                memory,
                np.zeros(len(rows), dtype=bool),
                SimpleNamespace(found=state.env.found[rows]),
            )
            end_q[rows] = self.actor.q_values(feats, masks, memory)
        return end_q

    def finish(self, state: LoopState, step: Step) -> None:
        """Book the episodes that ended and restart their rows."""
        end = step.end
        state.ep_return += step.reward
        success = step.terminated
        if self.core.declare:  # declared with every source found (padding slots start found)
            success = success & state.env.found.all(axis=1)
        for i in np.flatnonzero(end):
            record = (float(state.ep_return[i]), int(state.env.steps[i]), bool(success[i]))
            state.recent.append(record)
            state.window.append(record)
        state.episodes += int(end.sum())
        state.env_steps += len(end)
        state.ep_return[end] = 0.0
        self.restart(state, end)
        state.episode_start = end

    def new_map_pool(self, state: LoopState) -> None:
        """A fresh map pool; the episodes in flight are cut (their last step was recorded) and
        every row starts anew on the new maps."""
        state.map_seed = int(state.rng["maps"].integers(2**31))
        self.use_maps(state.map_seed)
        everything = np.ones(self.config.train.n_envs, dtype=bool)
        state.ep_return[:] = 0.0
        self.restart(state, everything)
        state.episode_start = everything

    def restart(self, state: LoopState, rows: np.ndarray) -> None:
        """New episodes in ``rows``: uniform starts, or curriculum starts near a source; with
        noise injection each new episode is drawn noisy or not."""
        tc, core, rng = self.config.train, self.core, state.rng["starts"]
        n = int(rows.sum())
        sense = None
        if tc.noisy_share and n:
            state.noisy[rows] = state.rng["injection"].random(n) < tc.noisy_share
            sense = functools.partial(self.sensed, state, rows=rows)
        if not tc.start_curriculum or n == 0:
            core.reset_where(state.env, rows, rng, sense=sense)
            return
        grid = core.grid_shape
        maps = rng.integers(len(core.map_ids), size=n)
        flat = rng.integers(core.n_cells, size=(n, tc.n_agents))
        starts = np.stack(np.unravel_index(flat, tuple(grid)), axis=-1)
        radius = 1 + (grid.max() - 1) * min(1.0, state.episodes / tc.start_curriculum)
        pick = rng.integers(core.n_sources, size=(n, tc.n_agents))
        offset = np.rint(rng.uniform(-radius, radius, size=(n, tc.n_agents, 3))).astype(np.int64)
        near = np.clip(core.source_cells[maps[:, None], pick] + offset, 0, grid - 1)
        use = (rng.random(n) < tc.curriculum_share) & (state.episodes < tc.start_curriculum)
        starts = np.where(use[:, None, None], near, starts)
        core.reset_where(state.env, rows, rng, map_index=maps, starts=starts, sense=sense)

    def sensed(self, state: LoopState, env, rows: np.ndarray | None = None) -> np.ndarray:
        """Readings (E, N) for the core's ``sense`` hook under noise injection: the run's sensor at
        ``rows`` (all by default; the others keep theirs), then for the injected episodes the
        realistic sensor's floor (a share of the map's maximum) and missed readings."""
        core, out = self.core, env.readings.copy()
        rows = np.arange(len(out)) if rows is None else np.flatnonzero(rows)
        fresh = core.read(env, rows, state.rng["noise"])
        noisy = state.noisy[rows]
        if noisy.any():  # the shared sensor code: floor (relative to each map's maximum), then misses
            hit = rows[noisy]
            fresh[noisy] = self.injected.read(
                fresh[noisy], env.noise_k[hit], core.field_max[env.map_index[hit]], state.rng["injection"]
            )
        out[rows] = fresh
        return out
