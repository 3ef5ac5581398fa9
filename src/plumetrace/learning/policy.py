"""A trained Q-network as a Policy (policies/base.py), and loading one from a model file.

    policy = load_policy("models/addrqn-fast-n2/model.pt", task, rng)
    state = policy.initial_state(n_envs)
    actions, state = policy.act(observation, state, episode_start)

Each agent acts greedily on its own Q-values (epsilon-greedy while training, ``epsilon`` > 0,
with the policy's Generator); the joint action goes to the env. Memory per env row: every
agent's LSTM state and previous action, reset where ``episode_start`` is True.

What the network reads is the model's FeatureSpec (envs/features.py), stored in its file.

found_count: a model trained with the found count in its input needs it at test time too. If
the observation does not carry it (evaluation suites use the paper's observation), the count is
read from ``env_state.found`` -- the same number the env's observe_found_count option would
append, i.e. the drones are told how many sources have been confirmed. Nothing else of the env
state is ever read. In the declare task (TaskInfo.declare) the count is the finds so far,
the rises of ``env_state.found`` since the episode's first step (kept in the memory), over the
most sources a map of the task may have: what the swarm learns from its finds, not the count.

declare task: the network has a seventh Q-value, DECLARE (envs/declare.py), always legal;
greedy choices may declare; exploration's random actions are moves, and DECLARE only for a
share ``declare_explore`` of them (a uniform draw over 7 actions would end most exploring
episodes within a few steps, and none would never teach what declaring is worth).

evidence_top: a model with evidence features (learning/evidence.py) keeps the swarm's evidence
map per row in its memory, built from the same observations the network reads, so training and
evaluation compute it alike; a row's map starts afresh with its episode.

wind_frame: a model trained in the wind's frame (learning/frame.py) sees cells turned so that
the wind blows along +x, and its moves are turned back before they reach the env; the heading
comes from the task (TaskInfo.wind_direction, the swarm's anemometer).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from plumetrace.envs.core import N_ACTIONS, OBS_PER_AGENT
from plumetrace.envs.declare import DECLARE
from plumetrace.envs.features import FeatureSpec, action_masks, mark_visited, neighbour_visits
from plumetrace.errors import check
from plumetrace.learning.evidence import EvidenceModel, reading_level
from plumetrace.learning.frame import WindFrame
from plumetrace.learning.networks import NO_ACTION, QNetwork
from plumetrace.policies.base import TaskInfo, fault_view, split_observation

NEG = -1e9


@dataclass
class QMemory:
    """Per-row memory of a Q-policy."""

    h: torch.Tensor
    """(N, E, H) LSTM hidden state."""
    c: torch.Tensor
    """(N, E, H) LSTM cell state."""
    prev_action: np.ndarray
    """(E, N) each agent's previous action (NO_ACTION at an episode start)."""
    hold: np.ndarray | None = None
    """(E, N) steps an exploratory action is still to be repeated (explore_repeat > 1)."""
    prev_obs: np.ndarray | None = None
    """(E, obs_size) the previous raw observation (for delta features)."""
    visited: np.ndarray | None = None
    """(E, n_cells) bool cells the swarm has stood on this episode, up to the previous observation
    (for visit features)."""
    evidence: np.ndarray | None = None
    """(E, n_cells) float32 evidence map of the readings up to the previous observation, visited
    cells masked (for evidence features; learning/evidence.py)."""
    found_base: np.ndarray | None = None
    """(E,) int64 declare task: the found slots at the episode's first step (the padding of a
    map with fewer sources), so that the found count is the finds since."""


