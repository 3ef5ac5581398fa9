"""The one recurrent Q-learner behind DQN, DRQN, DDRQN, ADRQN and ADDRQN (three flags).

    learner = QLearner(LearnerConfig(), n_agents=2, n_features=12, seed=0)
    metrics = learner.update(batch)          # one gradient step for every agent + soft target update
    metrics = learner.update_rollout(batch)  # the rollout path: Q(lambda) on a fresh rollout

Each agent i has its own online network Q_i and target network Q_i^- (stacked, see networks.py)
and its own mini-batch. The loss is the paper's mean squared TD error (Eq. loss-function) over
the unmasked transitions of each agent's windows, summed over agents (their parameters are
disjoint, so each agent's gradient is its own loss's); Adam; then the soft update
theta^- <- tau theta + (1 - tau) theta^-. The learner returns metrics and never logs.

The rollout path (learning/rollout.py) needs no target network: its bootstrap values are the
Q-values the acting network gave while it collected the rollout.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch

from plumetrace.errors import PlumetraceError, check
from plumetrace.learning.networks import QNetwork
from plumetrace.learning.demos import DemoBatch
from plumetrace.learning.replay import SequenceBatch
from plumetrace.learning.rollout import RolloutBatch
from plumetrace.learning.targets import NEG, bootstrap_values, lambda_returns, n_step_targets

LOSSES = ("mse", "huber")


@dataclass(frozen=True)
class LearnerConfig:
    """Network and update settings of the Q-learner (presets in presets/learners.toml)."""

    recurrent: bool = True
    """LSTM over the action-observation history (else a feed-forward layer on the current input)."""
    double: bool = True
    """Double-Q target (online argmax, target value; Eq. ddrqn-loss) instead of the target max."""
    action_input: bool = True
    """Feed the agent's previous action (embedded one-hot) to the network (paper Fig. 3)."""
    hidden: int = 1024
    """LSTM (or dense) hidden units per agent (paper: 1024)."""
    embed: int = 64
    """Observation embedding units per agent."""
    action_embed: int = 16
    """Previous-action embedding units per agent (with action_input)."""
    lr: float = 0.001
    """Adam learning rate (paper: 0.001)."""
    gamma: float = 0.999
    """Discount factor (paper: 0.999)."""
    tau: float = 0.01
    """Soft target update rate (paper: 0.01)."""
    batch_size: int = 768
    """Windows per agent per update (paper: 768)."""
    seq_len: int = 75
    """Trained transitions per window (paper: 75)."""
    burn_in: int = 0
    """Extra leading transitions per window that only warm up the LSTM state (0: zero state)."""
    n_step: int = 1
    """Return horizon of the targets (1 = the paper's one-step target)."""
    loss: str = "mse"
    """TD loss: "mse" (the paper's) or "huber"."""
    grad_clip: float = 0.0
    """Clip the global gradient norm to this value (0 = off, the paper)."""
    delta_features: bool = False
    """Add each agent's change of log reading since the previous step to the input (beyond the paper)."""
    mask_invalid: bool = False
    """Leave moves off the grid out of greedy choices, exploration and targets (beyond the paper)."""
    visit_features: bool = False
    """Tell each agent which of its moves lead to cells the swarm has visited (features.py; beyond the paper)."""
    visit_reach: int = 1
    """With visit_features: also the visited share of the cells 2..visit_reach moves away per direction."""
    visit_global: bool = False
    """With visit_features: also the visited share of the half-grid beyond each move (features.py; issue 13)."""
    fault_features: bool = False
    """Tell each agent every drone's alive flag and message age (docs/faults.md; all alive and
    current when the task has no faults), so a model can work on after a teammate fails."""
    shared: bool = False
    """One network for every agent, with a learned agent-index embedding (beyond the paper)."""
    teammates: bool = False
    """With shared: the permutation-invariant teammate encoder instead of the agent index and the
    joint input layer (networks.py), so one model acts for any team size (docs/faults.md)."""
    layer_norm: bool = False
    """LayerNorm on the embedding and the LSTM output, as in PQN (beyond the paper)."""
    wind_frame: bool = False
    """Observe and act in the wind's frame, turned by the anemometer's heading (learning/frame.py)."""
    lam: float = 0.65
    """lambda of the Q(lambda) targets of the rollout path (the replay path uses n_step)."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this in the targets (the task's reward is reported unscaled)."""
    average_policy: bool = False
    """Validate and save the Polyak average of the online weights (the target network, rate tau)
    instead of the latest weights: a steadier greedy policy (beyond the paper)."""
    demo_weight: float = 1.0
    """Weight of the large-margin demonstration loss (DQfD) beside the TD loss (with demonstrations)."""
    demo_margin: float = 0.1
    """Margin by which a demonstrated move must beat every other move's Q-value."""

    def __post_init__(self) -> None:
        for name in ("hidden", "embed", "action_embed", "batch_size", "seq_len", "n_step", "visit_reach"):
            value = getattr(self, name)
            check(isinstance(value, int) and value >= 1, f"learner {name}={value!r} must be an integer >= 1")
        check(isinstance(self.burn_in, int) and self.burn_in >= 0,
              f"learner burn_in={self.burn_in!r} must be an integer >= 0")
        check(math.isfinite(self.lr) and self.lr > 0, f"learner lr={self.lr!r} must be > 0")
        check(0 <= self.gamma <= 1, f"learner gamma={self.gamma!r} must be in [0, 1]")
        check(0 < self.tau <= 1, f"learner tau={self.tau!r} must be in (0, 1]")
        check(self.loss in LOSSES, f"learner loss={self.loss!r} is not one of {', '.join(LOSSES)}")
        check(self.grad_clip >= 0, f"learner grad_clip={self.grad_clip!r} must be >= 0")
        check(0 <= self.lam <= 1, f"learner lam={self.lam!r} must be in [0, 1]")
        for name in ("demo_weight", "demo_margin"):
            value = getattr(self, name)
            check(math.isfinite(value) and value >= 0, f"learner {name}={value!r} must be >= 0")
        check(math.isfinite(self.reward_scale) and self.reward_scale > 0,
              f"learner reward_scale={self.reward_scale!r} must be > 0")
        check(self.visit_features or not self.visit_global, "learner visit_global=true needs visit_features=true")
        check(self.shared or not self.teammates, "learner teammates=true needs shared=true (one network for all)")


