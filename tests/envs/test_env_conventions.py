"""Gymnasium and PettingZoo conventions and API edge cases: the registered
step cap, is_success, one drone's Discrete action, human rendering during steps, render(mode),
the vector env's autoreset mode and its refusals."""

import re
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import plumetrace  # noqa: F401
from plumetrace.envs.core import EnvConfig
from plumetrace.envs.registration import ENV_ID
from plumetrace.envs.vector_env import PlumeTraceVectorEnv, bytes_per_env
from plumetrace.errors import PlumetraceError, available_memory

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def _vec(dataset, **kwargs):
    return gym.make_vec(ENV_ID, dataset=dataset, vectorization_mode="vector_entry_point", **kwargs)


def test_the_registered_cap_is_the_envs_own_and_time_aware_observation_reads_it(tiny_dataset):
    assert gym.spec(ENV_ID).max_episode_steps == EnvConfig().max_steps == 5000
    env = gym.wrappers.TimeAwareObservation(gym.make(ENV_ID, dataset=tiny_dataset))
    assert env.max_timesteps == env.unwrapped.core.config.max_steps == 5000
    capped = gym.make(ENV_ID, dataset=tiny_dataset, max_steps=3, max_episode_steps=3)
    assert capped.spec.max_episode_steps == capped.unwrapped.core.config.max_steps == 3
    assert gym.make(ENV_ID, dataset=tiny_dataset, max_steps=7).unwrapped.spec.max_episode_steps == 7
    assert _vec(tiny_dataset, num_envs=2).spec.max_episode_steps == 5000
    vec = _vec(tiny_dataset, num_envs=2, max_steps=4)  # the env's own cap wins over the registration's
    assert vec.unwrapped.core.config.max_steps == vec.spec.max_episode_steps == 4


def test_is_success_says_whether_every_source_was_found(tiny_dataset):
    env = gym.make(ENV_ID, dataset=tiny_dataset, max_steps=6)
    env.action_space.seed(0)
    ends = []
    for seed in range(30):
        _, info = env.reset(seed=seed)
        assert info["is_success"] is False
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            done = terminated or truncated
        assert info["is_success"] is terminated
        ends.append(terminated)
    assert any(ends) and not all(ends), "both endings occur on these tiny maps"
    vec = _vec(tiny_dataset, num_envs=64, max_steps=6)
    vec.reset(seed=0)
    vec.action_space.seed(0)
    for _ in range(6):
        _, _, terminated, truncated, info = vec.step(vec.action_space.sample())
        assert np.array_equal(info["is_success"], info["found"] == 2) and info["_is_success"].all()
        assert info["is_success"][terminated].all() and not info["is_success"][truncated].any()


def test_one_drone_acts_with_a_discrete_action(small_dataset):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, dataset=small_dataset, n_agents=1)
    assert env.action_space == gym.spaces.Discrete(6)
    check_env(env.unwrapped, skip_render_check=True)
    twin = gym.make(ENV_ID, dataset=small_dataset, n_agents=1)
    env.reset(seed=2)
    twin.reset(seed=2)
    for move in (0, 2, 4, 1):
        a, b = env.step(np.int64(move))[0], twin.step([move])[0]  # the old per-drone form still steps
        np.testing.assert_array_equal(a, b)
    assert gym.make(ENV_ID, dataset=small_dataset, n_agents=2).action_space == gym.spaces.MultiDiscrete([6, 6])
    vec = _vec(small_dataset, num_envs=3, n_agents=1)
    assert vec.single_action_space == gym.spaces.Discrete(6) and vec.action_space.shape == (3,)
    vec.reset(seed=0)
    vec.step(vec.action_space.sample())
    vec.step(np.zeros((3, 1), np.int64))


def test_the_vector_env_has_gymnasiums_autoreset_mode(tiny_dataset):
    vec = _vec(tiny_dataset, num_envs=8, max_steps=1)  # cap 1: no row can end before the first step
    assert vec.autoreset_mode is AutoresetMode.NEXT_STEP is vec.metadata["autoreset_mode"]
    vec.reset(seed=0)
    vec.action_space.seed(0)
    *_, terminated, truncated, _ = vec.step(vec.action_space.sample())
    assert (terminated | truncated).all()  # the cap ends every row at its first step
    obs, reward, terminated, truncated, info = vec.step(vec.action_space.sample())
    assert (info["steps"] == 0).all() and (reward == 0).all() and not (terminated | truncated).any()


