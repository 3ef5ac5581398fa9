"""How experience reaches the learner (``train.experience``): one collector per path, each made
of the episode batch, a buffer and the learner, and each with the same two steps.

- ``ReplayCollector`` (Algorithm 1): ``collect`` one joint step of every row into the sequence
  replay; ``learn`` the ``updates_per_step`` updates due after it (none until T_init episodes
  have finished), each agent on its own windows.
- ``RolloutCollector`` (in the manner of PQN): ``collect`` ``rollout_len`` joint steps of every
  row as one batch, with the bootstrap inputs of the state it stopped in; ``learn`` ``epochs``
  passes of ``minibatches`` updates on it; the rollout is then dropped.
"""

from __future__ import annotations

import numpy as np
import torch

from plumetrace.learning.batches import RolloutBatch
from plumetrace.learning.networks import NO_ACTION
from plumetrace.learning.qlearner import QLearner
from plumetrace.training.config import RunConfig
from plumetrace.training.episodes import EpisodeBatch
from plumetrace.training.replay import SequenceReplay
from plumetrace.training.rollout import RolloutBuffer
from plumetrace.training.state import LoopState


class ReplayCollector:
    """Sequence replay: a joint step, then the updates due (see the module docstring)."""

    def __init__(self, config: RunConfig, episodes: EpisodeBatch, learner: QLearner, n_features: int):
        tc, lc = config.train, config.learner
        self.config, self.episodes, self.learner = config, episodes, learner
        capacity = max(lc.burn_in + lc.seq_len + 1, tc.replay_size // tc.n_envs)
        self.replay = SequenceReplay(tc.n_envs, capacity, tc.n_agents, n_features, episodes.core.n_actions)

    def collect(self, state: LoopState) -> None:
        """One joint step of every row into the replay."""
        step = self.episodes.step(state)
        actor = self.episodes.actor
        next_feats, next_masks = actor.inputs(
            step.next_obs, state.memory, np.zeros(len(step.end), dtype=bool), state.env
        )
        self.replay.add(
            step.feats,
            step.prev,
            step.actions,
            step.reward,
            step.terminated,
            step.end,
            next_feats,
            next_masks,
            step.t_in,
        )
        self.episodes.finish(state, step)

    def learn(self, state: LoopState, _experience: None = None) -> list[dict]:
        """The updates due after this step (none during the T_init exploration episodes)."""
        tc, lc = self.config.train, self.config.learner
        if state.episodes < tc.explore_episodes or self.replay.filled < 2:
            return []
        metrics = []
        state.update_credit += tc.updates_per_step
        while state.update_credit >= 1.0:
            state.update_credit -= 1.0
            batch = self.replay.sample(lc.batch_size, lc.seq_len, lc.burn_in, state.rng["replay"])
            metrics.append(self.learner.update(batch))
        return metrics

    def state_dict(self) -> dict:
        """The replay buffer (checkpoint data)."""
        return self.replay.state_dict()

    def load_state_dict(self, data) -> None:
        self.replay.load_state_dict(data)


class RolloutCollector:
    """Short rollouts used once: a rollout, then its updates (see the module docstring)."""

    def __init__(self, config: RunConfig, episodes: EpisodeBatch, learner: QLearner, n_features: int):
        self.config, self.episodes, self.learner = config, episodes, learner
        self.buffer = RolloutBuffer()

    def collect(self, state: LoopState) -> RolloutBatch:
        """``rollout_len`` joint steps of every row, and the inputs and Q-values of the state the
        rollout stopped in (the bootstrap of its last step)."""
        episodes, actor = self.episodes, self.episodes.actor
        self.buffer.begin(state.memory.h, state.memory.c)
        for _ in range(self.config.train.rollout_len):
            step = episodes.step(state)
            end_q = episodes.last_q(state, step)
            self.buffer.add(
                step.feats,
                step.prev,
                step.start,
                step.actions,
                step.reward,
                step.terminated,
                step.end,
                step.q,
                step.masks,
                end_q,
                step.sources,
            )
            episodes.finish(state, step)
        feats, masks = actor.inputs(episodes.core.observation(state.env), state.memory, state.episode_start, state.env)
        last_q = actor.q_values(feats, masks, state.memory, state.episode_start)
        prev = np.where(state.episode_start[:, None], NO_ACTION, state.memory.prev_action)
        return self.buffer.batch(feats, prev, state.episode_start, last_q, masks)

    def learn(self, state: LoopState, batch: RolloutBatch) -> list[dict]:
        """``epochs`` passes of ``minibatches`` updates on the rollout."""
        tc = self.config.train
        metrics = []
        for _ in range(tc.epochs):
            order = torch.from_numpy(state.rng["replay"].permutation(tc.n_envs))
            for idx in torch.tensor_split(order, tc.minibatches):
                metrics.append(self.learner.update_rollout(batch.rows(idx)))
        return metrics

    def state_dict(self) -> None:
        """Nothing: a checkpoint falls between rollouts."""
        return None

    def load_state_dict(self, data) -> None:
        pass


COLLECTORS = {"replay": ReplayCollector, "rollout": RolloutCollector}
"""The collector of each ``train.experience``."""
