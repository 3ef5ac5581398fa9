"""Gymnasium and PettingZoo wrappers for users of off-the-shelf learners (SB3, CleanRL, RLlib).

Raw readings run from about 1e-300 to 1e3 g/m^3, which an ``MlpPolicy`` cannot use.
``FeatureObservation`` hands the policy the learner's own features instead, computed by
``plumetrace.envs.features.FeatureSpec`` (the one place where they are defined): per drone
``zero``, ``coarse``, ``fine`` (the reading on three scales) and its cell scaled to [0, 1], and
the found count / M when the env observes it; float32. The wrapper's ``feature_spec`` says which,
and ``feature_names`` names every column.

    env = FeatureObservation(gym.make("plumetrace/PlumeTrace-v0", action_mode="joint"))
    envs = FeatureObservationVector(gym.make_vec("plumetrace/PlumeTrace-v0", num_envs=64,
                                                 vectorization_mode="vector_entry_point"))

Options, each off by default (the inputs of the project's own learner, built the same way as
``learning.policy.QPolicy.inputs`` builds them, by ``LearnerFeatures``):

- ``delta``: the change of coarse and fine since the last step, 0 at an episode's first step;
- ``visits`` (with ``visit_reach``, ``visit_global``): per drone and move, whether the move leads
  to a cell the swarm has stood on this episode (FeatureSpec.visits);
- ``wind_frame``: cells seen, and moves taken, in the wind's frame (``envs.frame.WindFrame``):
  the wrapper turns the policy's actions back into the world's before the env gets them, and
  ``action_masks()`` and ``info["action_mask"]`` are in the frame too;
- ``previous_action``: per drone a one-hot of the move the policy gave at the step before (in
  the policy's frame), all zero at an episode's first step (``a{i}.prev_action{m}``, last).

Joint-Discrete actions are the env's own option (``gym.make(..., action_mode="joint")``).
``FeatureParallel`` gives each PettingZoo drone the features of its observation plus a one-hot
of its own index (``agent{i}``, last), so one shared policy can tell the drones apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorWrapper
from pettingzoo.utils.wrappers import BaseParallelWrapper

from plumetrace.envs.core import N_ACTIONS, OBS_PER_AGENT
from plumetrace.envs.features import FeatureSpec, mark_visited, neighbour_visits
from plumetrace.envs.frame import WindFrame
from plumetrace.errors import check

__all__ = [
    "FeatureMemory",
    "FeatureObservation",
    "FeatureObservationVector",
    "FeatureParallel",
    "LearnerFeatures",
    "feature_space",
    "features",
    "wrapper_spec",
]


def _task(env):
    core = getattr(env.unwrapped, "core", None)
    check(core is not None, f"{type(env.unwrapped).__name__} is not a plumetrace env (it has no core)")
    return core


def wrapper_spec(core, delta: bool = False) -> FeatureSpec:
    """The FeatureSpec of the wrappers on a core: the found count when the env observes it, and
    the delta features when asked."""
    return FeatureSpec(found_count=bool(core.config.observe_found_count), delta=bool(delta))


def feature_space(core, delta: bool = False) -> spaces.Box:
    """The Box of the features of a core's observations."""
    return _box(wrapper_spec(core, delta), core.n_agents)


def _box(spec: FeatureSpec, n_agents: int) -> spaces.Box:
    low, high = spec.bounds(n_agents)
    return spaces.Box(low=low, high=high, dtype=np.float32)


def features(core, obs: np.ndarray, previous: np.ndarray | None = None, first=None) -> np.ndarray:
    """Raw joint observations (E, obs_size) of ``core`` -> features (E, size) float32, through
    FeatureSpec.scale_raw (the found count, when observed, is the raw observation's last entry;
    ``previous`` given means the delta features)."""
    spec = wrapper_spec(core, delta=previous is not None)
    return spec.scale_raw(
        np.asarray(obs, dtype=np.float64), core.n_agents, tuple(core.grid_shape), core.n_sources, previous, first
    )


@dataclass(frozen=True)
class FeatureMemory:
    """What LearnerFeatures carries from one step to the next, per env row."""

    previous: np.ndarray | None = None
    """(E, obs_size) the raw observations of the step before (delta features)."""
    visited: np.ndarray | None = None
    """(E, n_cells) bool cells the swarm has stood on this episode (visit features)."""

    def rows(self, keep) -> FeatureMemory:
        """The memory of the rows ``keep`` only, in order."""
        return FeatureMemory(*(None if a is None else a[keep] for a in (self.previous, self.visited)))


