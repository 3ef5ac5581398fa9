"""Parity: the batched core and each shell, fed the same actions and seeds, agree step by step
(positions, readings, rewards, flags) over many random episodes. The shells hold no task logic,
so any disagreement is a shell bug. The configurations with faults also check that the fault
draws (failure steps, dropouts) are the same in the core and in every shell."""

import numpy as np
import pytest

from plumetrace.envs.build import EnvSettings, build_core
from plumetrace.envs.faults import FaultConfig
from plumetrace.envs.gym_env import PlumeTraceEnv
from plumetrace.envs.parallel_env import PlumeTraceParallelEnv
from plumetrace.envs.vector_env import PlumeTraceVectorEnv

CONFIGS = [
    dict(n_agents=2, sensor="paper", reward_rule="default", max_steps=12),
    dict(n_agents=1, sensor="ideal", reward_rule="paper_literal", max_steps=20),
    dict(n_agents=4, sensor="realistic", reward_rule="default", max_steps=8, observe_found_count=True),
    dict(n_agents=3, sensor="paper", reward_rule="paper_literal", max_steps=15, split="test"),
    dict(
        n_agents=3,
        sensor="paper",
        max_steps=14,
        observe_found_count=True,
        faults=FaultConfig(failures=2, failure_step_high=10, dropout_probability=0.3, battery_moves=6),
    ),
    dict(n_agents=2, sensor="realistic", max_steps=12, faults="harsh"),
    dict(
        n_agents=3,
        sensor="ideal",
        max_steps=10,
        faults=FaultConfig(failures=1, failure_step_high=8, collision_rule="penalise", collision_penalty=0.5),
    ),
    dict(n_agents=2, sensor="paper", max_steps=40, plume="puff"),
    dict(n_agents=3, sensor="realistic", max_steps=25, observe_found_count=True, plume="puff"),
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
    for name in ("alive", "fail_steps", "moves", "collisions", "heard", "age"):
        np.testing.assert_array_equal(getattr(env_state, name), getattr(state, name))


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
        action = actions_rng.integers(6, size=core.n_agents)  # a failed drone's is ignored by both
        obs, rewards, terms, truncs, _ = env.step({a: int(action[int(a.split("_")[1])]) for a in env.agents})
        ref = core.step(state, action[None], rng)
        joint = core.observation(state)
        for agent in obs:
            # a drone's own entry is current in its own view (the same as the joint one without faults)
            own = core.own_view(state, joint, int(agent.split("_")[1]))[0]
            np.testing.assert_array_equal(obs[agent], own)
            failed = state.alive is not None and not state.alive[0, int(agent.split("_")[1])]
            ended = [ref[1][0] or failed], [ref[2][0] and not failed]
            check_same(
                core,
                state,
                joint[0],
                [rewards[agent]],
                [terms[agent]],
                [truncs[agent]],
                env.core_state,
                (ref[0], *ended),
            )
        np.testing.assert_array_equal(env.state()[: 3 * core.n_agents], state.positions[0].ravel())
        if not env.agents:  # every drone terminated, truncated or failed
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
        check_same(core, state, obs, reward, terminated, truncated, envs.state, (ref_reward, ref_term, ref_trunc))
        pending = ref_term | ref_trunc
        ends += int(pending.sum())