def epsilon_at(episode: float, explore_episodes: int, eps_max: float, eps_min: float, decay: float) -> float:
    """Exploration rate after ``episode`` finished episodes: 1 during the T_init exploration
    episodes, then Eq. (e-decay): eps_min + (eps_max - eps_min) exp(-(t - T_init) / lambda)."""
    if episode < explore_episodes:
        return 1.0
    return eps_min + (eps_max - eps_min) * math.exp(-(episode - explore_episodes) / decay)


class QLearner:
    """Online and target networks of every agent, and their optimiser."""

    def __init__(self, config: LearnerConfig, n_agents: int, n_features: int, seed: int = 0,
                 device: str = "cpu", columns: list[str] | None = None):
        self.config = config
        self.device = torch.device(device)
        self.online = make_network(config, n_agents, n_features, seed, columns).to(self.device)
        self.target = copy.deepcopy(self.online)
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=config.lr)
        self.n_updates = 0

    def start_from(self, path, columns: list[str]) -> None:
        """Online and target weights from a model file (fine-tuning). ``columns`` names this run's
        input features (features.feature_names); a model trained with fewer of them (e.g. without
        fault features) starts with zero weights on the new ones, so it first acts exactly as it
        did. Any other difference of shape is refused in one line."""
        from plumetrace.learning.checkpoint import load_model
        from plumetrace.envs.features import columns_of

        model = load_model(path)
        cfg, state = model["learner"], dict(model["state_dict"])
        theirs = columns_of(cfg, int(model["n_agents"]), bool(model["found_count"]))
        if self.online.teammates is not None and not cfg.get("teammates"):
            state = self._team_state(state, theirs, path)
        elif self.online.teammates is not None:
            state = self._widened_team_state(state, theirs, path)
        elif theirs != columns and int(model["n_agents"]) == self.online.n_agents:
            missing = [name for name in theirs if name not in columns]
            check(not missing, f"train init_from={str(path)!r}: the model reads inputs this run does not have "
                               f"({', '.join(missing[:4])}{', ...' if len(missing) > 4 else ''})")
            old = state["obs_w"]  # (k, F_theirs, embed)
            wide = old.new_zeros(old.shape[0], len(columns), old.shape[2])
            wide[:, [columns.index(name) for name in theirs]] = old
            state["obs_w"] = wide
        try:
            self.online.load_state_dict(state)
        except RuntimeError as exc:
            first = str(exc).splitlines()[0].rstrip(":. ")
            raise PlumetraceError(f"train init_from={str(path)!r}: its network does not fit this run's "
                                  f"({first}; the agents, features and learner sizes must match)") from None
        self.target.load_state_dict(state)

    def _widened_team_state(self, state: dict, theirs: list[str], path) -> dict:
        """A teammate encoder's weights for this run's per-drone and swarm features: the ones it
        was trained with keep their rows, new ones (e.g. visit_global) start at zero."""
        from plumetrace.envs.features import team_layout

        ours, old = self.online.teammates, team_layout(theirs, 1)
        missing = [k for k in old.keys + old.swarm if k not in ours.keys + ours.swarm]
        check(not missing, f"train init_from={str(path)!r}: the model reads inputs this run does not have "
                           f"({', '.join(missing[:4])})")
        if (old.keys, old.swarm) == (ours.keys, ours.swarm):
            return state

        def widen(w: torch.Tensor, theirs_rows: tuple, ours_rows: tuple) -> torch.Tensor:
            out = w.new_zeros(w.shape[0], len(ours_rows), w.shape[2])
            out[:, [ours_rows.index(name) for name in theirs_rows]] = w
            return out

        state["obs_w"] = widen(state["obs_w"], old.keys + old.swarm, ours.keys + ours.swarm)
        state["mate_w"] = widen(state["mate_w"], old.keys, ours.keys)
        pair = tuple(f"mate.{k}" for k in old.keys) + tuple(f"own.{k}" for k in old.keys)
        state["pair_w"] = widen(state["pair_w"], pair, tuple(f"mate.{k}" for k in ours.keys)
                                + tuple(f"own.{k}" for k in ours.keys))
        return state

    def _team_state(self, state: dict, theirs: list[str], path) -> dict:
        """A teammate encoder's weights that act as agent 0 of a shared joint-input model did: its
        own block and swarm columns from agent 0's, the teammates' mean from the sum of the others'
        (exact for two drones), the agent index folded into the bias, the new terms at zero."""
        check(state["obs_w"].shape[0] == 1 and "agent_emb" in state,
              f"train init_from={str(path)!r}: a teammate encoder starts only from a shared network")
        from plumetrace.envs.features import team_layout

        team, old = self.online.teammates, state.pop("obs_w")[0]  # (F_theirs, embed)
        source = team_layout(theirs, len(state["agent_emb"]))
        zero = old.new_zeros(old.shape[1])

        def row(drone: int, key: str) -> torch.Tensor:
            return old[source.blocks[drone, source.keys.index(key)]] if key in source.keys else zero

        swarm = {name: old[i] for name, i in zip(source.swarm, source.swarm_columns)}
        state["obs_w"] = torch.stack([row(0, k) for k in team.keys] + [swarm.get(name, zero) for name in team.swarm])[None]
        state["mate_w"] = torch.stack([sum((row(j, k) for j in range(1, len(source.blocks))), zero)
                                       for k in team.keys])[None]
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
            y = n_step_targets(batch.reward * cfg.reward_scale, batch.terminated, batch.end, batch.valid, values, cfg.gamma,
                               cfg.n_step)
        m = batch.loss_mask.float()
        err = q_sa - y
        per = err.pow(2) if cfg.loss == "mse" else torch.nn.functional.huber_loss(
            q_sa, y, reduction="none", delta=1.0)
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
        return {"loss": float(per_agent.detach().mean()), "q_mean": float((q_sa.detach() * m).sum() / count),
                "td_abs": float((err.detach().abs() * m).sum() / count)}

    def update_rollout(self, batch: RolloutBatch, demos: "DemoBatch | None" = None) -> dict:
        """One gradient step on (a minibatch of) a rollout with Q(lambda) targets (rollout.py),
        plus the large-margin loss on a batch of demonstrated episodes when given."""
        cfg = self.config
        if self.device.type != "cpu":
            batch = batch.to(self.device)
        N = self.online.n_agents
        x = batch.obs.unsqueeze(0).expand(N, -1, -1, -1)  # (N, B, T + 1, F)
        prev = batch.prev_action.permute(2, 0, 1)  # (N, B, T + 1)
        q_all, _ = self.online.unroll(x, prev, batch.start, (batch.h0, batch.c0))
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
            per_agent = (lambda a: a.unsqueeze(0).expand(N, *a.shape))  # the global reward is every agent's
            y = lambda_returns(per_agent(batch.reward * cfg.reward_scale), per_agent(batch.terminated),
                               per_agent(batch.end), values, cfg.gamma, cfg.lam)  # (N, B, T)
        err = q_sa - y
        per = err.pow(2) if cfg.loss == "mse" else torch.nn.functional.huber_loss(
            q_sa, y, reduction="none", delta=1.0)
        loss = per.mean(dim=(1, 2)).sum()  # per agent, summed (shared weights get every agent's gradient)
        metrics = {}
        if demos is not None:
            margin, agree = self.demo_loss(demos)
            loss = loss + cfg.demo_weight * margin
            metrics = {"demo_margin": float(margin.detach()) / N, "demo_agree": agree}
        if batch.teacher is not None:  # DAgger: the teacher's labels of the states visited
            labels = batch.teacher.permute(2, 0, 1)  # (N, B, T)
            mask = batch.mask[:, :-1].permute(2, 0, 1, 3) if cfg.mask_invalid else None
            margin, agree = large_margin(q_all[:, :, :-1], labels.clamp(min=0), labels >= 0, cfg.demo_margin, mask)
            loss = loss + cfg.demo_weight * margin
            metrics = {"demo_margin": float(margin.detach()) / N, "demo_agree": agree}
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.online.parameters(), cfg.grad_clip)
        self.optimizer.step()
        if cfg.average_policy:
            self.soft_update()
        self.n_updates += 1
        return {"loss": float(per.detach().mean()), "q_mean": float(q_sa.detach().mean()),
                "td_abs": float(err.detach().abs().mean()), **metrics}

    def demo_loss(self, demos: "DemoBatch") -> tuple[torch.Tensor, float]:
        """DQfD's large-margin loss, summed over agents: mean over demonstrated steps of
        max_a [Q(s, a) + margin (a != a_E)] - Q(s, a_E); and the share of steps where the
        greedy move is the teacher's."""
        cfg = self.config
        if self.device.type != "cpu":
            demos = demos.to(self.device)
        N = self.online.n_agents
        x = demos.obs.unsqueeze(0).expand(N, -1, -1, -1)
        q, _ = self.online(x, demos.prev_action.permute(2, 0, 1))  # (N, D, L, A)
        valid = demos.valid.unsqueeze(0).expand(N, -1, -1)
        mask = demos.mask.permute(2, 0, 1, 3) if cfg.mask_invalid else None
        return large_margin(q, demos.action.permute(2, 0, 1), valid, cfg.demo_margin, mask)

    @property
    def policy_network(self) -> QNetwork:
        """The network that is validated and saved: the online one, or its average (average_policy)."""
        return self.target if self.config.average_policy else self.online

    @torch.no_grad()
    def soft_update(self) -> None:
        """theta^- <- tau theta + (1 - tau) theta^-, for every agent's parameters."""
        torch._foreach_lerp_(list(self.target.parameters()), list(self.online.parameters()), self.config.tau)

    def state_dict(self) -> dict:
        return {"online": self.online.state_dict(), "target": self.target.state_dict(),
                "optimizer": self.optimizer.state_dict(), "n_updates": self.n_updates}

    def load_state_dict(self, data: dict) -> None:
        self.online.load_state_dict(data["online"])
        self.target.load_state_dict(data["target"])
        self.optimizer.load_state_dict(data["optimizer"])
        self.n_updates = int(data["n_updates"])


