"""The paper's baseline searcher: a random walk."""

from __future__ import annotations

import numpy as np

from plumetrace.envs.core import MOVES, N_ACTIONS
from plumetrace.policies.base import TaskInfo, split_observation
from plumetrace.policies.classical.common import Selectable


class RandomWalk(Selectable):
    """The paper's baseline: every agent takes a uniformly random action each step (a move off
    the grid leaves it in place, as the env rules say). ``valid_only`` draws among the moves
    that stay on the grid instead."""

    rows_first_rng = True
    """Every draw from self.rng has the episode rows first, so the evaluation runner may key them
    per episode (evaluation.noise.EpisodeRandom): results then do not depend on the batch layout."""

    def __init__(self, task: TaskInfo, rng: np.random.Generator, valid_only: bool = False):
        self.task = task
        self.rng = rng
        self.valid_only = bool(valid_only)
        self.shape = np.asarray(task.grid_shape, dtype=np.int64)

    def initial_state(self, n_envs: int) -> None:
        return None

    def act(self, observation, state, episode_start, env_state=None):
        E, N = observation.shape[0], self.task.n_agents
        if not self.valid_only:
            return self.rng.integers(N_ACTIONS, size=(E, N)).astype(np.int64), state
        _, pos = split_observation(observation, N)
        new = pos[:, :, None, :] + MOVES
        valid = ((new >= 0) & (new < self.shape)).all(-1)  # (E, N, 6)
        score = np.where(valid, self.rng.random((E, N, N_ACTIONS)), -1.0)
        return np.argmax(score, axis=-1).astype(np.int64), state
