"""The Q-network of every preset: one network per agent, all agents' networks stacked.

Paper Fig. 3 (after Zhu et al.): the joint observation is embedded by a fully connected layer,
the agent's previous action (one-hot; "none" at an episode start) by an embedding, the two are
concatenated and fed to an LSTM, whose output a linear layer turns into the 6 Q-values.

- ``recurrent=False`` (DQN): a fully connected layer replaces the LSTM (no memory).
- ``action_input=False`` (DRQN, DDRQN): no action embedding; the LSTM sees the observation only.

Agents' layers are stacked: the dense layers of all N agents are one batched matmul
(``baddbmm`` over an agent axis) and the action embedding one gather. The LSTMs are one
``nn.LSTM`` per agent: on this CPU, nn.LSTM over a sequence was 2-5x faster than a hand-written
stacked LSTM (benchmarks/README.md, "Learners"), and N is small. Acting step by step uses the
same weights through ``torch.lstm_cell`` (what ``nn.LSTMCell`` calls), no copy; from BIG_BATCH rows
on (evaluation) through nn.LSTM on a length-1 sequence, which is faster there.

Shapes: agents N first, then batch B, then time T: x (N, B, T, F), prev_action (N, B, T) int64
with N_ACTIONS meaning "none"; Q (N, B, T, 6). Recurrent state: (h, c), each (N, B, H).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from plumetrace.envs.core import N_ACTIONS

NO_ACTION = N_ACTIONS  # previous-action index at an episode's first step
BIG_BATCH = 512
"""From this many rows on, a step runs nn.LSTM on a length-1 sequence instead of the cell: measured
on this CPU, 23 ms vs 42-47 ms at 2000 rows; at 64 rows the cell is as fast or faster."""


def _stacked(n: int, fan_in: int, fan_out: int) -> tuple[nn.Parameter, nn.Parameter]:
    """Weights (n, fan_in, fan_out) and biases (n, 1, fan_out), initialised like nn.Linear."""
    bound = 1.0 / math.sqrt(fan_in)
    w = nn.Parameter(torch.empty(n, fan_in, fan_out).uniform_(-bound, bound))
    b = nn.Parameter(torch.empty(n, 1, fan_out).uniform_(-bound, bound))
    return w, b


def _dense(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-agent dense layer: x (N, ..., F) -> (N, ..., F_out) in one batched matmul."""
    shape = x.shape
    y = torch.baddbmm(b, x.reshape(shape[0], -1, shape[-1]), w)
    return y.reshape(*shape[:-1], w.shape[-1])


class QNetwork(nn.Module):
    """N stacked per-agent Q-networks over the joint observation (see the module docstring)."""

    def __init__(self, n_agents: int, n_features: int, hidden: int, embed: int, action_embed: int,
                 recurrent: bool, action_input: bool, seed: int = 0):
        super().__init__()
        self.n_agents, self.hidden = n_agents, hidden
        self.recurrent, self.action_input = recurrent, action_input
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))  # weights depend on the seed only, never on global state
            self.obs_w, self.obs_b = _stacked(n_agents, n_features, embed)
            width = embed
            if action_input:
                self.act_emb = nn.Parameter(torch.randn(n_agents, N_ACTIONS + 1, action_embed) * 0.5)
                width += action_embed
            if recurrent:
                self.lstms = nn.ModuleList(nn.LSTM(width, hidden, batch_first=True) for _ in range(n_agents))
            else:
                self.mid_w, self.mid_b = _stacked(n_agents, width, hidden)
            self.head_w, self.head_b = _stacked(n_agents, hidden, N_ACTIONS)

    def embed(self, x: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        """LSTM input (N, B, T, width): observation embedding [+ previous-action embedding]."""
        z = torch.relu(_dense(x, self.obs_w, self.obs_b))
        if self.action_input:
            agent = torch.arange(self.n_agents, device=prev_action.device).view(-1, *([1] * (prev_action.dim() - 1)))
            z = torch.cat([z, self.act_emb[agent, prev_action]], dim=-1)
        return z

    def initial_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero recurrent state for ``batch`` sequences: (h, c), each (N, B, H)."""
        zeros = torch.zeros(self.n_agents, batch, self.hidden, device=self.head_w.device)
        return zeros, zeros.clone()

    def forward(self, x: torch.Tensor, prev_action: torch.Tensor, state=None):
        """Q (N, B, T, 6) over sequences x (N, B, T, F) from ``state`` (zero if None); new state."""
        z = self.embed(x, prev_action)
        if not self.recurrent:
            return _dense(torch.relu(_dense(z, self.mid_w, self.mid_b)), self.head_w, self.head_b), state
        if state is None:
            state = self.initial_state(x.shape[1])
        outs, hs, cs = [], [], []
        for i, lstm in enumerate(self.lstms):
            y, (h, c) = lstm(z[i], (state[0][i: i + 1], state[1][i: i + 1]))
            outs.append(y)
            hs.append(h)
            cs.append(c)
        y = torch.stack(outs)
        return _dense(y, self.head_w, self.head_b), (torch.cat(hs), torch.cat(cs))

    def step(self, x: torch.Tensor, prev_action: torch.Tensor, state):
        """One step for acting: x (N, B, F), prev_action (N, B) -> Q (N, B, 6), new state.

        The LSTM cell call shares the nn.LSTM's weights (the nn.LSTMCell code path)."""
        z = self.embed(x, prev_action)
        if not self.recurrent:
            return _dense(torch.relu(_dense(z, self.mid_w, self.mid_b)), self.head_w, self.head_b), state
        hs, cs = [], []
        for i, lstm in enumerate(self.lstms):
            if z.shape[1] >= BIG_BATCH:  # nn.LSTM's fused kernel wins for large batches
                _, (h, c) = lstm(z[i].unsqueeze(1), (state[0][i: i + 1], state[1][i: i + 1]))
                h, c = h[0], c[0]
            else:
                h, c = torch.lstm_cell(z[i], (state[0][i], state[1][i]), lstm.weight_ih_l0, lstm.weight_hh_l0,
                                       lstm.bias_ih_l0, lstm.bias_hh_l0)
            hs.append(h)
            cs.append(c)
        h, c = torch.stack(hs), torch.stack(cs)
        return _dense(h, self.head_w, self.head_b), (h, c)
