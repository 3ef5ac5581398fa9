"""Demonstrations: a searcher's episodes, for a learner to imitate (DQfD, Hester et al. 2018).

    demos = collect_demonstrations(core, make_policy("bayes", task, rng), 400, max_steps=300, rng=rng)

The teacher plays ``n_episodes`` episodes on the core's maps from uniform starts, told what the
env tells any policy (its observations, and ``env_state`` for the found set, as the evaluation
runner does). What is kept is what a learner needs to replay the episode through its own inputs:
every raw joint observation, the found set at each observation and the world actions taken.

The learner uses them with DQfD's large-margin loss (QLearner.demo_loss): at every demonstrated
step the teacher's move must score ``margin`` above every other move, so the Q-learner starts
from the teacher's search and its own rollouts correct it. The teacher never sees a test map:
the trainer draws demonstrations on its training maps (or its fresh pool).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import torch

from plumetrace.envs.core import PlumeCore
from plumetrace.learning.networks import NO_ACTION


@dataclass
class Demonstrations:
    """D episodes, padded to the longest (L steps). Saved beside a run as ``demos.npz``."""

    obs: np.ndarray
    """(D, L + 1, obs_size) float64 raw joint observations (padding repeats the last)."""
    found: np.ndarray
    """(D, L + 1, M) bool: sources found when each observation was made."""
    actions: np.ndarray
    """(D, L, N) int64 world actions (padding 0)."""
    length: np.ndarray
    """(D,) int64 steps each episode took."""
    success: np.ndarray
    """(D,) bool: the teacher found every source within the cap."""

    def save(self, path) -> None:
        from plumetrace.files import atomic_write

        atomic_write(path, lambda tmp: np.savez_compressed(tmp, **self.__dict__), suffix=".npz")

    @classmethod
    def load(cls, path) -> "Demonstrations":
        with np.load(path) as data:
            return cls(**{name: data[name] for name in ("obs", "found", "actions", "length", "success")})


def collect_demonstrations(core: PlumeCore, teacher, n_episodes: int, max_steps: int, rng: np.random.Generator,
                           batch_size: int = 200, progress=None) -> Demonstrations:
    """``n_episodes`` teacher episodes on ``core``'s maps (see the module docstring); only
    successful episodes are kept. ``progress`` is an optional callable(n_done)."""
    chunks = []
    for lo in range(0, n_episodes, batch_size):
        chunks.append(_play(core, teacher, min(batch_size, n_episodes - lo), max_steps, rng))
        if progress is not None:
            progress(chunks[-1][3].size)
    longest = max(int(c[3].max()) for c in chunks)
    obs, found, actions, length = [], [], [], []
    for o, f, a, n, ok in chunks:
        pad = longest - a.shape[1]
        obs.append(np.concatenate([o, np.repeat(o[:, -1:], pad, axis=1)], axis=1)[ok])
        found.append(np.concatenate([f, np.repeat(f[:, -1:], pad, axis=1)], axis=1)[ok])
        actions.append(np.pad(a, ((0, 0), (0, pad), (0, 0)))[ok])
        length.append(n[ok])
    length = np.concatenate(length)
    return Demonstrations(np.concatenate(obs), np.concatenate(found), np.concatenate(actions), length,
                          np.ones(len(length), dtype=bool))


def _play(core: PlumeCore, teacher, n: int, max_steps: int, rng: np.random.Generator):
    """One batch of teacher episodes: (obs, found, actions, length, success) arrays."""
    state = core.reset(n, rng)
    memory = teacher.initial_state(n)
    start = np.ones(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    length = np.full(n, max_steps, dtype=np.int64)
    success = np.zeros(n, dtype=bool)
    obs, found, actions = [core.observation(state)], [state.found.copy()], []
    for t in range(max_steps):
        act, memory = teacher.act(obs[-1], memory, start, state)
        act = np.where(done[:, None], 0, np.asarray(act, dtype=np.int64))
        start = np.zeros(n, dtype=bool)
        _, terminated, _ = core.step(state, act, rng)
        actions.append(act)
        obs.append(core.observation(state))
        found.append(state.found.copy())
        ended = ~done & terminated
        length[ended], success[ended] = t + 1, True
        done |= ended
        if done.all():
            break
    return (np.stack(obs, axis=1), np.stack(found, axis=1), np.stack(actions, axis=1), length, success)


@dataclass
class DemoBatch:
    """Demonstrated episodes as a learner's inputs (D episodes, L steps; see DemoSet)."""

    obs: torch.Tensor
    """(D, L, F) network input at each step."""
    prev_action: torch.Tensor
    """(D, L, N) previous actions in the learner's frame (NO_ACTION at the start)."""
    action: torch.Tensor
    """(D, L, N) the teacher's actions in the learner's frame."""
    mask: torch.Tensor
    """(D, L, N, 6) bool legal moves."""
    valid: torch.Tensor
    """(D, L) bool: the step belongs to the episode."""

    def to(self, device) -> "DemoBatch":
        return DemoBatch(**{name: value.to(device) for name, value in self.__dict__.items()})


class DemoSet:
    """Demonstrations turned once into a policy's inputs (features, frame, masks), to sample from."""

    def __init__(self, demos: Demonstrations, policy):
        D, L1, _ = demos.obs.shape
        L = L1 - 1
        N = demos.actions.shape[2]
        memory = policy.initial_state(D)
        feats, masks = [], []
        for t in range(L):  # in order: the delta and visit features follow the episode's history
            first = np.full(D, t == 0)
            f, m = policy.inputs(demos.obs[:, t], memory, first, SimpleNamespace(found=demos.found[:, t]))
            memory = policy.advance(memory, demos.obs[:, t], first)
            feats.append(f)
            masks.append(m)
        feats, masks = np.stack(feats, axis=1), np.stack(masks, axis=1)
        action = policy.frame.to_frame(demos.actions)
        prev = np.concatenate([np.full((D, 1, N), NO_ACTION), action[:, :-1]], axis=1)
        self.obs = torch.from_numpy(feats.reshape(D, L, -1))
        self.mask = torch.from_numpy(masks.reshape(D, L, N, -1))
        self.action = torch.from_numpy(action.astype(np.int64))
        self.prev_action = torch.from_numpy(prev.astype(np.int64))
        self.length = demos.length
        self.valid = torch.from_numpy(np.arange(L)[None, :] < demos.length[:, None])

    def __len__(self) -> int:
        return len(self.length)

    def sample(self, size: int, rng: np.random.Generator) -> DemoBatch:
        """``size`` episodes drawn uniformly, cut to the longest of them."""
        idx = rng.integers(len(self), size=size)
        L = int(self.length[idx].max())
        t = torch.from_numpy(idx)
        return DemoBatch(self.obs[t, :L], self.prev_action[t, :L], self.action[t, :L], self.mask[t, :L],
                         self.valid[t, :L])
