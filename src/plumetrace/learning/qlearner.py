"""The one recurrent Q-learner behind DQN, DRQN, DDRQN, ADRQN and ADDRQN (three flags).

    learner = QLearner(LearnerConfig(), n_agents=2, n_features=12, seed=0)
    metrics = learner.update(batch)          # one gradient step for every agent + soft target update
    metrics = learner.update_rollout(batch)  # the rollout path: Q(lambda) on a fresh rollout

Each agent i has its own online network Q_i and target network Q_i^- (stacked, see networks.py)
and its own mini-batch. The loss is the paper's mean squared TD error (Eq. loss-function) over
the unmasked transitions of each agent's windows, summed over agents (their parameters are
disjoint, so each agent's gradient is its own loss's); Adam; then the soft update
theta^- <- tau theta + (1 - tau) theta^-. The learner returns metrics and never logs.

The rollout path (training/rollout.py) needs no target network: its bootstrap values are the
Q-values the acting network gave while it collected the rollout.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import torch

from plumetrace.envs.core import N_ACTIONS
from plumetrace.envs.features import FeatureSpec, team_layout
from plumetrace.errors import PlumetraceError, check
from plumetrace.learning.batches import RolloutBatch, SequenceBatch
from plumetrace.learning.config import LearnerConfig
from plumetrace.learning.networks import QNetwork
from plumetrace.learning.targets import NEG, bootstrap_values, lambda_returns, n_step_targets


def epsilon_at(episode: float, explore_episodes: int, eps_max: float, eps_min: float, decay: float) -> float:
    """Exploration rate after ``episode`` finished episodes: 1 during the T_init exploration
    episodes, then Eq. (e-decay): eps_min + (eps_max - eps_min) exp(-(t - T_init) / lambda)."""
    if episode < explore_episodes:
        return 1.0
    return eps_min + (eps_max - eps_min) * math.exp(-(episode - explore_episodes) / decay)


class QLearner:
    """Online and target networks of every agent, and their optimiser."""

    def __init__(
        self,
        config: LearnerConfig,
        n_agents: int,
        n_features: int,
        seed: int = 0,
        device: str = "cpu",
        columns: list[str] | None = None,
        grid_shape: tuple = (),
        n_actions: int = N_ACTIONS,
    ):
        self.config = config
        self.device = torch.device(device)
        self.online = make_network(config, n_agents, n_features, seed, columns, grid_shape, n_actions).to(self.device)
        self.target = copy.deepcopy(self.online)
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=config.lr)
        self.n_updates = 0

    def start_from(self, path, columns: list[str], declare_q: float = 0.0) -> None:
        """Online and target weights from a model file (fine-tuning). ``columns`` names this run's
        input features (FeatureSpec.names); a model trained with fewer of them (e.g. without
        fault features) starts with zero weights on the new ones, so it first acts exactly as it
        did. A paper model (6 actions) starting a declare run gets a DECLARE output of zero
        weights and bias ``declare_q`` (a missed source's scaled cost: it first searches as it
        did). Any other difference of shape is refused in one line."""
        from plumetrace.learning.checkpoint import fit_error, load_model

        model = load_model(path)
        try:
            state = self._start_state(model, columns, path)
            head = state.get("head_w")  # a missing head is load_state_dict's "Missing key" below
            if head is not None and head.shape[-1] == N_ACTIONS and self.online.n_actions == N_ACTIONS + 1:
                w, b = state["head_w"], state["head_b"]
                state["head_w"] = torch.cat([w, w.new_zeros(*w.shape[:-1], 1)], dim=-1)
                state["head_b"] = torch.cat([b, b.new_full((*b.shape[:-1], 1), float(declare_q))], dim=-1)
        except (KeyError, IndexError, RuntimeError) as exc:  # a weight missing or misshapen in the file
            raise PlumetraceError(
                f"train init_from={str(path)!r}: its weights do not fit this run's network "
                f"({type(exc).__name__}: {str(exc).splitlines()[0][:160] if str(exc) else ''})"
            ) from None
        try:
            self.online.load_state_dict(state)
        except RuntimeError as exc:
            raise PlumetraceError(
                f"train init_from={str(path)!r}: its network does not fit this run's "
                f"({fit_error(exc)}; the agents, features and learner sizes must match)"
            ) from None
        self.target.load_state_dict(state)

    def _start_state(self, model: dict, columns: list[str], path) -> dict:
        """The model file's weights as this run's network takes them (start_from)."""
        state = dict(model["state_dict"])
        theirs = saved_features(model).names(int(model["n_agents"]))
        if self.online.teammates is not None and not saved_learner(model).teammates:
            state = self._team_state(state, theirs, path)
        elif self.online.teammates is not None:
            state = self._widened_team_state(state, theirs, path)
        elif theirs != columns and int(model["n_agents"]) == self.online.n_agents:
            missing = [name for name in theirs if name not in columns]
            check(
                not missing,
                f"train init_from={str(path)!r}: the model reads inputs this run does not have "
                f"({', '.join(missing[:4])}{', ...' if len(missing) > 4 else ''})",
            )
            old = state["obs_w"]  # (k, F_theirs, embed)
            wide = old.new_zeros(old.shape[0], len(columns), old.shape[2])
            wide[:, [columns.index(name) for name in theirs]] = old
            state["obs_w"] = wide
        return state

    def _widened_team_state(self, state: dict, theirs: list[str], path) -> dict:
        """A teammate encoder's weights for this run's per-drone and swarm features: the ones it
        was trained with keep their rows, new ones (e.g. visit_global) start at zero."""
        ours, old = self.online.teammates, team_layout(theirs, 1)
        missing = [k for k in old.keys + old.swarm if k not in ours.keys + ours.swarm]
        check(
            not missing,
            f"train init_from={str(path)!r}: the model reads inputs this run does not have ({', '.join(missing[:4])})",
        )
        if (old.keys, old.swarm) == (ours.keys, ours.swarm):
            return state

        def widen(w: torch.Tensor, theirs_rows: tuple, ours_rows: tuple) -> torch.Tensor:
            out = w.new_zeros(w.shape[0], len(ours_rows), w.shape[2])
            out[:, [ours_rows.index(name) for name in theirs_rows]] = w
            return out

        state["obs_w"] = widen(state["obs_w"], old.keys + old.swarm, ours.keys + ours.swarm)
        state["mate_w"] = widen(state["mate_w"], old.keys, ours.keys)
        pair = tuple(f"mate.{k}" for k in old.keys) + tuple(f"own.{k}" for k in old.keys)
        state["pair_w"] = widen(
            state["pair_w"], pair, tuple(f"mate.{k}" for k in ours.keys) + tuple(f"own.{k}" for k in ours.keys)
        )
        return state

    def _team_state(self, state: dict, theirs: list[str], path) -> dict:
        """A teammate encoder's weights that act as agent 0 of a shared joint-input model did: its
        own block and swarm columns from agent 0's, the teammates' mean from the sum of the others'
        (exact for two drones), the agent index folded into the bias, the new terms at zero."""
        check(
            state["obs_w"].shape[0] == 1 and "agent_emb" in state,
            f"train init_from={str(path)!r}: a teammate encoder starts only from a shared network",
        )
        team, old = self.online.teammates, state.pop("obs_w")[0]  # (F_theirs, embed)
        source = team_layout(theirs, len(state["agent_emb"]))
        zero = old.new_zeros(old.shape[1])

        def row(drone: int, key: str) -> torch.Tensor:
            return old[source.blocks[drone, source.keys.index(key)]] if key in source.keys else zero

        swarm = {name: old[i] for name, i in zip(source.swarm, source.swarm_columns)}
        own = [row(0, k) for k in team.keys] + [swarm.get(name, zero) for name in team.swarm]
        state["obs_w"] = torch.stack(own)[None]
        state["mate_w"] = torch.stack(
            [sum((row(j, k) for j in range(1, len(source.blocks))), zero) for k in team.keys]
        )[None]
        state["obs_b"] = state["obs_b"] + state.pop("agent_emb")[0]
        fresh = self.online.state_dict()
        for name in ("pair_w", "pair_b"):
            state[name] = fresh[name]
        state["mix_w"], state["count_w"] = torch.zeros_like(fresh["mix_w"]), torch.zeros_like(fresh["count_w"])
        return state

    def update(self, batch: SequenceBatch) -> dict:
        """One gradient step on ``batch`` and a soft target update; returns scalar metrics."""
        cfg = self.config
        if self.device.type != "cpu":
            batch = batch.to(self.device)
        q_all, _ = self.online(batch.obs, batch.prev_action)  # (N, B, L + 1, A)
        q_sa = q_all[:, :, :-1].gather(-1, batch.action.unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            q_tgt, _ = self.target(batch.obs, batch.prev_action)
            mask = batch.next_mask if cfg.mask_invalid else None
            values = bootstrap_values(q_all[:, :, 1:].detach(), q_tgt[:, :, 1:], cfg.double, mask)
            y = n_step_targets(
                batch.reward * cfg.reward_scale, batch.terminated, batch.end, batch.valid, values, cfg.gamma, cfg.n_step
            )
        m = batch.loss_mask.float()
        err = q_sa - y
        per = err.pow(2) if cfg.loss == "mse" else torch.nn.functional.huber_loss(q_sa, y, reduction="none", delta=1.0)
        per_agent = (per * m).sum(dim=(1, 2)) / m.sum(dim=(1, 2)).clamp(min=1.0)
        loss = per_agent.sum()
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.online.parameters(), cfg.grad_clip)
        self.optimizer.step()
        self.soft_update()
        self.n_updates += 1
        count = m.sum().clamp(min=1.0)
        return {
            "loss": float(per_agent.detach().mean()),
            "q_mean": float((q_sa.detach() * m).sum() / count),
            "td_abs": float((err.detach().abs() * m).sum() / count),
        }

    def update_rollout(self, batch: RolloutBatch) -> dict:
        """One gradient step on (a minibatch of) a rollout with Q(lambda) targets (learning/batches.py)."""
        cfg = self.config
        if self.device.type != "cpu":
            batch = batch.to(self.device)
        N = self.online.n_agents
        x = batch.obs.unsqueeze(0).expand(N, -1, -1, -1)  # (N, B, T + 1, F)
        prev = batch.prev_action.permute(2, 0, 1)  # (N, B, T + 1)
        aux = cfg.source_head > 0 and batch.sources is not None
        q_all, _, *outputs = self.online.unroll(x, prev, batch.start, (batch.h0, batch.c0), outputs=aux)
        action = batch.action.permute(2, 0, 1)  # (N, B, T)
        q_sa = q_all[:, :, :-1].gather(-1, action.unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            next_q = batch.next_q.permute(2, 0, 1, 3)  # acting network's, (N, B, T, A)
            if cfg.double:
                online = q_all[:, :, 1:].detach()
                if cfg.mask_invalid:
                    online = online.masked_fill(~batch.next_mask.permute(2, 0, 1, 3), NEG)
                values = next_q.gather(-1, online.argmax(dim=-1, keepdim=True)).squeeze(-1)
            else:
                values = next_q.max(dim=-1).values
            cut = batch.end & ~batch.terminated  # truncated: the real last state's value
            values = torch.where(cut.unsqueeze(0), batch.end_q.permute(2, 0, 1, 3).max(dim=-1).values, values)

            def per_agent(a):  # the global reward is every agent's
                return a.unsqueeze(0).expand(N, *a.shape)

            y = lambda_returns(
                per_agent(batch.reward * cfg.reward_scale),
                per_agent(batch.terminated),
                per_agent(batch.end),
                values,
                cfg.gamma,
                cfg.lam,
            )  # (N, B, T)
        err = q_sa - y
        per = err.pow(2) if cfg.loss == "mse" else torch.nn.functional.huber_loss(q_sa, y, reduction="none", delta=1.0)
        loss = per.mean(dim=(1, 2)).sum()  # per agent, summed (shared weights get every agent's gradient)
        source_loss = source_cross_entropy(self.online, outputs[0][:, :, :-1], batch.sources) if aux else None
        if aux:
            loss = loss + cfg.source_head * source_loss
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.online.parameters(), cfg.grad_clip)
        self.optimizer.step()
        if cfg.average_policy:
            self.soft_update()
        self.n_updates += 1
        metrics = {
            "loss": float(per.detach().mean()),
            "q_mean": float(q_sa.detach().mean()),
            "td_abs": float(err.detach().abs().mean()),
        }
        return {**metrics, "source_loss": float(source_loss.detach())} if aux else metrics

    @property
    def policy_network(self) -> QNetwork:
        """The network that is validated and saved: the online one, or its average (average_policy)."""
        return self.target if self.config.average_policy else self.online

    @torch.no_grad()
    def soft_update(self) -> None:
        """theta^- <- tau theta + (1 - tau) theta^-, for every agent's parameters."""
        torch._foreach_lerp_(list(self.target.parameters()), list(self.online.parameters()), self.config.tau)

    def state_dict(self) -> dict:
        return {
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "n_updates": self.n_updates,
        }

    def load_state_dict(self, data: dict) -> None:
        """Continue from ``state_dict``'s data; a missing part is a one-line error naming it."""
        check(isinstance(data, dict), f"the checkpoint's learner is a {type(data).__name__}, not a table")
        for key in ("online", "target", "optimizer", "n_updates"):
            check(key in data, f"the checkpoint's learner has no {key!r}")
        check(
            type(data["n_updates"]) is int and data["n_updates"] >= 0,
            f"the checkpoint's learner n_updates={data['n_updates']!r} must be an integer >= 0",
        )
        self.online.load_state_dict(data["online"])
        self.target.load_state_dict(data["target"])
        self.optimizer.load_state_dict(data["optimizer"])
        self.n_updates = int(data["n_updates"])


