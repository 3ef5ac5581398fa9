"""Gymnasium wrappers for users of off-the-shelf learners (SB3, CleanRL, RLlib).

Raw readings run from about 1e-300 to 1e3 g/m^3, which an ``MlpPolicy`` cannot use.
``FeatureObservation`` hands the policy the learner's own features instead, computed by
``plumetrace.envs.features.FeatureSpec`` (the one place where they are defined): per drone
``zero``, ``coarse``, ``fine`` (the reading on three scales) and its cell scaled to [0, 1], and
the found count / M when the env observes it; float32. The wrapper's ``feature_spec`` says which.

    env = FeatureObservation(gym.make("plumetrace/PlumeTrace-v0", action_mode="joint"))
    envs = FeatureObservationVector(gym.make_vec("plumetrace/PlumeTrace-v0", num_envs=64,
                                                 vectorization_mode="vector_entry_point"))

``delta=True`` adds the learner's delta features (the change of coarse and fine since the last
step, 0 at an episode's first step). Joint-Discrete actions are the env's own option
(``gym.make(..., action_mode="joint")``), and ``action_masks()`` is a method of the env.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorWrapper

from plumetrace.envs.features import FeatureSpec
from plumetrace.errors import check

__all__ = ["FeatureObservation", "FeatureObservationVector", "feature_space", "features", "wrapper_spec"]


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


class FeatureObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """A plumetrace Gymnasium env whose observations are the learner's features (see module)."""

    def __init__(self, env: gym.Env, delta: bool = False):
        gym.utils.RecordConstructorArgs.__init__(self, delta=delta)
        gym.ObservationWrapper.__init__(self, env)
        self.core = _task(env)
        self.delta = bool(delta)
        self.feature_spec = wrapper_spec(self.core, self.delta)
        self.observation_space = _box(self.feature_spec, self.core.n_agents)
        self._task = (self.core.n_agents, tuple(self.core.grid_shape), self.core.n_sources)
        self._previous = None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._previous = None
        return self.observation(obs), info

    def observation(self, observation):
        raw = np.asarray(observation, dtype=np.float64)[None]
        if not self.delta:
            return self.feature_spec.scale_raw(raw, *self._task)[0]
        first = np.array([self._previous is None])
        out = self.feature_spec.scale_raw(raw, *self._task, previous=self._previous, first=first)[0]
        self._previous = raw
        return out


class FeatureObservationVector(VectorWrapper):
    """The vector version: (num_envs, feature_spec.size) float32 features of a plumetrace vector env.
    With ``delta``, a row's first step (info ``steps`` == 0, after a reset or an autoreset) has
    zero deltas."""

    def __init__(self, env, delta: bool = False):
        super().__init__(env)
        self.core = _task(env)
        self.delta = bool(delta)
        self.feature_spec = wrapper_spec(self.core, self.delta)
        self.single_observation_space = _box(self.feature_spec, self.core.n_agents)
        self._task = (self.core.n_agents, tuple(self.core.grid_shape), self.core.n_sources)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, env.num_envs)
        self._previous = None

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._features(obs, info), info

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(actions)
        return self._features(obs, info), reward, terminated, truncated, info

    def _features(self, obs, info):
        raw = np.asarray(obs, dtype=np.float64)
        if not self.delta:
            return self.feature_spec.scale_raw(raw, *self._task)
        first = np.asarray(info["steps"]) == 0
        out = self.feature_spec.scale_raw(raw, *self._task, previous=self._previous, first=first)
        self._previous = raw
        return out