class LearnerFeatures:
    """The learner's inputs of raw joint observations, batched over env rows, step by step.

    The same construction as ``QPolicy.inputs`` (learning/policy.py): the visited cells and the
    previous observation kept per row and started afresh where ``first``; visit features of the
    world cells with the moves in the frame's order; cells turned into the wind frame; then
    ``FeatureSpec.scale``. ``previous_action`` appends each drone's one-hot previous move."""

    def __init__(
        self,
        n_agents: int,
        grid_shape,
        n_sources: int,
        wind_direction: float = 0.0,
        *,
        found_count: bool = False,
        delta: bool = False,
        visits: bool = False,
        visit_reach: int = 1,
        visit_global: bool = False,
        wind_frame: bool = False,
        previous_action: bool = False,
    ):
        self.spec = FeatureSpec(
            found_count=bool(found_count),
            delta=bool(delta),
            visits=bool(visits),
            visit_reach=visit_reach,
            visit_global=bool(visit_global),
            wind_frame=bool(wind_frame),
        )
        self.n_agents, self.n_sources = int(n_agents), int(n_sources)
        self.grid_shape = tuple(int(g) for g in grid_shape)
        self.frame = WindFrame(wind_direction, self.grid_shape, enabled=self.spec.wind_frame)
        self.previous_action = bool(previous_action)

    @classmethod
    def from_core(cls, core, **options) -> LearnerFeatures:
        """The features of a core's observations (its found count when it observes it)."""
        return cls(
            core.n_agents,
            core.grid_shape,
            core.n_sources,
            core.dataset.config.wind_direction,
            found_count=bool(core.config.observe_found_count),
            **options,
        )

    @property
    def names(self) -> list[str]:
        """Every column's name, in order (FeatureSpec.names, then the previous actions)."""
        names = self.spec.names(self.n_agents)
        if self.previous_action:
            names += [f"a{i}.prev_action{m}" for i in range(self.n_agents) for m in range(N_ACTIONS)]
        return names

    def space(self) -> spaces.Box:
        """The Box of one row's features (float32)."""
        low, high = self.spec.bounds(self.n_agents)
        if self.previous_action:
            extra = self.n_agents * N_ACTIONS
            low, high = (
                np.concatenate([low, np.zeros(extra, np.float32)]),
                np.concatenate([high, np.ones(extra, np.float32)]),
            )
        return spaces.Box(low=low, high=high, dtype=np.float32)

    def __call__(
        self, raw: np.ndarray, first: np.ndarray, memory: FeatureMemory | None = None, actions: np.ndarray | None = None
    ) -> tuple[np.ndarray, FeatureMemory]:
        """Raw joint observations (E, obs_size) -> features (E, size) float32 and the memory for
        the next step. ``first`` (E,) bool marks the rows that start an episode (and all rows do
        without a memory); ``actions`` (E, N) are the frame moves that led to ``raw`` (None: no
        previous move, as at a first step; -1: none for that drone)."""
        raw = np.asarray(raw, dtype=np.float64)
        n, spec, memory = self.n_agents, self.spec, memory or FeatureMemory()
        first = np.asarray(first, dtype=bool).reshape(len(raw))
        found = raw[:, -1] if spec.found_count else None
        previous = None
        if spec.delta:
            previous = raw if memory.previous is None else memory.previous
            first = first | (memory.previous is None)
        visits = visited = None
        if spec.visits:
            cells = np.rint(raw[:, : n * OBS_PER_AGENT].reshape(len(raw), n, OBS_PER_AGENT)[:, :, 1:]).astype(np.int64)
            if memory.visited is None:
                visited = np.zeros((len(raw), int(np.prod(self.grid_shape))), dtype=bool)
            else:
                visited = memory.visited.copy()
                visited[first] = False
            mark_visited(visited, cells, self.grid_shape, copy=False)
            visits = neighbour_visits(
                visited, cells, self.grid_shape, self.frame.world_action, spec.visit_reach, spec.visit_global
            )
        framed = self.frame.observation(raw, n)
        out = spec.scale(framed, n, self.frame.grid_shape, self.n_sources, found, previous, first, visits)
        if self.previous_action:
            onehot = np.zeros((len(raw), n, N_ACTIONS), np.float32)
            if actions is not None:
                moves = np.asarray(actions, dtype=np.int64).reshape(len(raw), n)
                rows, agents = np.nonzero(~first[:, None] & (moves >= 0))  # -1: that drone gave no move
                onehot[rows, agents, moves[rows, agents]] = 1.0
            out = np.concatenate([out, onehot.reshape(len(raw), -1)], axis=1)
        return out, FeatureMemory(raw if spec.delta else None, visited)

    def frame_masks(self, masks: np.ndarray) -> np.ndarray:
        """World per-drone move masks (..., 6) -> the same masks over the frame's moves."""
        return masks if self.frame.identity else masks[..., self.frame.world_action]


