"""The wrappers' learner options (visits, wind frame, previous action) give exactly the inputs
the project's own learner builds (QPolicy.inputs), and turn the policy's moves back into the world's."""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import plumetrace  # noqa: F401
from plumetrace.envs.core import MOVES
from plumetrace.envs.frame import WindFrame
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate
from plumetrace.wrappers import FeatureObservation, FeatureObservationVector

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
OPTIONS = dict(delta=True, visits=True, visit_reach=2, visit_global=True, wind_frame=True)


@pytest.fixture(scope="module")
def windy():
    """Maps whose wind blows along +y (a quarter turn) on a grid that is not square."""
    return generate(GeneratorConfig(grid=GridConfig(nx=6, ny=5, nz=3), n_maps=2, n_train=1, seed=4, wind_direction=90))


def _learner(core, spec):
    """The learner's own input builder (a policy without a network: inputs() never calls it)."""
    from plumetrace.learning.policy import QMemory, QPolicy
    from plumetrace.policies.base import TaskInfo

    task = TaskInfo.from_core(core)
    policy = QPolicy(SimpleNamespace(n_agents=core.n_agents), task, spec)
    return policy, QMemory(None, None, np.zeros((1, core.n_agents), np.int64))


def test_the_wrappers_learner_options_are_the_learners_inputs_and_turn_moves(windy):
    env = FeatureObservation(
        gym.make("plumetrace/PlumeTrace-v0", dataset=windy, observe_found_count=True, max_steps=40), **OPTIONS
    )
    twin = gym.make("plumetrace/PlumeTrace-v0", dataset=windy, observe_found_count=True, max_steps=40)
    core = env.unwrapped.core
    policy, memory = _learner(core, env.feature_spec)
    frame = WindFrame(90, (6, 5, 3))
    assert not frame.identity and env.feature_spec.wind_frame
    obs, _ = env.reset(seed=7)
    raw, _ = twin.reset(seed=7)
    rng, first, done = np.random.default_rng(0), np.ones(1, bool), False
    while not done:
        ref, masks = policy.inputs(raw[None], memory, first)
        np.testing.assert_array_equal(obs, ref[0])  # every column, bit for bit
        np.testing.assert_array_equal(env.action_masks(), masks[0])  # the legal moves, in the frame
        memory = policy.advance(memory, raw[None], first)
        action = rng.integers(6, size=2)
        obs, _, terminated, truncated, _ = env.step(action)
        raw, *_ = twin.step(frame.world_action[action])  # the env got the world's moves
        np.testing.assert_array_equal(env.unwrapped.episode.observation(), raw)
        first, done = np.zeros(1, bool), terminated or truncated
    assert env.unwrapped.episode.steps >= 10
    check_env(env, skip_render_check=True)