def large_margin(q: torch.Tensor, expert: torch.Tensor, valid: torch.Tensor, margin: float,
                 mask: torch.Tensor | None = None) -> tuple[torch.Tensor, float]:
    """DQfD's large-margin loss of Q-values (N, B, T, A) against the teacher's moves (N, B, T)
    where ``valid``: per agent the mean over valid steps of max_a [Q(s, a) + margin (a != a_E)]
    - Q(s, a_E), summed over agents; and the share of valid steps whose greedy move is the
    teacher's. Illegal moves (``mask`` False) take no part."""
    if mask is not None:
        q = q.masked_fill(~mask, NEG)
    expert = expert.unsqueeze(-1)
    bonus = torch.full_like(q, margin).scatter(-1, expert, 0.0)
    gap = (q + bonus).max(dim=-1).values - q.gather(-1, expert).squeeze(-1)  # (N, B, T)
    weight = valid.float()
    per_agent = (gap * weight).sum(dim=(1, 2)) / weight.sum(dim=(1, 2)).clamp(min=1.0)
    agree = (q.argmax(-1, keepdim=True) == expert).squeeze(-1).float()
    return per_agent.sum(), float((agree * weight).sum() / weight.sum().clamp(min=1.0))


def make_network(config: LearnerConfig, n_agents: int, n_features: int, seed: int = 0,
                 columns: list[str] | None = None) -> QNetwork:
    """The stacked per-agent Q-network a LearnerConfig describes; the teammate encoder reads its
    drones' blocks from the feature ``columns`` (features.feature_names)."""
    from plumetrace.envs.features import team_layout

    teammates = None
    if config.teammates:
        check(columns is not None and len(columns) == n_features,
              "the teammate encoder needs the names of the input columns")
        teammates = team_layout(columns, n_agents)
    return QNetwork(n_agents, n_features, hidden=config.hidden, embed=config.embed,
                    action_embed=config.action_embed, recurrent=config.recurrent,
                    action_input=config.action_input, seed=seed, shared=config.shared,
                    layer_norm=config.layer_norm, teammates=teammates)