_OPTIONS = ("delta", "visits", "visit_reach", "visit_global", "wind_frame", "previous_action")


class FeatureObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """A plumetrace Gymnasium env whose observations are the learner's features (see module)."""

    def __init__(
        self,
        env: gym.Env,
        delta: bool = False,
        visits: bool = False,
        visit_reach: int = 1,
        visit_global: bool = False,
        wind_frame: bool = False,
        previous_action: bool = False,
    ):
        options = dict(zip(_OPTIONS, (delta, visits, visit_reach, visit_global, wind_frame, previous_action)))
        gym.utils.RecordConstructorArgs.__init__(self, **options)
        gym.ObservationWrapper.__init__(self, env)
        self.core = _task(env)
        self.delta = bool(delta)
        self.learner_features = LearnerFeatures.from_core(self.core, **options)
        self.feature_spec = self.learner_features.spec
        self.feature_names = self.learner_features.names
        self.observation_space = self.learner_features.space()
        self._memory = None
        self._moves = None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._memory, self._moves = None, None
        return self.observation(obs), self._info(info)

    def step(self, action):
        frame = self.learner_features.frame
        if frame.identity and not self.learner_features.previous_action:
            self._moves = None
            obs, reward, terminated, truncated, info = self.env.step(action)
        else:
            from plumetrace.envs.gym_env import action_moves, moves_to_joint

            moves = np.array(action_moves(action, self.core.n_agents, self.env.unwrapped.action_mode))
            world = frame.to_world(moves)
            if not frame.identity:  # the env's own form of the world moves
                action = moves_to_joint(world) if isinstance(self.action_space, spaces.Discrete) else world
            self._moves = moves[None]
            obs, reward, terminated, truncated, info = self.env.step(action)
        return self.observation(obs), reward, terminated, truncated, self._info(info)

    def observation(self, observation):
        raw = np.asarray(observation, dtype=np.float64)[None]
        out, self._memory = self.learner_features(raw, np.array([self._memory is None]), self._memory, self._moves)
        return out[0]

    def _info(self, info):
        if "action_mask" in info and not self.learner_features.frame.identity:
            info = dict(info, action_mask=self.learner_features.frame_masks(info["action_mask"]))
        return info

    def action_masks(self) -> np.ndarray:
        """The env's action masks over the policy's actions (in the wind frame with that option)."""
        from plumetrace.envs.gym_env import joint_mask

        if self.learner_features.frame.identity:
            return self.env.get_wrapper_attr("action_masks")()
        base = self.env.unwrapped
        base.action_masks()  # refused before reset()
        per_drone = self.learner_features.frame_masks(base.episode.action_mask())
        return joint_mask(per_drone) if base.action_mode == "joint" else per_drone


