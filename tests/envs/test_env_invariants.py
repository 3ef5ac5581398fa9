"""Invariants of the core under random configs and random actions (hypothesis), checked against
an independent, per-agent reference of the task rules."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plumetrace.envs.core import FIND_REWARD, MOVES, STEP_PENALTY, EnvConfig, PlumeCore
from plumetrace.envs.sensors import SensorConfig
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate


@st.composite
def tasks(draw):
    shape = tuple(draw(st.integers(1, 5)) for _ in range(3))
    n_cells = int(np.prod(shape))
    n_sources = draw(st.integers(1, min(3, n_cells)))
    grid = GridConfig(nx=shape[0], ny=shape[1], nz=shape[2])
    dataset = generate(
        GeneratorConfig(grid=grid, n_sources=n_sources, n_maps=3, n_train=3, seed=draw(st.integers(0, 1000)))
    )
    config = EnvConfig(
        n_agents=draw(st.integers(1, 4)),
        max_steps=draw(st.integers(1, 30)),
        reward_rule=draw(st.sampled_from(["default", "paper_literal"])),
        sensor=SensorConfig.named(draw(st.sampled_from(["paper", "ideal", "realistic"]))),
        observe_found_count=draw(st.booleans()),
    )
    return dataset, config, draw(st.integers(0, 2**32 - 1)), draw(st.integers(1, 6))


def expected_positions(positions, actions, grid_shape):
    """Reference move rule, agent by agent: one cell, off-grid moves stay put."""
    out = positions.copy()
    for e in range(positions.shape[0]):
        for i in range(positions.shape[1]):
            new = positions[e, i] + MOVES[actions[e, i]]
            if np.all(new >= 0) and np.all(new < grid_shape):
                out[e, i] = new
    return out


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tasks())
def test_rules_hold_under_random_actions(task):
    dataset, config, seed, n_envs = task
    core = PlumeCore(dataset, config)
    rng = np.random.default_rng(seed)
    state = core.reset(n_envs, rng)
    assert not state.found.any(), "starting cells do not count"
    grid_shape = np.array(dataset.grid.shape)
    for _ in range(config.max_steps + 2):
        actions = rng.integers(6, size=(n_envs, config.n_agents))
        before_pos, before_found, before_steps = state.positions.copy(), state.found.copy(), state.steps.copy()
        reward, terminated, truncated = core.step(state, actions, rng)

        np.testing.assert_array_equal(state.positions, expected_positions(before_pos, actions, grid_shape))
        assert ((state.positions >= 0) & (state.positions < grid_shape)).all()
        assert (state.found >= before_found).all(), "the found set only grows"
        sources = core.source_cells[state.map_index]  # (E, M, 3)
        on = (state.positions[:, :, None, :] == sources[:, None, :, :]).all(axis=-1)  # (E, N, M)
        np.testing.assert_array_equal(state.found, before_found | on.any(axis=1))
        n_new = (state.found & ~before_found).sum(axis=1)
        parked = on.any(axis=(1, 2)) & (n_new == 0)
        want = np.where(n_new > 0, FIND_REWARD * n_new, STEP_PENALTY)
        if config.reward_rule == "paper_literal":
            want = np.where(parked, 0.0, want)
        np.testing.assert_array_equal(reward, want)
        np.testing.assert_array_equal(state.steps, before_steps + 1)
        np.testing.assert_array_equal(terminated, state.found.all(axis=1))
        np.testing.assert_array_equal(truncated, (state.steps >= config.max_steps) & ~terminated)
        assert (state.readings >= 0).all()
        conc = core.fields[state.map_index[:, None], core.flat(state.positions)]
        assert (state.readings[conc == 0] == 0).all()
        if config.sensor == SensorConfig.named("ideal"):
            np.testing.assert_array_equal(state.readings, conc)
        obs = core.observation(state)
        assert obs.shape == (n_envs, config.obs_size)
        core.reset_where(state, terminated | truncated, rng)
        assert not state.found[terminated | truncated].any()
        assert (state.steps[terminated | truncated] == 0).all()


@settings(max_examples=25, deadline=None)
@given(tasks())
def test_starting_on_a_source_does_not_count(task):
    dataset, config, seed, n_envs = task
    core = PlumeCore(dataset, config)
    rng = np.random.default_rng(seed)
    map_index = rng.integers(len(core.map_ids), size=n_envs)
    starts = np.repeat(core.source_cells[map_index][:, :1], config.n_agents, axis=1)  # all on source 0
    state = core.reset(n_envs, rng, map_index=map_index, starts=starts)
    assert not state.found.any()
    np.testing.assert_array_equal(core.observation(state)[:, 1:4], starts[:, 0])


@settings(max_examples=25, deadline=None)
@given(tasks())
def test_action_mask_is_the_set_of_moves_that_change_the_cell(task):
    dataset, config, seed, n_envs = task
    core = PlumeCore(dataset, config)
    rng = np.random.default_rng(seed)
    state = core.reset(n_envs, rng)
    mask = core.action_mask(state)
    for a in range(6):
        moved = expected_positions(state.positions, np.full((n_envs, config.n_agents), a), np.array(dataset.grid.shape))
        np.testing.assert_array_equal(mask[:, :, a], (moved != state.positions).any(axis=-1))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tasks())
def test_gymnasium_observations_stay_in_their_space(task):
    from plumetrace.envs.gym_env import PlumeTraceEnv

    dataset, config, seed, _ = task
    env = PlumeTraceEnv(
        dataset=dataset,
        n_agents=config.n_agents,
        max_steps=config.max_steps,
        reward_rule=config.reward_rule,
        sensor=config.sensor,
        observe_found_count=config.observe_found_count,
        action_mask_in_info=True,
    )
    obs, info = env.reset(seed=seed % 2**31)
    env.action_space.seed(seed % 2**31)
    assert env.observation_space.contains(obs)
    for t in range(1, config.max_steps + 1):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert info["steps"] == t and info["action_mask"].shape == (config.n_agents, 6)
        if config.observe_found_count:
            assert obs[-1] == info["found"]
        assert terminated == (info["found"] == dataset.n_sources)
        assert truncated == (t == config.max_steps and not terminated)
        if terminated:
            break
