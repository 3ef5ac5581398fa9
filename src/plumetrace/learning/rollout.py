"""The rollout path: short rollouts of every parallel episode, used once, no replay (as in PQN).

The trainer steps all E env rows for T joint steps with the current network (epsilon-greedy),
writes each step here, and then trains on the whole rollout at once (``QLearner.update_rollout``):
the online network is unrolled over the T steps from the recurrent state the rollout started in
(resetting it where an episode starts inside the rollout), and its Q-values of the actions taken
are regressed on Q(lambda) returns (targets.lambda_returns).

The bootstrap values come from the Q-values the acting network gave during the rollout: it is
frozen while it collects, so it plays the part of the target network, refreshed every rollout.
With ``double`` the online network being trained picks the action and the acting network's value
of it is taken (the double-Q estimator); without, the acting network's max. A truncated episode
bootstraps from its real last state, whose Q-values the trainer computes when it ends.

Layout: everything is stored time-major as the trainer writes it; ``batch()`` turns the rollout
into env-major tensors, the axis the minibatches split.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class RolloutBatch:
    """One rollout of E env rows, T steps, N agents, as tensors (env-major)."""

    obs: torch.Tensor
    """(E, T + 1, F) network input of every step, then of the state the rollout stopped in."""
    prev_action: torch.Tensor
    """(E, T + 1, N) each agent's previous action (NO_ACTION at an episode start)."""
    start: torch.Tensor
    """(E, T + 1) bool: an episode starts at this input (the recurrent state is reset)."""
    action: torch.Tensor
    """(E, T, N) actions taken (in the learner's frame)."""
    reward: torch.Tensor
    """(E, T) training rewards (the task's, plus shaping when on)."""
    terminated: torch.Tensor
    """(E, T) bool: all sources found at this step."""
    end: torch.Tensor
    """(E, T) bool: the episode ended at this step (terminated or truncated)."""
    next_q: torch.Tensor
    """(E, T, N, 6) the acting network's Q-values of the input after each step (illegal at NEG)."""
    mask: torch.Tensor
    """(E, T + 1, N, 6) bool: legal moves at every input."""
    end_q: torch.Tensor
    """(E, T, N, 6) Q-values of a truncated episode's real last state (where end and not terminated)."""
    h0: torch.Tensor
    """(N, E, H) recurrent state the rollout started from."""
    c0: torch.Tensor
    """(N, E, H) cell state the rollout started from."""
    teacher: torch.Tensor | None = None
    """(E, T, N) the teacher's move at each input in the learner's frame, -1 where the teacher
    does not label (DAgger, train.dagger_rows); None without a teacher."""

    @property
    def next_mask(self) -> torch.Tensor:
        """(E, T, N, 6) legal moves at the input after each step."""
        return self.mask[:, 1:]

    def rows(self, idx: torch.Tensor) -> "RolloutBatch":
        """The env rows ``idx`` (a minibatch)."""
        return RolloutBatch(**{name: (None if value is None else value[:, idx] if name in ("h0", "c0")
                                      else value[idx]) for name, value in self.__dict__.items()})

    def to(self, device) -> "RolloutBatch":
        return RolloutBatch(**{name: None if value is None else value.to(device)
                               for name, value in self.__dict__.items()})


class RolloutBuffer:
    """Steps of one rollout, written by the trainer (see the module docstring)."""

    def __init__(self):
        self.steps: list[dict] = []
        self.h0 = self.c0 = None

    def __len__(self) -> int:
        return len(self.steps)

    def begin(self, h0: torch.Tensor, c0: torch.Tensor) -> None:
        """Start a rollout from the acting memory's recurrent state (before its first step)."""
        self.steps, self.h0, self.c0 = [], h0, c0

    def add(self, obs, prev_action, start, action, reward, terminated, end, q, mask, end_q, teacher=None) -> None:
        """One joint step of every row: input, previous actions (E, N), starts (E,), actions
        (E, N), reward/terminated/end (E,), the acting Q-values (E, N, 6) and legal masks of the
        input, the Q-values of truncated rows' last states (E, N, 6; anything elsewhere), and
        the teacher's labels (E, N; -1 where none) when a teacher labels."""
        self.steps.append(dict(obs=obs, prev_action=prev_action, start=start, action=action, reward=reward,
                               terminated=terminated, end=end, q=q, mask=mask, end_q=end_q, teacher=teacher))

    def batch(self, last_obs, last_prev_action, last_start, last_q, last_mask) -> RolloutBatch:
        """The finished rollout, given the input of the state it stopped in and its Q-values."""
        def stack(key, last=None):
            items = [s[key] for s in self.steps] + ([] if last is None else [last])
            return torch.from_numpy(np.ascontiguousarray(np.stack(items, axis=1)))

        q = stack("q", last_q)
        teacher = None if self.steps[0]["teacher"] is None else stack("teacher")
        return RolloutBatch(obs=stack("obs", last_obs), prev_action=stack("prev_action", last_prev_action),
                            start=stack("start", last_start), action=stack("action"),
                            reward=stack("reward").float(), terminated=stack("terminated"), end=stack("end"),
                            next_q=q[:, 1:], mask=stack("mask", last_mask), end_q=stack("end_q"),
                            h0=self.h0, c0=self.c0, teacher=teacher)
