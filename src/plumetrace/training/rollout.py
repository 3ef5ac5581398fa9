"""The rollout path: short rollouts of every parallel episode, used once, no replay (as in PQN).

The rollout collector steps all E env rows for T joint steps with the current network
(epsilon-greedy), writes each step here, and then trains on the whole rollout at once (a
``learning.batches.RolloutBatch`` for ``QLearner.update_rollout``): the online network is
unrolled over the T steps from the recurrent state the rollout started in (resetting it where an
episode starts inside the rollout), and its Q-values of the actions taken are regressed on
Q(lambda) returns (targets.lambda_returns).

The bootstrap values come from the Q-values the acting network gave during the rollout: it is
frozen while it collects, so it plays the part of the target network, refreshed every rollout.
With ``double`` the online network being trained picks the action and the acting network's value
of it is taken (the double-Q estimator); without, the acting network's max. A truncated episode
bootstraps from its real last state, whose Q-values the trainer computes when it ends.

Layout: everything is stored time-major as the trainer writes it; ``batch()`` turns the rollout
into env-major tensors, the axis the minibatches split.
"""

from __future__ import annotations

import numpy as np
import torch

from plumetrace.learning.batches import RolloutBatch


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

    def add(self, obs, prev_action, start, action, reward, terminated, end, q, mask, end_q, sources=None) -> None:
        """One joint step of every row: input, previous actions (E, N), starts (E,), actions
        (E, N), reward/terminated/end (E,), the acting Q-values (E, N, 6) and legal masks of the
        input, the Q-values of truncated rows' last states (E, N, 6; anything elsewhere), and
        the unfound sources' cells (E, M, 3) for the source head (or None)."""
        self.steps.append(
            dict(
                obs=obs,
                prev_action=prev_action,
                start=start,
                action=action,
                reward=reward,
                terminated=terminated,
                end=end,
                q=q,
                mask=mask,
                end_q=end_q,
                sources=sources,
            )
        )

    def batch(self, last_obs, last_prev_action, last_start, last_q, last_mask) -> RolloutBatch:
        """The finished rollout, given the input of the state it stopped in and its Q-values."""

        def stack(key, last=None):
            items = [s[key] for s in self.steps] + ([] if last is None else [last])
            return torch.from_numpy(np.ascontiguousarray(np.stack(items, axis=1)))

        q = stack("q", last_q)
        return RolloutBatch(
            obs=stack("obs", last_obs),
            prev_action=stack("prev_action", last_prev_action),
            start=stack("start", last_start),
            action=stack("action"),
            reward=stack("reward").float(),
            terminated=stack("terminated"),
            end=stack("end"),
            next_q=q[:, 1:],
            mask=stack("mask", last_mask),
            end_q=stack("end_q"),
            h0=self.h0,
            c0=self.c0,
            sources=None if self.steps[0]["sources"] is None else stack("sources"),
        )