class FeatureObservationVector(VectorWrapper):
    """The vector version: (num_envs, size) float32 features of a plumetrace vector env, with the
    same options. A row's first step (info ``steps`` == 0, after a reset or an autoreset) has zero
    deltas and no previous action."""

    def __init__(
        self,
        env,
        delta: bool = False,
        visits: bool = False,
        visit_reach: int = 1,
        visit_global: bool = False,
        wind_frame: bool = False,
        previous_action: bool = False,
    ):
        super().__init__(env)
        self.core = _task(env)
        self.delta = bool(delta)
        options = dict(zip(_OPTIONS, (delta, visits, visit_reach, visit_global, wind_frame, previous_action)))
        self.learner_features = LearnerFeatures.from_core(self.core, **options)
        self.feature_spec = self.learner_features.spec
        self.feature_names = self.learner_features.names
        self.single_observation_space = self.learner_features.space()
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, env.num_envs)
        self._memory = None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._features(obs, info, None), self._info(info)

    def step(self, actions):
        moves, world = None, actions
        frame, base = self.learner_features.frame, self.env.unwrapped
        if not frame.identity or self.learner_features.previous_action:
            moves = self._frame_moves(np.asarray(actions), base)
            if moves is not None and not frame.identity:
                world = frame.to_world(moves)
                if base.action_mode == "joint":
                    world = world @ (N_ACTIONS ** np.arange(base.n_agents, dtype=np.int64))
        obs, reward, terminated, truncated, info = self.env.step(world)
        return self._features(obs, info, moves), reward, terminated, truncated, self._info(info)

    @staticmethod
    def _frame_moves(actions: np.ndarray, base) -> np.ndarray | None:
        """(num_envs, N) moves of the policy's actions; None where they are malformed (the env
        itself then refuses them, in its own words)."""
        E, n = base.num_envs, base.n_agents
        if actions.dtype.kind not in "iu":
            return None
        if base.action_mode == "joint":
            if actions.size != E or not np.all((actions >= 0) & (actions < N_ACTIONS**n)):
                return None
            joint = actions.astype(np.int64).reshape(E, 1)
            return (joint // (N_ACTIONS ** np.arange(n, dtype=np.int64))) % N_ACTIONS
        if actions.size != E * n or not np.all((actions >= 0) & (actions < N_ACTIONS)):
            return None
        return actions.astype(np.int64).reshape(E, n)

    def _features(self, obs, info, moves):
        first = np.asarray(info["steps"]) == 0
        out, self._memory = self.learner_features(obs, first, self._memory, moves)
        return out

    def _info(self, info):
        if "action_mask" in info and not self.learner_features.frame.identity:
            info = dict(info, action_mask=self.learner_features.frame_masks(info["action_mask"]))
        return info

    def action_masks(self) -> np.ndarray:
        """The vector env's action masks over the policy's actions (in the wind frame with that option)."""
        from plumetrace.envs.gym_env import joint_mask

        base = self.env.unwrapped
        if self.learner_features.frame.identity:
            return base.action_masks()
        base.action_masks()  # refused before reset()
        per_drone = self.learner_features.frame_masks(base.core.action_mask(base.state))
        return np.stack([joint_mask(m) for m in per_drone]) if base.action_mode == "joint" else per_drone


class FeatureParallel(BaseParallelWrapper):
    """A plumetrace PettingZoo ParallelEnv whose drones observe the learner's features of their
    observation (FeatureObservation's options) followed by a one-hot of their own index, for a
    policy shared by every drone. Moves stay ``Discrete(6)`` per drone (in the wind frame with
    that option); ``previous_action`` is every drone's last move, 0 for a drone that gave none."""

    def __init__(
        self,
        env,
        delta: bool = False,
        visits: bool = False,
        visit_reach: int = 1,
        visit_global: bool = False,
        wind_frame: bool = False,
        previous_action: bool = False,
    ):
        super().__init__(env)
        self.core = _task(env)
        options = dict(zip(_OPTIONS, (delta, visits, visit_reach, visit_global, wind_frame, previous_action)))
        self.learner_features = LearnerFeatures.from_core(self.core, **options)
        self.feature_spec = self.learner_features.spec
        n = self.core.n_agents
        self.feature_names = self.learner_features.names + [f"agent{i}" for i in range(n)]
        box = self.learner_features.space()
        low, high = (
            np.concatenate([box.low, np.zeros(n, np.float32)]),
            np.concatenate([box.high, np.ones(n, np.float32)]),
        )
        self._index = {a: np.eye(n, dtype=np.float32)[i] for i, a in enumerate(env.possible_agents)}
        self._spaces = {a: spaces.Box(low=low, high=high, dtype=np.float32) for a in env.possible_agents}
        self._memory: dict = {}

    def observation_space(self, agent):
        if agent not in self._spaces:
            return self.env.observation_space(agent)  # the env's own refusal
        return self._spaces[agent]

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self._memory = {}
        return self._features(obs, None), self._infos(infos)

    def step(self, actions):
        moves, world = None, actions
        frame = self.learner_features.frame
        if isinstance(actions, dict) and (not frame.identity or self.learner_features.previous_action):
            from plumetrace.envs.gym_env import _is_integer

            given = {
                a: (m.reshape(-1)[0] if isinstance(m, np.ndarray) and m.size == 1 else m) for a, m in actions.items()
            }
            legal = {a: int(m) for a, m in given.items() if _is_integer(m) and 0 <= m < N_ACTIONS}
            moves = np.array([[legal.get(a, -1) for a in self.env.possible_agents]], dtype=np.int64)
            if not frame.identity:  # a malformed move goes on as given: the env refuses it in its own words
                world = {a: (int(frame.world_action[legal[a]]) if a in legal else m) for a, m in actions.items()}
        obs, rewards, terminations, truncations, infos = self.env.step(world)
        return self._features(obs, moves), rewards, terminations, truncations, self._infos(infos)

    def _features(self, obs: dict, moves) -> dict:
        out = {}
        for agent, o in obs.items():
            memory = self._memory.get(agent)
            f, self._memory[agent] = self.learner_features(o[None], np.array([memory is None]), memory, moves)
            out[agent] = np.concatenate([f[0], self._index[agent]])
        return out

    def _infos(self, infos: dict) -> dict:
        if self.learner_features.frame.identity:
            return infos
        frame_masks = self.learner_features.frame_masks
        return {
            a: (dict(i, action_mask=frame_masks(i["action_mask"])) if "action_mask" in i else i)
            for a, i in infos.items()
        }
