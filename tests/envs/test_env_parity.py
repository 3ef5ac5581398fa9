"""Parity: the batched core and each shell, fed the same actions and seeds, agree step by step
(positions, readings, rewards, flags) over many random episodes. The shells hold no task logic,
so any disagreement is a shell bug."""

import numpy as np
import pytest

from plumetrace.envs.build import EnvSettings, build_core
from plumetrace.envs.gym_env import PlumeTraceEnv
from plumetrace.envs.parallel_env import PlumeTraceParallelEnv
from plumetrace.envs.vector_env import PlumeTraceVectorEnv

CONFIGS = [
    dict(n_agents=2, sensor="paper", reward_rule="default", max_steps=12),
    dict(n_agents=1, sensor="ideal", reward_rule="paper_literal", max_steps=20),
    dict(n_agents=4, sensor="realistic", reward_rule="default", max_steps=8, observe_found_count=True),
    dict(n_agents=3, sensor="paper", reward_rule="paper_literal", max_steps=15, split="test"),
]
N_EPISODES = 25


def reference_core(dataset, kwargs):
    return build_core(EnvSettings(dataset=dataset, **kwargs))


def check_same(core, state, obs, reward, terminated, truncated, env_state, ref):
    ref_obs = core.observation(state)
    np.testing.assert_array_equal(obs, ref_obs[0] if obs.ndim == 1 else ref_obs)
    np.testing.assert_array_equal(env_state.positions, state.positions)
    np.testing.assert_array_equal(env_state.readings, state.readings)
    np.testing.assert_array_equal(env_state.found, state.found)
    np.testing.assert_array_equal(np.asarray(reward), ref[0])
    np.testing.assert_array_equal(np.asarray(terminated), ref[1])
    np.testing.assert_array_equal(np.asarray(truncated), ref[2])


@pytest.mark.parametrize("kwargs", CONFIGS)
def test_gymnasium_shell_matches_core(tiny_dataset, kwargs):
    env = PlumeTraceEnv(dataset=tiny_dataset, **kwargs)
    core = reference_core(tiny_dataset, kwargs)
    rng = np.random.default_rng(11)
    actions_rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=11)
    state = core.reset(1, rng)
    np.testing.assert_array_equal(obs, core.observation(state)[0])
    ends = 0
    while ends < N_EPISODES:
        action = actions_rng.integers(6, size=core.n_agents)
        obs, reward, terminated, truncated, info = env.step(action)
        ref = core.step(state, action[None], rng)
        check_same(core, state, obs, [reward], [terminated], [truncated], env.state, ref)
        assert info["found"] == state.found[0].sum() and info["steps"] == state.steps[0]
        if terminated or truncated:
            ends += 1
            obs, _ = env.reset()
            state = core.reset(1, rng)
            np.testing.assert_array_equal(obs, core.observation(state)[0])


@pytest.mark.parametrize("kwargs", CONFIGS)
def test_parallel_shell_matches_core(tiny_dataset, kwargs):
    env = PlumeTraceParallelEnv(dataset=tiny_dataset, **kwargs)
    core = reference_core(tiny_dataset, kwargs)
    rng = np.random.default_rng(5)
    actions_rng = np.random.default_rng(1)
    env.reset(seed=5)
    state = core.reset(1, rng)
    ends = 0
    while ends < N_EPISODES:
        action = actions_rng.integers(6, size=core.n_agents)
        obs, rewards, terms, truncs, _ = env.step({f"drone_{i}": int(a) for i, a in enumerate(action)})
        ref = core.step(state, action[None], rng)
        for agent in obs:
            check_same(core, state, obs[agent], [rewards[agent]], [terms[agent]], [truncs[agent]],
                       env.core_state, ref)
        np.testing.assert_array_equal(env.state()[: 3 * core.n_agents], state.positions[0].ravel())
        if terms["drone_0"] or truncs["drone_0"]:
            ends += 1
            env.reset()
            state = core.reset(1, rng)


@pytest.mark.parametrize("kwargs", CONFIGS)
def test_vector_shell_matches_core(tiny_dataset, kwargs):
    n_envs = 16
    envs = PlumeTraceVectorEnv(num_envs=n_envs, dataset=tiny_dataset, **kwargs)
    core = reference_core(tiny_dataset, kwargs)
    rng = np.random.default_rng(9)
    actions_rng = np.random.default_rng(2)
    obs, _ = envs.reset(seed=9)
    state = core.reset(n_envs, rng)
    np.testing.assert_array_equal(obs, core.observation(state))
    pending = np.zeros(n_envs, dtype=bool)
    ends = 0
    while ends < N_EPISODES * 4:
        actions = actions_rng.integers(6, size=(n_envs, core.n_agents))
        obs, reward, terminated, truncated, _ = envs.step(actions)
        ref_reward, ref_term, ref_trunc = core.step(state, actions, rng)
        core.reset_where(state, pending, rng)  # next-step autoreset of the rows that ended
        ref_reward[pending], ref_term[pending], ref_trunc[pending] = 0.0, False, False
        check_same(core, state, obs, reward, terminated, truncated, envs.state,
                   (ref_reward, ref_term, ref_trunc))
        pending = ref_term | ref_trunc
        ends += int(pending.sum())