@pytest.mark.parametrize(
    "kwargs,shape",
    [({}, (4, 3)), ({}, (8,)), ({}, (2, 4)), ({"action_mode": "joint"}, (4, 1)), ({"n_agents": 1}, (4, 2))],
)
def test_the_vector_env_refuses_actions_of_the_wrong_shape(small_dataset, kwargs, shape):
    vec = PlumeTraceVectorEnv(num_envs=4, dataset=small_dataset, **kwargs)
    vec.reset(seed=0)
    with pytest.raises(
        PlumetraceError, match=rf"actions of shape \({shape[0]}, ?{shape[1] if len(shape) > 1 else ''}"
    ) as e:
        vec.step(np.zeros(shape, np.int64))
    assert "\n" not in str(e.value) and "(4," in str(e.value).split("must be")[1]


def test_a_num_envs_beyond_memory_is_refused_before_allocating(small_dataset):
    per_env = bytes_per_env(PlumeTraceVectorEnv(num_envs=1, dataset=small_dataset).core)
    with pytest.raises(PlumetraceError) as e:
        PlumeTraceVectorEnv(num_envs=10**12, dataset=small_dataset)
    message = str(e.value)
    assert message.startswith("num_envs=1000000000000 would need about ") and "\n" not in message
    limit = int(re.search(r"\(num_envs: at most (\d+)\)$", message).group(1))
    assert limit == pytest.approx(0.8 * available_memory() / per_env, rel=0.2)  # free memory moves a little
    assert 100 <= per_env <= 10_000  # state arrays plus a few observations, in bytes


def test_the_module_prefixed_id_works_in_a_fresh_process(tmp_path, tiny_dataset):
    from plumetrace.scenarios.dataset import save

    path = tmp_path / "maps.npz"
    save(tiny_dataset, path)
    script = (
        "import gymnasium as gym\n"
        "try:\n"
        f"    gym.make('{ENV_ID}', dataset={str(path)!r})\n"
        "except gym.error.Error as e:\n"
        "    print('bare id:', type(e).__name__)\n"
        f"env = gym.make('plumetrace:{ENV_ID}', dataset={str(path)!r})\n"
        "print('prefixed id:', env.reset(seed=0)[0].shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    assert "bare id: NamespaceNotFound" in out and "prefixed id: (8,)" in out


def test_human_mode_prints_at_every_reset_and_step(tiny_dataset, capsys):
    from plumetrace.envs.parallel_env import PlumeTraceParallelEnv

    env = gym.make(ENV_ID, dataset=tiny_dataset, render_mode="human", max_steps=3)
    env.reset(seed=0)
    assert capsys.readouterr().out.count("step 0") == 1
    for _ in range(2):
        env.step(env.action_space.sample())
    out = capsys.readouterr().out
    assert "step 1" in out and "step 2" in out
    par = PlumeTraceParallelEnv(dataset=tiny_dataset, render_mode="human", max_steps=3)
    par.reset(seed=0)
    par.step({a: 0 for a in par.agents})
    out = capsys.readouterr().out
    assert "step 0" in out and "step 1" in out


def test_render_takes_the_optional_mode_rllibs_pettingzoo_wrappers_pass(tiny_dataset):
    # ray/rllib/env/wrappers/pettingzoo_env.py: render() returns self.par_env.render(self.render_mode)
    # (and self.env.render(...) for the AEC env), where RLlib's own render_mode is None
    from plumetrace.envs import plumetrace_v0
    from plumetrace.envs.gym_env import PlumeTraceEnv
    from plumetrace.envs.parallel_env import PlumeTraceParallelEnv

    par = PlumeTraceParallelEnv(dataset=tiny_dataset, render_mode="ansi")
    par.reset(seed=0)
    assert par.render(None) == par.render("ansi") == par.render() and "step 0" in par.render()
    with pytest.raises(PlumetraceError, match="render mode 'rgb_array'.*'ansi'"):
        par.render("rgb_array")
    aec = plumetrace_v0.env(dataset=tiny_dataset, render_mode="ansi")
    aec.reset(seed=0)
    assert "step 0" in aec.render(None)
    single = PlumeTraceEnv(dataset=tiny_dataset, render_mode="rgb_array")
    single.reset(seed=0)
    assert single.render(None).shape == single.render().shape


def test_unknown_agents_are_refused_by_both_space_methods(small_dataset):
    from plumetrace.envs.parallel_env import PlumeTraceParallelEnv, UnknownAgentError
    from plumetrace.wrappers import FeatureParallel

    env = PlumeTraceParallelEnv(n_agents=3, dataset=small_dataset)
    for space in (env.action_space, env.observation_space, FeatureParallel(env).observation_space):
        with pytest.raises(KeyError) as e:  # PettingZoo's envs raise KeyError from their dict of spaces
            space("drone_9")
        assert isinstance(e.value, (UnknownAgentError, PlumetraceError))
        assert str(e.value) == "agent 'drone_9' is not one of drone_0, drone_1, drone_2"
    assert env.observation_space("drone_2").shape == (12,) and env.action_space("drone_0").n == 6