def source_cross_entropy(network: QNetwork, y: torch.Tensor, sources: torch.Tensor) -> torch.Tensor:
    """The source head's loss: per axis, the cross-entropy of its softmax over the axis's cells
    against the unfound sources' coordinates (each unfound source an equal share), averaged over
    the agents, the steps with an unfound source and the axes. y (N, B, T, H) LSTM outputs,
    sources (B, T, M, 3) int64 cells in the learner's frame, -1 where found."""
    logits = network.source_logits(y)  # (N, B, T, nx + ny + nz)
    unfound = (sources[..., 0] >= 0).to(y.dtype)  # (B, T, M)
    count = unfound.sum(dim=-1)  # (B, T)
    total, start = y.new_zeros(()), 0
    for axis, size in enumerate(network.source_axes):
        logp = torch.log_softmax(logits[..., start : start + size], dim=-1)  # (N, B, T, size)
        start += size
        coord = sources[..., axis].clamp(min=0)  # (B, T, M)
        picked = logp.gather(-1, coord.unsqueeze(0).expand(logp.shape[0], -1, -1, -1))  # (N, B, T, M)
        total = total - (picked * unfound).sum(dim=-1).div(count.clamp(min=1.0)).mean(dim=0).sum()
    steps = (count > 0).sum().clamp(min=1)
    return total / (steps * len(network.source_axes))


