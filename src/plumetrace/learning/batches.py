"""What the learner's updates take: a mini-batch of replayed windows or a collected rollout.

The training loop's buffers (training/replay.py, training/rollout.py) build them; the learner
(qlearner.py) only reads them, so the two meet here without the learner importing the loop.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch


@dataclass
class SequenceBatch:
    """A mini-batch of windows per agent. N agents, B windows, L = burn_in + seq_len steps."""

    obs: torch.Tensor
    """(N, B, L + 1, F) network input: o_t of each transition, then o_{t+1} of the last."""
    prev_action: torch.Tensor
    """(N, B, L + 1) each input's previous action (own agent)."""
    action: torch.Tensor
    """(N, B, L) actions taken."""
    reward: torch.Tensor
    """(N, B, L) global rewards."""
    terminated: torch.Tensor
    """(N, B, L) bool: all sources found at this transition."""
    end: torch.Tensor
    """(N, B, L) bool: the episode ended at this transition (terminated or truncated)."""
    valid: torch.Tensor
    """(N, B, L) bool: the transition belongs to the window's episode and is stored."""
    loss_mask: torch.Tensor
    """(N, B, L) bool: valid and not burn-in."""
    next_mask: torch.Tensor
    """(N, B, L, 6) bool: legal moves in the state after each transition."""

    def to(self, device) -> SequenceBatch:
        """The same batch on ``device``."""
        return SequenceBatch(**{f.name: getattr(self, f.name).to(device, non_blocking=True) for f in fields(self)})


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
    """(E, T) the task's rewards."""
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
    sources: torch.Tensor | None = None
    """(E, T, M, 3) int64 cells of the sources not yet found at each step's input, in the
    learner's frame, -1 where found (for the source head; None without it)."""

    @property
    def next_mask(self) -> torch.Tensor:
        """(E, T, N, 6) legal moves at the input after each step."""
        return self.mask[:, 1:]

    def rows(self, idx: torch.Tensor) -> RolloutBatch:
        """The env rows ``idx`` (a minibatch); the recurrent states hold the rows on axis 1."""

        def pick(name: str, value):
            if value is None:
                return None
            return value[:, idx] if name in ("h0", "c0") else value[idx]

        return RolloutBatch(**{f.name: pick(f.name, getattr(self, f.name)) for f in fields(self)})

    def to(self, device) -> RolloutBatch:
        """The same batch on ``device``."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return RolloutBatch(**{name: None if v is None else v.to(device) for name, v in values.items()})
