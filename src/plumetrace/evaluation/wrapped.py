"""Scoring through a user's wrapper stack: ``evaluate_policy(..., env_fn=...)`` plays every episode
of the suite through ``env_fn(SuiteReplayEnv)`` (or a vector stack around ``SuiteReplayVectorEnv``,
or an SB3 VecEnv of replay envs) and reads the replay env's record of them, so the score equals the
runner's for the same policy, episode for episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from plumetrace.envs.core import N_ACTIONS
from plumetrace.errors import check
from plumetrace.evaluation.external import takes_masks


def replay_score(policy, suite, dataset, env_fn, action_mode, batched, deterministic, name, num_envs=1):
    """Play every episode of the suite through ``env_fn(SuiteReplayEnv)`` and return the replay
    env's record of them."""
    import time

    from plumetrace.evaluation.replay import SuiteReplayEnv, SuiteReplayVectorEnv

    check(callable(env_fn), f"env_fn {env_fn!r} must be a callable env -> wrapped env")
    check(
        isinstance(num_envs, (int, np.integer)) and not isinstance(num_envs, bool) and num_envs >= 1,
        f"num_envs {num_envs!r} must be an integer >= 1",
    )
    model = hasattr(policy, "predict") and callable(policy.predict)
    check(
        model or callable(policy), f"policy {policy!r} ({type(policy).__name__}) is neither callable nor has .predict"
    )
    check(num_envs == 1 or batched or model, "num_envs > 1 needs batched=True for a callable")
    n_agents = suite.n_agents
    if action_mode is None:
        joint = getattr(getattr(policy, "action_space", None), "n", None) == N_ACTIONS**n_agents
        action_mode = "joint" if joint and n_agents > 1 else "multi"
    if num_envs > 1:
        replay = SuiteReplayVectorEnv(suite, num_envs, dataset, action_mode=action_mode)
    else:
        replay = SuiteReplayEnv(suite, dataset, action_mode=action_mode)
    env = env_fn(replay)
    actor = _Actor(policy, replay, env, model, batched, deterministic)
    start = time.perf_counter()
    if hasattr(env, "step_async") and hasattr(env, "num_envs"):  # an SB3 VecEnv
        _play_vec(env, replay, actor)
    elif num_envs > 1:
        check(
            isinstance(env, gym.vector.VectorEnv) and env.unwrapped is replay,
            f"env_fn returned {type(env).__name__}; with num_envs it must return the replay vector env it was "
            "given, wrapped (a gymnasium VectorEnv), or an SB3 VecEnv of its envs",
        )
        _play_vector(env, replay, actor)
    else:
        check(
            isinstance(env, gym.Env) and env.unwrapped is replay,
            f"env_fn returned {type(env).__name__}; it must return the replay env it was given, wrapped "
            "(a gymnasium.Env) or inside an SB3 VecEnv of one env",
        )
        _play_env(env, replay, actor)
    results = replay.episode_results(name)
    results.wall_s = time.perf_counter() - start
    return results


class _Actor:
    """The policy's action for one observation (a Gymnasium env) or a batch of one (a VecEnv)."""

    def __init__(self, policy, replay, env, model: bool, batched: bool, deterministic: bool):
        self.policy, self.replay, self.env, self.model = policy, replay, env, model
        self.batched, self.deterministic = batched, deterministic
        self.masks = model and takes_masks(policy)

    def action_masks(self, vec: bool) -> np.ndarray:

        env = self.env
        try:
            mask = env.env_method("action_masks")[0] if vec else env.get_wrapper_attr("action_masks")()
        except AttributeError:
            mask = self.replay.action_masks()
        mask = np.asarray(mask)
        if isinstance(self.replay, gym.vector.VectorEnv):
            return mask.reshape(self.replay.num_envs, -1)
        mask = mask.reshape(-1)
        return mask[None] if vec else mask

    def __call__(self, obs, state, episode_start, vec: bool):
        if self.model:
            extra = {}
            if self.masks:  # through the wrappers: FeatureObservation's wind frame turns the moves
                extra["action_masks"] = self.action_masks(vec)
            return self.policy.predict(
                obs, state=state, episode_start=episode_start, deterministic=self.deterministic, **extra
            )
        if self.batched:
            out = self.policy(obs if vec else np.asarray(obs)[None])
            return (out if vec else np.asarray(out)[0]), state
        if vec:  # an SB3 VecEnv of one env
            return np.asarray([self.policy(obs[0])]), state
        return self.policy(obs), state


def _play_env(env, replay, actor) -> None:
    for i in range(replay.n_episodes):
        obs, _ = env.reset()
        check(
            replay.episode is not None and replay.episode.index == i and replay.record.next == i + 1,
            f"the wrapped env reset the replay env {replay.record.next - i} times for episode {i}; "
            "each env.reset() must start exactly one episode",
        )
        state, start, done = None, np.ones(1, dtype=bool), False
        while not done:
            action, state = actor(obs, state, start, vec=False)
            obs, _, terminated, truncated, _ = env.step(action)
            start = np.zeros(1, dtype=bool)
            done = terminated or truncated
        _check_ended(replay, i)


def _play_vec(venv, replay, actor) -> None:
    """An SB3 VecEnv of the replay env (or of a SuiteReplayVectorEnv's envs, in order); SB3
    resets an env in the step that ends its episode."""
    rows = replay.envs if isinstance(replay, gym.vector.VectorEnv) else [replay]
    check(
        venv.num_envs == len(rows),
        f"the VecEnv env_fn returned has {venv.num_envs} envs; it must hold the {len(rows)} replay env(s) it was given",
    )
    normaliser = venv
    while normaliser is not None:
        check(
            not (hasattr(normaliser, "obs_rms") and getattr(normaliser, "training", False)),
            f"{type(normaliser).__name__} is in training mode, so its statistics would change while scoring; "
            "set its .training = False (and .norm_reward = False)",
        )
        normaliser = getattr(normaliser, "venv", None)
    obs = venv.reset()
    state, start = None, np.ones(len(rows), dtype=bool)
    while not replay.complete:
        index = [row.episode.index for row in rows]
        action, state = actor(obs, state, start, vec=True)
        obs, _, dones, _ = venv.step(action)
        start = np.asarray(dones, dtype=bool)
        for r in np.flatnonzero(start):  # the VecEnv has already reset it: the episode must be on record
            _check_ended(replay, index[r], bool(rows[0].record.recorded[index[r]]))


def _play_vector(envs, replay, actor) -> None:
    """A Gymnasium VectorEnv around SuiteReplayVectorEnv (next-step autoreset: the step after an
    episode's end starts the row's next one, and the policy's action there is ignored)."""
    obs, _ = envs.reset()
    state, start = None, np.ones(replay.num_envs, dtype=bool)
    while not replay.complete:
        index = np.array([env.episode.index for env in replay.envs])
        action, state = actor(obs, state, start, vec=True)
        obs, _, terminated, truncated, _ = envs.step(action)
        start = np.asarray(terminated) | np.asarray(truncated)
        for r in np.flatnonzero(start):
            _check_ended(replay, int(index[r]), bool(replay.envs[r].episode.done))


def _check_ended(replay, index: int, ended: bool | None = None) -> None:
    """A wrapper must not end a suite episode before the replay env does (a shorter TimeLimit)."""
    if ended is None:
        ended = replay.episode.done
    check(
        ended,
        f"the wrapped env ended suite episode {index} before the replay env did (a TimeLimit shorter than the "
        f"suite's cap {replay.suite.max_steps}?); each episode must run to its own end",
    )
