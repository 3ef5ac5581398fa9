"""API conformance of the three shells: Gymnasium check_env, PettingZoo's parallel tests,
the vector env's spaces and next-step autoreset, registration, rendering."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from pettingzoo.test import parallel_api_test, parallel_seed_test

import plumetrace  # noqa: F401  registers the env id
from plumetrace.envs.gym_env import PlumeTraceEnv
from plumetrace.envs.parallel_env import PlumeTraceParallelEnv
from plumetrace.envs.registration import ENV_ID
from plumetrace.envs.vector_env import PlumeTraceVectorEnv

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"n_agents": 3, "observe_found_count": True, "action_mask_in_info": True},
        {"sensor": "realistic", "reward_rule": "paper_literal", "split": "test"},
    ],
)
def test_gymnasium_check_env(small_dataset, kwargs):
    env = PlumeTraceEnv(dataset=small_dataset, **kwargs)
    check_env(env, skip_render_check=True)


def test_check_env_with_default_dataset_and_render():
    env = gym.make(ENV_ID, render_mode="ansi")
    check_env(env.unwrapped)
    assert env.unwrapped.core.dataset.n_maps == 40
    assert set(env.unwrapped.core.map_ids) == set(range(20)), "default split is the train split"


def rollout(env, seed, n_steps):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [(obs, 0.0, False, False, info["found"])]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        out.append((obs, reward, terminated, truncated, info["found"]))
        if terminated or truncated:
            break
    return out


def test_determinism_same_seed_same_trajectory(small_dataset):
    a = rollout(PlumeTraceEnv(dataset=small_dataset), 7, 300)
    b = rollout(PlumeTraceEnv(dataset=small_dataset), 7, 300)
    c = rollout(PlumeTraceEnv(dataset=small_dataset), 8, 300)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:] == y[1:]
    assert not np.array_equal(a[0][0], c[0][0])


def test_info_and_reset_options(small_dataset):
    env = PlumeTraceEnv(dataset=small_dataset, action_mask_in_info=True, split="all")
    obs, info = env.reset(seed=0, options={"map_index": 4, "starts": [[0, 0, 0], [7, 6, 5]], "noise_k": 0.07})
    assert info["map_id"] == 4 and info["found"] == 0 and info["steps"] == 0
    np.testing.assert_array_equal(obs[[1, 2, 3, 5, 6, 7]], [0, 0, 0, 7, 6, 5])
    mask = info["action_mask"]
    assert mask.shape == (2, 6) and mask.dtype == np.int8  # Gymnasium's mask convention
    assert mask[0].tolist() == [1, 0, 1, 0, 1, 0]
    assert mask[1].tolist() == [0, 1, 0, 1, 0, 1]


def test_make_registered_id_and_kwargs(small_dataset):
    env = gym.make(ENV_ID, n_agents=4, dataset=small_dataset, max_steps=3)
    assert env.action_space == gym.spaces.MultiDiscrete([6] * 4)
    assert env.observation_space.shape == (16,)
    env.reset(seed=1)
    flags = [env.step(env.action_space.sample())[3] for _ in range(3)]
    assert flags[-1] or env.unwrapped.state.found.all()


def test_render_modes(small_dataset):
    env = PlumeTraceEnv(dataset=small_dataset, render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    assert isinstance(text, str) and text.count("\n") >= small_dataset.grid.ny + 2
    assert "S" in text or "*" in text
    env = PlumeTraceEnv(dataset=small_dataset, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0
    assert PlumeTraceEnv(dataset=small_dataset).render() is None


def test_pettingzoo_parallel_api(small_dataset):
    parallel_api_test(PlumeTraceParallelEnv(n_agents=3, dataset=small_dataset, max_steps=300), num_cycles=400)
    parallel_api_test(
        PlumeTraceParallelEnv(n_agents=2, dataset=small_dataset, action_mask_in_info=True, observe_found_count=True),
        num_cycles=200,
    )


def test_pettingzoo_parallel_seed(small_dataset):
    parallel_seed_test(lambda: PlumeTraceParallelEnv(n_agents=3, dataset=small_dataset, max_steps=200))


def test_pettingzoo_agents_removed_on_end_and_state(tiny_dataset):
    env = PlumeTraceParallelEnv(n_agents=2, dataset=tiny_dataset, max_steps=4)
    obs, infos = env.reset(seed=3)
    assert env.agents == ["drone_0", "drone_1"] and set(obs) == set(env.agents)
    assert env.state_space.contains(env.state())
    np.testing.assert_array_equal(obs["drone_0"], obs["drone_1"])
    for _ in range(4):
        obs, rewards, terms, truncs, infos = env.step({a: 0 for a in env.agents})
        assert len(set(rewards.values())) == 1, "the reward is global"
        if any(terms.values()) or any(truncs.values()):
            break
    assert env.agents == []
    assert env.state().shape == (2 * 3 + 2 + 2,)


def test_vector_make_vec_spaces_and_metadata(small_dataset):
    envs = gym.make_vec(ENV_ID, num_envs=5, vectorization_mode="vector_entry_point", dataset=small_dataset, n_agents=3)
    assert isinstance(envs.unwrapped, PlumeTraceVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = envs.reset(seed=0)
    assert obs.shape == (5, 12) and envs.observation_space.contains(obs)
    envs.action_space.seed(0)
    for _ in range(20):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
        assert reward.shape == terminated.shape == truncated.shape == (5,)
        assert info["found"].shape == (5,) and info["_found"].all()
    envs.close()


def test_vector_next_step_autoreset(tiny_dataset):
    envs = PlumeTraceVectorEnv(num_envs=64, dataset=tiny_dataset, max_steps=6)
    envs.reset(seed=2)
    envs.action_space.seed(2)
    ended_before = np.zeros(64, dtype=bool)
    seen_end = 0
    for _ in range(40):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        # rows that ended last step restart now: reward 0, flags off, step counter 0
        assert (reward[ended_before] == 0).all()
        assert not (terminated | truncated)[ended_before].any()
        assert (info["steps"][ended_before] == 0).all()
        assert (info["steps"][~ended_before] >= 1).all()
        ended_before = terminated | truncated
        seen_end += int(ended_before.sum())
    assert seen_end > 0


def test_vector_deterministic_and_reset_mask(small_dataset):
    def run(seed):
        envs = PlumeTraceVectorEnv(num_envs=8, dataset=small_dataset, max_steps=10)
        obs, _ = envs.reset(seed=seed)
        envs.action_space.seed(seed)
        trace = [obs]
        for _ in range(25):
            trace.append(envs.step(envs.action_space.sample())[0])
        return np.stack(trace)

    np.testing.assert_array_equal(run(4), run(4))
    envs = PlumeTraceVectorEnv(num_envs=4, dataset=small_dataset)
    envs.reset(seed=0)
    envs.step(np.zeros((4, 2), dtype=np.int64))
    mask = np.array([True, False, True, False])
    envs.reset(options={"reset_mask": mask})
    assert envs.state.steps.tolist() == [0, 1, 0, 1]


def test_vector_works_with_gymnasium_wrappers(small_dataset):
    envs = gym.wrappers.vector.RecordEpisodeStatistics(
        PlumeTraceVectorEnv(num_envs=16, dataset=small_dataset, max_steps=5)
    )
    envs.reset(seed=0)
    for _ in range(5):  # the 5th step truncates every row
        *_, info = envs.step(envs.action_space.sample())
    assert "episode" in info and info["_episode"].all()
    assert (info["episode"]["l"][info["_episode"]] <= 5).all()