class QPolicy:
    """Epsilon-greedy joint action from N stacked per-agent Q-networks."""

    def __init__(
        self,
        network: QNetwork,
        task: TaskInfo,
        features: FeatureSpec,
        mask_invalid: bool = False,
        epsilon: float = 0.0,
        rng: np.random.Generator | None = None,
        explore_repeat: int = 1,
        novelty: float = 0.0,
        declare_explore: float = 0.0,
    ):
        check(network.n_agents == task.n_agents, f"the model has {network.n_agents} agents, the task {task.n_agents}")
        self.n_actions = N_ACTIONS + int(task.declare)
        actions = getattr(network, "n_actions", N_ACTIONS)  # (a stand-in without a head: the moves)
        check(
            actions == self.n_actions,
            f"the model has {actions} actions, the task {self.n_actions} "
            f"({'declare: 6 moves and DECLARE' if task.declare else 'paper: 6 moves'})",
        )
        self.declare_explore = float(declare_explore)
        check(
            0 <= self.declare_explore < 1 and (task.declare or not self.declare_explore),
            f"declare_explore {declare_explore!r} must be in [0, 1), and 0 outside the declare task",
        )
        self.network, self.task = network, task
        self.features, self.mask_invalid = features, bool(mask_invalid)
        self.epsilon = float(epsilon)
        self.explore_repeat = int(explore_repeat)
        self.novelty = float(novelty)
        check(self.novelty >= 0 and np.isfinite(self.novelty), f"novelty {novelty!r} must be a number >= 0")
        check(
            self.novelty == 0 or features.visits, "novelty needs a model with visit features (learner.visit_features)"
        )
        self._near = []  # with novelty: the visit_near columns of the features, drone by drone
        if self.novelty:
            names = features.names(task.n_agents)
            self._near = [names.index(f"a{i}.visit_near{m}") for i in range(task.n_agents) for m in range(N_ACTIONS)]
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.frame = WindFrame(task.wind_direction, task.grid_shape, enabled=features.wind_frame)
        self.evidence = None
        if features.evidence_top:  # in the learner's frame, where the wind blows what is left of its heading
            heading = task.wind_direction - 90.0 * self.frame.turns
            self.evidence = EvidenceModel(
                self.frame.grid_shape, task.cell_size, task.scheme, heading, features.evidence_top
            )
        self._last_map = None  # (observation, previous map, first rows, map): inputs' map for advance

    @property
    def rows_first_rng(self) -> bool:
        """Every draw of ``_explore`` has the episode rows first, so the evaluation runner may key
        them per episode (evaluation.runner): an epsilon-greedy result then does not depend on
        the batch layout."""
        return self.epsilon > 0

    def initial_state(self, n_envs: int) -> QMemory:
        h, c = self.network.initial_state(n_envs)
        n = self.task.n_agents
        return QMemory(
            h,
            c,
            np.full((n_envs, n), NO_ACTION, dtype=np.int64),
            np.zeros((n_envs, n), dtype=np.int64),
            found_base=np.zeros(n_envs, dtype=np.int64) if self.task.declare else None,
        )

    def select_rows(self, state: QMemory, keep: np.ndarray) -> QMemory:
        """The memory of the rows ``keep`` only, in order (the runner drops finished episodes)."""
        idx = torch.from_numpy(np.asarray(keep, dtype=np.int64)).to(state.h.device)

        def pick(a):
            return None if a is None else a[keep]

        return QMemory(
            state.h[:, idx],
            state.c[:, idx],
            state.prev_action[keep],
            pick(state.hold),
            pick(state.prev_obs),
            pick(state.visited),
            pick(state.evidence),
            pick(state.found_base),
        )

    def inputs(self, observation: np.ndarray, memory: QMemory, episode_start: np.ndarray, env_state=None):
        """Network input and legal-move masks, both in the learner's frame: features (E, F)
        (FeatureSpec.scale of the observation turned into the wind frame) and masks
        (E, N, 6). The memory's previous observation and visited cells feed the delta and visit
        features; rows where ``episode_start`` is True start afresh."""
        n, found, spec = self.task.n_agents, None, self.features
        first = np.asarray(episode_start, dtype=bool)
        if spec.found_count:
            per_drone = n * OBS_PER_AGENT + 2 * n * int(self.task.faults)  # faults add alive flags and ages
            if observation.shape[1] == per_drone + 1:
                found = observation[:, -1]
            elif self.task.declare:
                found = self._finds(memory, first, env_state)
            else:
                check(env_state is not None, "this model needs the found count (env_state) to act")
                found = env_state.found.sum(axis=1)
        previous = None
        if spec.delta:
            previous = observation if memory.prev_obs is None else memory.prev_obs
            first = first | (memory.prev_obs is None)
        visits = None
        if spec.visits:
            _, cells = split_observation(observation, n)
            visits = neighbour_visits(
                self._visited(memory, first, cells),
                cells,
                self.task.grid_shape,
                self.frame.world_action,
                spec.visit_reach,
                spec.visit_global,
            )
        framed = self.frame.observation(observation, n)
        evidence = None
        if spec.evidence_top:
            start = np.asarray(episode_start, dtype=bool)
            evidence = self.evidence.summary(
                self._evidence(memory, start, observation, framed), split_observation(framed, n)[1]
            )
        features = spec.scale(
            framed, n, self.frame.grid_shape, self.task.n_sources, found, previous, first, visits, evidence
        )
        masks = action_masks(framed, n, self.frame.grid_shape)
        if self.task.declare:  # DECLARE is always legal
            masks = np.concatenate([masks, np.ones((*masks.shape[:2], 1), dtype=bool)], axis=-1)
        return features, masks

    def _finds(self, memory: QMemory, first: np.ndarray, env_state) -> np.ndarray:
        """(E,) declare task: sources found since the episode's first step (its ``first`` rows
        set the memory's base, in place: the slots found then are a map's padding)."""
        check(env_state is not None, "this model needs the found count (env_state) to act")
        found = env_state.found.sum(axis=1)
        memory.found_base[first] = found[first]
        return found - memory.found_base

    def _evidence(self, memory: QMemory, start: np.ndarray, observation: np.ndarray, framed: np.ndarray):
        """The evidence map (E, n_cells) with the readings of ``observation`` added, afresh where
        ``start``; the memory's map is left as it was. The last one is kept, so that ``advance``
        right after ``inputs`` on the same observation and memory does not compute it again."""
        last = self._last_map
        if last is not None and last[0] is observation and last[1] is memory.evidence:
            if np.array_equal(last[2], start):
                return last[3]
        n = self.task.n_agents
        if memory.evidence is None:
            evidence, first = np.zeros((len(observation), self.evidence.n_cells), np.float32), np.ones_like(start)
        else:
            evidence, first = memory.evidence.copy(), start
        readings, cells = split_observation(framed, n)
        levels = reading_level(readings)
        if self.task.faults:  # a failed drone's or a stale message's reading was counted already, or is none
            levels = np.where(fault_view(observation, n)[1], levels, len(self.evidence.table) - 1)
        self.evidence.advance(evidence, levels, cells, first)
        self._last_map = (observation, memory.evidence, start.copy(), evidence)
        return evidence

    def _visited(self, memory: QMemory, first: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """The swarm's visited cells including ``cells`` (E, N, 3), afresh where ``first``."""
        if memory.visited is None:
            visited = np.zeros((len(cells), int(np.prod(self.task.grid_shape))), dtype=bool)
        else:  # one copy per step (the map is E x n_cells: this is on the acting hot path)
            visited = memory.visited.copy()
            visited[first] = False
        return mark_visited(visited, cells, self.task.grid_shape, copy=False)

    def advance(self, memory: QMemory, observation: np.ndarray, episode_start: np.ndarray) -> QMemory:
        """The memory's observation history moved on past ``observation`` (no network call)."""
        start = np.asarray(episode_start, dtype=bool)
        visited = evidence = None
        if self.features.visits:
            visited = self._visited(memory, start, split_observation(observation, self.task.n_agents)[1])
        if self.features.evidence_top:
            framed = self.frame.observation(observation, self.task.n_agents)
            evidence = self._evidence(memory, start, observation, framed)
        return QMemory(
            memory.h, memory.c, memory.prev_action, memory.hold, observation, visited, evidence, memory.found_base
        )

    def act(self, observation: np.ndarray, state: QMemory, episode_start: np.ndarray, env_state=None):
        features, masks = self.inputs(observation, state, episode_start, env_state)
        actions, state = self.act_features(features, masks, state, episode_start, observation)
        return self.frame.to_world(actions), state

    @torch.no_grad()
    def act_features(
        self,
        features: np.ndarray,
        masks: np.ndarray,
        state: QMemory,
        episode_start: np.ndarray,
        observation: np.ndarray | None = None,
        with_q: bool = False,
    ):
        """Frame actions (E, N) for already prepared ``inputs`` and the new memory; the raw
        ``observation`` is kept as the next step's previous one (delta features). With
        ``with_q`` also the greedy Q-values (E, N, 6) float32, illegal moves at NEG when masked."""
        start = np.asarray(episode_start, dtype=bool)
        state = _restarted(state, start)
        q, (h, c) = self._q(features, masks, state)
        actions = (
            q.argmax(axis=-1)
            if not self.novelty
            else novel_greedy(q, self._seen(features, q.shape), masks, self.novelty)
        )
        hold = np.zeros_like(actions) if state.hold is None else np.where(start[:, None], 0, state.hold)
        if self.epsilon > 0:
            actions, hold = self._explore(actions, masks, state.prev_action, hold)
        actions = actions.astype(np.int64)
        memory = (
            self.advance(
                QMemory(h, c, actions.copy(), hold, state.prev_obs, state.visited, state.evidence, state.found_base),
                observation,
                start,
            )
            if observation is not None
            else QMemory(h, c, actions.copy(), hold, found_base=state.found_base)
        )
        return (actions, q, memory) if with_q else (actions, memory)

    @torch.no_grad()
    def q_values(
        self, features: np.ndarray, masks: np.ndarray, state: QMemory, episode_start: np.ndarray | None = None
    ) -> np.ndarray:
        """Greedy Q-values (E, N, 6) of prepared inputs, the memory left as it was: the bootstrap
        values of a state no action is taken in yet (a truncated episode's last state, the state
        a rollout stops in)."""
        if episode_start is not None:
            state = _restarted(state, np.asarray(episode_start, dtype=bool))
        return self._q(features, masks, state)[0]

    def _seen(self, features: np.ndarray, shape: tuple) -> np.ndarray:
        """(E, N, A) the moves into cells the swarm has stood on (visit_near), DECLARE as seen."""
        seen = features[:, self._near].reshape(*shape[:2], N_ACTIONS) > 0.5
        if self.task.declare:
            seen = np.concatenate([seen, np.ones((*shape[:2], 1), dtype=bool)], axis=-1)
        return seen

    def _q(self, features: np.ndarray, masks: np.ndarray, state: QMemory):
        """Q-values (E, N, 6) as NumPy (illegal moves at NEG when masked) and the new (h, c)."""
        N = self.task.n_agents
        device = state.h.device  # the network's (a trainer may keep it on a GPU)
        x = torch.from_numpy(features).to(device).unsqueeze(0).expand(N, -1, -1)
        prev = torch.from_numpy(state.prev_action.T.copy()).to(device)
        q, (h, c) = self.network.step(x, prev, (state.h, state.c))
        q = q.cpu().numpy().transpose(1, 0, 2)  # (E, N, A)
        if self.mask_invalid:
            q = np.where(masks, q, NEG)
        return q, (h, c)

    def _explore(self, greedy, masks, prev, hold):
        """Epsilon-greedy; with explore_repeat z > 1, epsilon-z-greedy (Dabney et al. 2020): a
        random action, once drawn, is repeated for a uniform 1..z steps (redrawn if it would
        leave the grid). A fixed number of draws per step keeps runs reproducible."""
        rng = self.rng
        start_new = (hold == 0) & (rng.random(greedy.shape) < self.epsilon)
        duration = rng.integers(1, self.explore_repeat + 1, size=greedy.shape)
        if self.mask_invalid:  # moves only (DECLARE's column left out)
            moves = masks[..., :N_ACTIONS]
            random_actions = np.where(moves, rng.random(moves.shape), -1.0).argmax(axis=-1)
        else:
            random_actions = rng.integers(N_ACTIONS, size=greedy.shape)
        if self.declare_explore:  # declare task: a share of the random actions declare
            random_actions = np.where(rng.random(greedy.shape) < self.declare_explore, DECLARE, random_actions)
        holding = hold > 0
        keep = holding & (prev < N_ACTIONS)
        if self.mask_invalid:
            legal = np.take_along_axis(masks, np.minimum(prev, N_ACTIONS - 1)[..., None], axis=-1)[..., 0]
            keep &= legal
        actions = np.where(start_new | (holding & ~keep), random_actions, greedy)
        actions = np.where(keep, prev, actions)
        hold = np.where(start_new, duration - 1, np.where(holding, hold - 1, 0))
        return actions, hold


def novel_greedy(q: np.ndarray, seen: np.ndarray, masks: np.ndarray, novelty: float) -> np.ndarray:
    """(E, N) moves: among the legal moves whose Q-value is within ``novelty`` of the best, the
    best one into a cell the swarm has not stood on (``seen`` (E, N, 6): visited or off the grid);
    the greedy move where there is none. A loop-breaking rule for acting (docs/learning.md)."""
    fresh = (q >= q.max(axis=-1, keepdims=True) - novelty) & ~seen & masks
    return np.where(fresh.any(axis=-1), np.where(fresh, q, -np.inf).argmax(axis=-1), q.argmax(axis=-1))


def _restarted(state: QMemory, start: np.ndarray) -> QMemory:
    """The memory with the rows where an episode starts set back to their initial values."""
    if not start.any():
        return state
    keep = torch.from_numpy(~start).float().view(1, -1, 1).to(state.h.device)
    return QMemory(
        state.h * keep,
        state.c * keep,
        np.where(start[:, None], NO_ACTION, state.prev_action),
        state.hold,
        state.prev_obs,
        state.visited,
        state.evidence,
        state.found_base,
    )


def load_policy(
    path,
    task: TaskInfo,
    rng: np.random.Generator | None = None,
    epsilon: float = 0.0,
    threads: int | None = 1,
    novelty: float = 0.0,
) -> QPolicy:
    """The greedy (or epsilon-greedy) Policy of a model file written by the trainer; with
    ``novelty`` > 0, greedy with the loop-breaking rule of ``novel_greedy``.

    Sets torch's CPU threads to ``threads`` (None: leave them): acting is many tiny matmuls, for
    which one thread beats several on a busy machine."""
    from plumetrace.learning.checkpoint import load_model, load_weights
    from plumetrace.learning.qlearner import make_network, saved_features, saved_learner

    if threads is not None:
        torch.set_num_threads(int(threads))

    model = load_model(path)
    learner, features = saved_learner(model), saved_features(model)
    check(
        int(model["n_agents"]) == task.n_agents or learner.teammates,
        f"model {str(path)!r} was trained for {model['n_agents']} agents; the task has {task.n_agents} "
        f"(only a model with the teammate encoder acts for another team size)",
    )
    check(
        tuple(model["grid_shape"]) == tuple(task.grid_shape),
        f"model {str(path)!r} was trained on grid {tuple(model['grid_shape'])}; the task's is {task.grid_shape}",
    )
    columns = features.names(task.n_agents)
    n_actions = int(model.get("n_actions", N_ACTIONS))
    check(
        n_actions == N_ACTIONS + int(task.declare),
        f"model {str(path)!r} was trained for the {'declare' if n_actions > N_ACTIONS else 'paper'} task "
        f"({n_actions} actions); the suite's task is {'declare' if task.declare else 'paper'}",
    )
    network = make_network(
        learner, task.n_agents, len(columns), columns=columns, grid_shape=task.grid_shape, n_actions=n_actions
    )
    load_weights(network, model["state_dict"], f"model file {str(path)!r}")
    network.eval()
    return QPolicy(network, task, features, learner.mask_invalid, epsilon=epsilon, rng=rng, novelty=novelty)
