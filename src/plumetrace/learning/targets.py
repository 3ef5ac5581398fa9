"""Q-learning targets on sequences: double-Q vs max bootstrap, terminal vs truncated, n-step.

Every tensor has a time axis last (after any batch axes). Position k is transition k of a sampled
window: reward r_k, ``terminated`` (all sources found: no future), ``end`` (terminated or
truncated: the episode stops here), ``valid`` (the transition exists and belongs to the window's
episode) and ``values`` V_k, the bootstrap value of the state *after* transition k.

    V = bootstrap_values(q_next_online, q_next_target, double=True, mask=next_mask)
    y = n_step_targets(r, terminated, end, valid, V, gamma=0.99, n=1)

One step (the paper, Eq. ddrqn-loss): y_k = r_k + gamma * (1 - terminated_k) * V_k. A truncated
step (the step cap) is bootstrapped, because the task itself has no cap there. n steps
(beyond the paper, off by default): sum of up to n discounted rewards, stopping early at the
episode's end or the window's last valid transition, then gamma^m times the bootstrap value
unless the stop was a termination.
"""

from __future__ import annotations

import torch

NEG = -1e9


def bootstrap_values(
    q_next_online: torch.Tensor, q_next_target: torch.Tensor, double: bool, mask: torch.Tensor | None = None
) -> torch.Tensor:
    """V(o') from Q-values (..., A): the target net's value of the online net's argmax (double,
    Eq. ddrqn-loss) or the target net's max (plain DRQN). ``mask`` (..., A) bool marks allowed actions."""
    if mask is not None:
        q_next_online = q_next_online.masked_fill(~mask, NEG)
        q_next_target = q_next_target.masked_fill(~mask, NEG)
    if double:
        best = q_next_online.argmax(dim=-1, keepdim=True)
        return q_next_target.gather(-1, best).squeeze(-1)
    return q_next_target.max(dim=-1).values


def _shift(x: torch.Tensor, j: int, fill) -> torch.Tensor:
    """x moved j steps left along the last axis (position k holds x[k + j]), padded with fill."""
    if j == 0:
        return x
    pad = torch.full_like(x[..., :j], fill)
    return torch.cat([x[..., j:], pad], dim=-1)


def n_step_targets(
    reward: torch.Tensor,
    terminated: torch.Tensor,
    end: torch.Tensor,
    valid: torch.Tensor,
    values: torch.Tensor,
    gamma: float,
    n: int = 1,
) -> torch.Tensor:
    """Targets y (..., T) for every position; positions with valid False get 0 (mask them)."""
    reward, values = reward.float(), values.float()
    terminated, end, valid = terminated.bool(), end.bool(), valid.bool()
    y = torch.zeros_like(reward)
    discount = torch.ones_like(reward)
    alive = valid.clone()
    for j in range(n):
        r_j, term_j, end_j = _shift(reward, j, 0.0), _shift(terminated, j, False), _shift(end, j, True)
        take = alive & _shift(valid, j, False)
        y = y + torch.where(take, discount * r_j, 0.0)
        stop = take & (end_j | ~_shift(valid, j + 1, False) | (j == n - 1))
        boot = discount * gamma * _shift(values, j, 0.0)
        y = y + torch.where(stop & ~term_j, boot, 0.0)
        discount = discount * gamma
        alive = take & ~stop
    return y


def lambda_returns(
    reward: torch.Tensor, terminated: torch.Tensor, end: torch.Tensor, values: torch.Tensor, gamma: float, lam: float
) -> torch.Tensor:
    """Peng's Q(lambda) targets over a rollout (the rollout path, in the manner of PQN), time last.

    reward, terminated, end (..., T) as above; ``values`` (..., T) V_k of the state after step k
    in the same episode: the next step's state, a truncated episode's real last state, or, at
    k = T - 1, the state the rollout stops in. Backwards, with G_T = V_{T-1}:

        G_k = r_k + gamma (lam G_{k+1} + (1 - lam) V_k)     the episode goes on after k
        G_k = r_k + gamma V_k                               truncated at k (or the rollout's end)
        G_k = r_k                                           terminated at k

    lam = 0 is the one-step target; lam = 1 the return bootstrapped at the episode's or rollout's end.
    """
    reward, values = reward.float(), values.float()
    terminated, end = terminated.bool(), end.bool()
    out = torch.empty_like(reward)
    g_next = values[..., -1]
    for k in range(reward.shape[-1] - 1, -1, -1):
        v = values[..., k]
        ahead = torch.where(end[..., k], v, lam * g_next + (1.0 - lam) * v)
        g = reward[..., k] + gamma * torch.where(terminated[..., k], 0.0, ahead)
        out[..., k] = g
        g_next = g
    return out
