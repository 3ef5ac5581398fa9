"""The Q-network of every preset: one network per agent, all agents' networks stacked.

Paper Fig. 3 (after Zhu et al.): the joint observation is embedded by a fully connected layer,
the agent's previous action (one-hot; "none" at an episode start) by an embedding, the two are
concatenated and fed to an LSTM, whose output a linear layer turns into the 6 Q-values.

- ``recurrent=False`` (DQN): a fully connected layer replaces the LSTM (no memory).
- ``action_input=False`` (DRQN, DDRQN): no action embedding; the LSTM sees the observation only.

Agents' layers are stacked: the dense layers of all N agents are one batched matmul
(``baddbmm`` over an agent axis) and the action embedding one gather. The LSTMs are one
``nn.LSTM`` per agent: its fused CPU kernel over a sequence beats a hand-written stacked LSTM
(benchmarks/README.md, "Learners"), and N is small. Acting step by step uses the
same weights through ``torch.lstm_cell`` (what ``nn.LSTMCell`` calls), no copy; from BIG_BATCH rows
on (evaluation) through nn.LSTM on a length-1 sequence, which is faster there.

Two options beyond the paper (the ``fast`` preset uses both):

- ``shared=True``: one set of weights for every agent (each layer's agent axis has size 1 and is
  broadcast), plus a learned per-agent vector added to the observation embedding, which is the
  same as feeding a one-hot agent index to the first layer. One network learns from N agents'
  data, and its LSTM runs all agents' rows in one call.
- ``layer_norm=True``: LayerNorm (per agent affine) on the embedding and the LSTM output, as in
  PQN (Gallici et al. 2025), which keeps Q-learning without a target network stable.
- ``source_axes=(nx, ny, nz)``: an auxiliary head on the LSTM output, logits of the sources'
  cells per axis (``source_logits``); only the training loss reads it (learner.source_head).
- ``teammates=TeamLayout`` (with ``shared``; the published follow-up's permutation-invariant
  teammate encoder): no agent index and no joint input layer. Agent i's embedding is
  W_own [own block, swarm columns] + W_mate mean_j(block_j) + W_mix mean_j relu(W_pair [block_j,
  own block]) + count w_count over its live teammates j != i (Deep Sets, Zaheer et al. 2017; a
  teammate is live while its alive flag is set). No weight depends on N, so one model acts for
  any team size, and a failed teammate drops out of the means instead of leaving a hole.

``n_actions``: Q-values per agent, 6 moves, or 7 in the declare task (envs/declare.py: DECLARE
is action 6). The previous-action table keeps its 7 rows either way: a declaration ends the
episode, so DECLARE is never a previous action within one (a failed drone's ignored DECLARE
reads as "none").

Shapes: agents N first, then batch B, then time T: x (N, B, T, F), prev_action (N, B, T) int64
with N_ACTIONS meaning "none"; Q (N, B, T, A). Recurrent state: (h, c), each (N, B, H).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from plumetrace.envs.core import N_ACTIONS
from plumetrace.errors import check

NO_ACTION = N_ACTIONS  # previous-action index at an episode's first step
BIG_BATCH = 512
"""From this many rows on, a step runs nn.LSTM on a length-1 sequence instead of the cell: its fused
kernel is faster on large batches, the cell on small ones."""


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


def _linear(x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Per-agent dense layer without bias: x (N, ..., F) -> (N, ..., F_out)."""
    shape = x.shape
    return torch.bmm(x.reshape(shape[0], -1, shape[-1]), w).reshape(*shape[:-1], w.shape[-1])