def test_previous_action_is_the_policys_last_move_one_hot(windy):
    env = FeatureObservation(
        gym.make("plumetrace/PlumeTrace-v0", dataset=windy, action_mode="joint"), wind_frame=True, previous_action=True
    )
    check_env(env, skip_render_check=True)
    names = env.feature_names
    assert names[-12:] == [f"a{i}.prev_action{m}" for i in range(2) for m in range(6)]
    assert env.observation_space.shape == (len(names),) == (2 * 6 + 12,)
    obs, _ = env.reset(seed=1)
    assert not obs[-12:].any(), "no previous move at an episode's first step"
    for action in (0, 5 + 6 * 2, 35):
        obs, *_ = env.step(action)
        assert obs[-12:].reshape(2, 6).argmax(axis=1).tolist() == [action % 6, action // 6]
        assert obs[-12:].sum() == 2 and env.observation_space.contains(obs)
    obs, _ = env.reset(seed=2)
    assert not obs[-12:].any()


def test_the_vector_wrapper_matches_the_learner_across_autoresets(windy):
    envs = FeatureObservationVector(
        gym.make_vec(
            "plumetrace/PlumeTrace-v0", num_envs=3, dataset=windy, max_steps=4, vectorization_mode="vector_entry_point"
        ),
        previous_action=True,
        **OPTIONS,
    )
    base = envs.unwrapped
    policy, _ = _learner(base.core, envs.feature_spec)
    from plumetrace.learning.policy import QMemory

    memory = QMemory(None, None, np.zeros((3, 2), np.int64))
    frame, rng = WindFrame(90, (6, 5, 3)), np.random.default_rng(3)
    obs, info = envs.reset(seed=0)
    actions = None
    for t in range(11):
        raw, first = base.core.observation(base.state), info["steps"] == 0
        ref, masks = policy.inputs(raw, memory, first)
        spec_size = envs.feature_spec.size(2)
        np.testing.assert_array_equal(obs[:, :spec_size], ref)
        np.testing.assert_array_equal(envs.action_masks(), masks)
        memory = policy.advance(memory, raw, first)
        if t:
            onehot = obs[:, spec_size:].reshape(3, 2, 6)
            assert not onehot[first].any() and (onehot[~first].argmax(-1) == actions[~first]).all()
        before = base.state.positions.copy()
        actions = rng.integers(6, size=(3, 2))
        obs, _, terminated, truncated, info = envs.step(actions)
        moved = info["steps"] > 0  # not an autoreset row: the drones made the world's moves
        # the world's moves (no no-fly cells in these maps: a move off the grid stays put)
        want = np.clip(before + MOVES[frame.world_action[actions]], 0, np.asarray(base.core.grid_shape) - 1)
        assert np.array_equal(base.state.positions[moved], want[moved])
    assert envs.single_observation_space.contains(obs[0])


def test_the_pettingzoo_features_wrapper_is_the_gymnasium_ones_plus_the_drones_index(windy):
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    from plumetrace.envs.parallel_env import PlumeTraceParallelEnv
    from plumetrace.wrappers import FeatureParallel

    def make():
        env = PlumeTraceParallelEnv(dataset=windy, max_steps=30, action_mask_in_info=True)
        return FeatureParallel(env, previous_action=True, **OPTIONS)

    parallel_api_test(make(), num_cycles=60)
    parallel_seed_test(make)
    par = make()
    gym_env = FeatureObservation(
        gym.make("plumetrace/PlumeTrace-v0", dataset=windy, max_steps=30, action_mask_in_info=True),
        previous_action=True,
        **OPTIONS,
    )
    assert par.feature_names == gym_env.feature_names + ["agent0", "agent1"]
    obs, infos = par.reset(seed=5)
    ref, ref_info = gym_env.reset(seed=5)
    rng = np.random.default_rng(2)
    while par.agents:
        for i, agent in enumerate(["drone_0", "drone_1"]):
            assert par.observation_space(agent).contains(obs[agent])
            np.testing.assert_array_equal(obs[agent][:-2], ref)  # the same features, in the same frame
            assert obs[agent][-2:].tolist() == [float(i == 0), float(i == 1)]
            np.testing.assert_array_equal(infos[agent]["action_mask"], ref_info["action_mask"][i])
        action = rng.integers(6, size=2)
        obs, _, _, _, infos = par.step({"drone_0": action[0], "drone_1": int(action[1])})
        ref, _, terminated, truncated, ref_info = gym_env.step(action)
    assert terminated or truncated


def test_one_drone_with_every_option_keeps_its_discrete_action(windy):
    env = FeatureObservation(
        gym.make("plumetrace/PlumeTrace-v0", dataset=windy, n_agents=1), previous_action=True, **OPTIONS
    )
    assert env.action_space == gym.spaces.Discrete(6)
    check_env(env, skip_render_check=True)
    env.reset(seed=0)
    obs, *_ = env.step(4)
    assert obs[-6:].tolist() == [0, 0, 0, 0, 1, 0]
    envs = FeatureObservationVector(
        gym.make_vec(
            "plumetrace/PlumeTrace-v0", num_envs=2, dataset=windy, n_agents=1, vectorization_mode="vector_entry_point"
        ),
        previous_action=True,
        **OPTIONS,
    )
    envs.reset(seed=0)
    obs, *_ = envs.step(np.array([1, 5]))
    assert obs[:, -6:].argmax(axis=1).tolist() == [1, 5] and envs.observation_space.contains(obs)