def make_network(
    config: LearnerConfig,
    n_agents: int,
    n_features: int,
    seed: int = 0,
    columns: list[str] | None = None,
    grid_shape: tuple = (),
    n_actions: int = N_ACTIONS,
) -> QNetwork:
    """The stacked per-agent Q-network a LearnerConfig describes; the teammate encoder reads its
    drones' blocks from the feature ``columns`` (FeatureSpec.names), the source head (with
    source_head) has one logit per cell of each axis of ``grid_shape``; ``n_actions`` Q-values
    per agent (the task's: 7 in the declare task)."""
    teammates = None
    if config.teammates:
        check(
            columns is not None and len(columns) == n_features,
            "the teammate encoder needs the names of the input columns",
        )
        teammates = team_layout(columns, n_agents)
    return QNetwork(
        n_agents,
        n_features,
        hidden=config.hidden,
        embed=config.embed,
        action_embed=config.action_embed,
        recurrent=config.recurrent,
        action_input=config.action_input,
        seed=seed,
        shared=config.shared,
        layer_norm=config.layer_norm,
        teammates=teammates,
        source_axes=tuple(grid_shape) if config.source_head else (),
        n_actions=n_actions,
    )


def learner_features(config: LearnerConfig, found_count: bool) -> FeatureSpec:
    """The inputs a learner with ``config`` reads; ``found_count``: the task tells the found count."""
    return FeatureSpec(
        found_count=bool(found_count),
        delta=config.delta_features,
        visits=config.visit_features,
        visit_reach=config.visit_reach,
        visit_global=config.visit_global,
        faults=config.fault_features,
        wind_frame=config.wind_frame,
        evidence_top=config.evidence_top,
    )


def saved_learner(model: dict) -> LearnerConfig:
    """The LearnerConfig of a model file (load_model): settings it lacks take their defaults (off),
    settings this version no longer has are ignored."""
    known = {f.name for f in dataclasses.fields(LearnerConfig)}
    return LearnerConfig(**{k: v for k, v in model["learner"].items() if k in known})


def saved_features(model: dict) -> FeatureSpec:
    """The FeatureSpec of a model file: the one it stores, or, for a file written before model
    files stored it, the one its learner settings and found count imply."""
    if "features" in model:
        return FeatureSpec.from_dict(model["features"])
    return learner_features(saved_learner(model), bool(model["found_count"]))
