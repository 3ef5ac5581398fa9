"""Sequence replay for the joint-action learners: one buffer of episodes per agent.

Collection runs E episodes side by side, so the buffer keeps one time-ordered stream per
parallel env: a ring of ``capacity`` transitions per row, written by all rows at once. The
agents share the joint observation and the global reward and differ only in their actions, so
the "buffer per agent" is one set of shared columns plus per-agent action columns; every agent
draws its own mini-batch (independent indices), as N separate buffers would.

A transition stores the scaled observation o_t, the agent's previous action a_{t-1} (NO_ACTION at
an episode start), the actions a_t, reward r_t, terminated/end flags, the scaled next
observation o_{t+1} (kept apart because autoreset overwrites it in the env), the next
observation's legal-move masks and the step index within its episode.

Sampling (uniform): a start (row, position) is drawn uniformly over all stored transitions and
``burn_in + seq_len`` consecutive transitions are taken. A window never crosses an episode
boundary unmasked: ``valid`` is False from the first transition after an episode end on (and past
the newest stored transition). The network input is the window's observations followed by the
next observation of its last transition, so the bootstrap state after a transition k is input
k + 1 (within an episode o_{t+1} of one transition is o_t of the next; at an end the stored
next observation is used, so a truncated episode bootstraps from its real last state).

LSTM state at a window's start: zero. With ``burn_in`` K > 0 the first K transitions only warm
the state up (no loss on them) unless the window starts at its episode's first step, where the
zero state is exact and every transition is trained on.
"""

from __future__ import annotations

import numpy as np
import torch

from plumetrace.envs.core import N_ACTIONS
from plumetrace.errors import check
from plumetrace.learning.batches import SequenceBatch
from plumetrace.training.state import restore


class SequenceReplay:
    """Per-env ring buffers of transitions (see the module docstring)."""

    def __init__(self, n_envs: int, capacity: int, n_agents: int, n_features: int, n_actions: int = N_ACTIONS):
        self.n_envs, self.capacity, self.n_agents = n_envs, capacity, n_agents
        E, C, N = n_envs, capacity, n_agents
        self.obs = np.zeros((E, C, n_features), dtype=np.float32)
        self.next_obs = np.zeros((E, C, n_features), dtype=np.float32)
        self.prev_action = np.zeros((E, C, N), dtype=np.int8)
        self.action = np.zeros((E, C, N), dtype=np.int8)
        self.reward = np.zeros((E, C), dtype=np.float32)
        self.terminated = np.zeros((E, C), dtype=bool)
        self.end = np.zeros((E, C), dtype=bool)
        self.next_mask = np.zeros((E, C, N, n_actions), dtype=bool)
        self.t_in_episode = np.zeros((E, C), dtype=np.int32)
        self.head = 0  # next position written
        self.filled = 0  # transitions stored per row

    def __len__(self) -> int:
        return self.filled * self.n_envs

    def add(self, obs, prev_action, action, reward, terminated, end, next_obs, next_mask, t_in_episode) -> None:
        """Append one transition for every env row (arrays with a leading axis E)."""
        h = self.head
        self.obs[:, h] = obs
        self.next_obs[:, h] = next_obs
        self.prev_action[:, h] = prev_action
        self.action[:, h] = action
        self.reward[:, h] = reward
        self.terminated[:, h] = terminated
        self.end[:, h] = end
        self.next_mask[:, h] = next_mask
        self.t_in_episode[:, h] = t_in_episode
        self.head = (h + 1) % self.capacity
        self.filled = min(self.filled + 1, self.capacity)

    def sample(self, batch: int, seq_len: int, burn_in: int, rng: np.random.Generator) -> SequenceBatch:
        """Uniform windows, independently for each agent (see the module docstring)."""
        N, L = self.n_agents, burn_in + seq_len
        row = rng.integers(self.n_envs, size=(N, batch))
        start = rng.integers(self.filled, size=(N, batch))  # logical index, 0 = oldest
        logical = start[..., None] + np.arange(L)  # (N, B, L)
        stored = logical < self.filled
        pos = (self.head - self.filled + np.minimum(logical, self.filled - 1)) % self.capacity
        r = row[..., None]
        end = self.end[r, pos] & stored
        # valid until (and including) the first end; nothing past the newest transition
        ended_before = np.cumsum(end, axis=-1) - end > 0
        valid = stored & ~ended_before
        from_start = self.t_in_episode[row, pos[..., 0]] == 0
        loss_mask = valid & ((np.arange(L) >= burn_in) | from_start[..., None])
        agent = np.arange(N)[:, None, None]
        obs = np.concatenate([self.obs[r, pos], self.next_obs[r, pos[..., -1:]]], axis=2)
        prev = np.concatenate([self.prev_action[r, pos[..., :1], agent], self.action[r, pos, agent]], axis=2)
        action = self.action[r, pos, agent]
        # inputs past the end of the episode belong to another one: keep them but they are masked;
        # at the end itself, input k + 1 must be the stored next observation of transition k
        last_valid = np.where(valid, logical, -1).max(axis=-1)  # logical index of the last valid
        k_last = last_valid - start  # (N, B) window position of the last valid transition
        b_idx = np.arange(batch)[None, :]
        a_idx = np.arange(N)[:, None]
        pos_last = pos[a_idx, b_idx, k_last]
        obs[a_idx, b_idx, k_last + 1] = self.next_obs[row, pos_last]
        return SequenceBatch(
            obs=torch.from_numpy(np.ascontiguousarray(obs)),
            prev_action=torch.from_numpy(prev.astype(np.int64)),
            action=torch.from_numpy(action.astype(np.int64)),
            reward=torch.from_numpy(np.where(valid, self.reward[r, pos], 0.0).astype(np.float32)),
            terminated=torch.from_numpy(self.terminated[r, pos] & valid),
            end=torch.from_numpy(end & valid),
            valid=torch.from_numpy(valid),
            loss_mask=torch.from_numpy(loss_mask),
            next_mask=torch.from_numpy(self.next_mask[r, pos, agent]),
        )

    def _parts(self) -> dict:
        return {name: getattr(self, name) for name in _ARRAYS} | {"head": self.head, "filled": self.filled}

    def state_dict(self) -> dict:
        """The stored transitions as tensors (checkpoint data, no pickled objects); the tensors share
        the buffer's memory, so a checkpoint does not hold the buffer twice."""
        return {k: torch.from_numpy(v) if isinstance(v, np.ndarray) else v for k, v in self._parts().items()}

    def load_state_dict(self, data: dict) -> None:
        """Refill the buffer from ``state_dict``'s data; a missing part, or one of another type,
        shape or dtype, is a one-line error (training/state.py ``restore``)."""
        parts = restore(self._parts(), data, "the checkpoint's replay buffer")
        head, filled = parts["head"], parts["filled"]
        check(
            0 <= head < self.capacity and 0 <= filled <= self.capacity,
            f"the checkpoint's replay buffer has head={head}, filled={filled}, outside this run's "
            f"capacity {self.capacity}",
        )
        for name in _ARRAYS:
            getattr(self, name)[...] = parts[name]
        self.head, self.filled = head, filled


_ARRAYS = ("obs", "next_obs", "prev_action", "action", "reward", "terminated", "end", "next_mask", "t_in_episode")