def _layer_norm(x: torch.Tensor, gain: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """LayerNorm over the last axis with per-agent affine gain/bias (n, 1, F) on x (n, ..., F)."""
    y = torch.nn.functional.layer_norm(x, x.shape[-1:])
    shape = (gain.shape[0],) + (1,) * (x.dim() - 2) + (gain.shape[-1],)
    return y * gain.view(shape) + bias.view(shape)


class QNetwork(nn.Module):
    """N stacked (or shared) per-agent Q-networks over the joint observation (module docstring)."""

    def __init__(
        self,
        n_agents: int,
        n_features: int,
        hidden: int,
        embed: int,
        action_embed: int,
        recurrent: bool,
        action_input: bool,
        seed: int = 0,
        shared: bool = False,
        layer_norm: bool = False,
        teammates=None,
        source_axes: tuple = (),
        n_actions: int = N_ACTIONS,
    ):
        super().__init__()
        check(
            n_actions in (N_ACTIONS, N_ACTIONS + 1), f"n_actions {n_actions!r} must be {N_ACTIONS} or {N_ACTIONS + 1}"
        )
        self.n_agents, self.hidden, self.n_actions = n_agents, hidden, int(n_actions)
        self.recurrent, self.action_input = recurrent, action_input
        self.shared, self.layer_norm = shared, layer_norm
        self.teammates = teammates
        if teammates is not None:
            check(shared, "the teammate encoder needs shared weights (learner shared=true)")
            check(
                teammates.blocks.shape[0] == n_agents,
                f"the team layout has {teammates.blocks.shape[0]} drones, the network {n_agents}",
            )
            # not saved: the weights are the same for every team size, the columns are not
            self.register_buffer("blocks", torch.from_numpy(teammates.blocks), persistent=False)
            self.register_buffer("swarm_columns", torch.from_numpy(teammates.swarm_columns), persistent=False)
            self.register_buffer("not_self", ~torch.eye(n_agents, dtype=torch.bool), persistent=False)
            self.alive_at = teammates.alive  # the alive flag's place in a block (-1: every drone counts)
        k = 1 if shared else n_agents  # the weights' agent axis
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))  # weights depend on the seed only, never on global state
            if teammates is not None:
                block = len(teammates.keys)
                self.obs_w, self.obs_b = _stacked(1, block + len(teammates.swarm), embed)
                self.mate_w, _ = _stacked(1, block, embed)
                self.pair_w, self.pair_b = _stacked(1, 2 * block, embed)
                self.mix_w, _ = _stacked(1, embed, embed)
                self.count_w = nn.Parameter(torch.zeros(1, 1, embed))
            else:
                self.obs_w, self.obs_b = _stacked(k, n_features, embed)
            if shared and teammates is None:
                self.agent_emb = nn.Parameter(torch.zeros(n_agents, 1, embed))
            width = embed
            if action_input:
                self.act_emb = nn.Parameter(torch.randn(k, N_ACTIONS + 1, action_embed) * 0.5)
                width += action_embed
            if layer_norm:
                self.ln_in = nn.ParameterList(
                    [nn.Parameter(torch.ones(k, 1, embed)), nn.Parameter(torch.zeros(k, 1, embed))]
                )
                self.ln_out = nn.ParameterList(
                    [nn.Parameter(torch.ones(k, 1, hidden)), nn.Parameter(torch.zeros(k, 1, hidden))]
                )
            if recurrent:
                self.lstms = nn.ModuleList(nn.LSTM(width, hidden, batch_first=True) for _ in range(k))
            else:
                self.mid_w, self.mid_b = _stacked(k, width, hidden)
            self.head_w, self.head_b = _stacked(k, hidden, self.n_actions)
            self.source_axes = tuple(int(n) for n in source_axes)
            if self.source_axes:  # drawn last: the other weights are those of a network without it
                self.src_w, self.src_b = _stacked(k, hidden, sum(self.source_axes))

    def _w(self, w: torch.Tensor) -> torch.Tensor:
        """A stacked weight with its agent axis broadcast to N (a view when shared)."""
        return w.expand(self.n_agents, *w.shape[1:]) if self.shared else w

    def embed(self, x: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        """LSTM input (N, B, T, width): observation embedding [+ previous-action embedding]."""
        if self.teammates is not None:
            z = self._team_embed(x)
        else:
            z = _dense(x, self._w(self.obs_w), self._w(self.obs_b))
            if self.shared:
                z = z + self.agent_emb.view(self.n_agents, *([1] * (z.dim() - 2)), -1)
        if self.layer_norm:
            z = _layer_norm(z, self._w(self.ln_in[0]), self._w(self.ln_in[1]))
        z = torch.relu(z)
        if self.action_input:
            agent = torch.arange(self.n_agents, device=prev_action.device).view(-1, *([1] * (prev_action.dim() - 1)))
            table = self.act_emb.expand(self.n_agents, -1, -1) if self.shared else self.act_emb
            z = torch.cat([z, table[agent, prev_action]], dim=-1)
        return z

    def _team_embed(self, x: torch.Tensor) -> torch.Tensor:
        """The teammate encoder's embedding (module docstring): x (N, ..., F) -> (N, ..., embed)."""
        N = self.n_agents
        blocks = x[..., self.blocks]  # (N, ..., N, block): row i sees every drone's block
        own = blocks.diagonal(dim1=0, dim2=-2).movedim(-1, 0)  # (N, ..., block)
        mate = self.not_self.view(N, *([1] * (x.dim() - 2)), N).expand(blocks.shape[:-1])
        if self.alive_at >= 0:
            mate = mate & (blocks[..., self.alive_at] > 0.5)
        weight = mate.to(x.dtype).unsqueeze(-1)  # (N, ..., N, 1)
        count = weight.sum(dim=-2)  # (N, ..., 1) live teammates
        per = 1.0 / count.clamp(min=1.0)
        pair = torch.relu(
            _dense(
                torch.cat([blocks, own.unsqueeze(-2).expand_as(blocks)], dim=-1),
                self._w(self.pair_w),
                self._w(self.pair_b),
            )
        )
        z = _dense(torch.cat([own, x[..., self.swarm_columns]], dim=-1), self._w(self.obs_w), self._w(self.obs_b))
        z = z + _linear((blocks * weight).sum(dim=-2) * per, self._w(self.mate_w))
        z = z + _linear((pair * weight).sum(dim=-2) * per, self._w(self.mix_w))
        return z + count * self.count_w.view(1, *([1] * (x.dim() - 2)), -1)

    def head(self, y: torch.Tensor) -> torch.Tensor:
        """Q-values (N, ..., 6) from the LSTM (or middle layer) output."""
        if self.layer_norm:
            y = _layer_norm(y, self._w(self.ln_out[0]), self._w(self.ln_out[1]))
        return _dense(y, self._w(self.head_w), self._w(self.head_b))

    def source_logits(self, y: torch.Tensor) -> torch.Tensor:
        """Logits (N, ..., nx + ny + nz) of the sources' cells per axis from the LSTM output."""
        return _dense(y, self._w(self.src_w), self._w(self.src_b))

    def _feed_forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.head(torch.relu(_dense(z, self._w(self.mid_w), self._w(self.mid_b))))

    def initial_state(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero recurrent state for ``batch`` sequences: (h, c), each (N, B, H)."""
        zeros = torch.zeros(self.n_agents, batch, self.hidden, device=self.head_w.device)
        return zeros, zeros.clone()

    def forward(self, x: torch.Tensor, prev_action: torch.Tensor, state=None):
        """Q (N, B, T, 6) over sequences x (N, B, T, F) from ``state`` (zero if None); new state."""
        z = self.embed(x, prev_action)
        if not self.recurrent:
            return self._feed_forward(z), state
        if state is None:
            state = self.initial_state(x.shape[1])
        if self.shared:  # every agent's rows through the one LSTM in one call
            N, B, T, W = z.shape
            y, (h, c) = self.lstms[0](
                z.reshape(N * B, T, W), (state[0].reshape(1, N * B, -1), state[1].reshape(1, N * B, -1))
            )
            return self.head(y.reshape(N, B, T, -1)), (h.reshape(N, B, -1), c.reshape(N, B, -1))
        outs, hs, cs = [], [], []
        for i, lstm in enumerate(self.lstms):
            y, (h, c) = lstm(z[i], (state[0][i : i + 1], state[1][i : i + 1]))
            outs.append(y)
            hs.append(h)
            cs.append(c)
        return self.head(torch.stack(outs)), (torch.cat(hs), torch.cat(cs))

    def unroll(self, x: torch.Tensor, prev_action: torch.Tensor, start: torch.Tensor, state, outputs: bool = False):
        """Q (N, B, T, 6) over rollouts that may hold episode starts: x (N, B, T, F), start (B, T)
        bool zeroes the recurrent state before that step (the rollout path's sequences cross
        episode boundaries). Step by step, with the same weights as ``step``. With ``outputs``
        the LSTM outputs (N, B, T, H) follow (recurrent networks only)."""
        z = self.embed(x, prev_action)  # every step at once; only the recurrence loops
        if not self.recurrent:
            return self._feed_forward(z), state
        keep = (~start).to(x.dtype).view(1, start.shape[0], start.shape[1], 1)  # (1, B, T, 1)
        h, c = state
        hs = []
        for t in range(z.shape[2]):
            h, c = self._recur(z[:, :, t], (h * keep[:, :, t], c * keep[:, :, t]))
            hs.append(h)
        y = torch.stack(hs, dim=2)
        return (self.head(y), (h, c), y) if outputs else (self.head(y), (h, c))

    @staticmethod
    def _weights(lstm: nn.LSTM):
        return lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0

    def step(self, x: torch.Tensor, prev_action: torch.Tensor, state):
        """One step for acting: x (N, B, F), prev_action (N, B) -> Q (N, B, 6), new state.

        The LSTM cell call shares the nn.LSTM's weights (the nn.LSTMCell code path)."""
        z = self.embed(x, prev_action)
        if not self.recurrent:
            return self._feed_forward(z), state
        h, c = self._recur(z, state)
        return self.head(h), (h, c)

    def _recur(self, z: torch.Tensor, state):
        """One LSTM step of every agent: z (N, B, W) -> (h, c), each (N, B, H)."""
        if self.shared:
            N, B, W = z.shape
            h, c = self._cell(
                self.lstms[0], z.reshape(N * B, W), state[0].reshape(N * B, -1), state[1].reshape(N * B, -1)
            )
            return h.reshape(N, B, -1), c.reshape(N, B, -1)
        hs, cs = zip(*(self._cell(lstm, z[i], state[0][i], state[1][i]) for i, lstm in enumerate(self.lstms)))
        return torch.stack(hs), torch.stack(cs)

    @staticmethod
    def _cell(lstm: nn.LSTM, z: torch.Tensor, h: torch.Tensor, c: torch.Tensor):
        if z.shape[0] >= BIG_BATCH:  # nn.LSTM's fused kernel wins for large batches
            _, (h, c) = lstm(z.unsqueeze(1), (h.unsqueeze(0), c.unsqueeze(0)))
            return h[0], c[0]
        return torch.lstm_cell(z, (h, c), *QNetwork._weights(lstm))
