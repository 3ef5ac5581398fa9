"""What Gymnasium, PettingZoo and SB3 users expect: joint-Discrete actions, action
masks, the PettingZoo module convention, render modes, vector seeding and reset options, and
clear errors for silently accepted input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test

import plumetrace  # noqa: F401
from plumetrace.envs import plumetrace_v0
from plumetrace.envs.gym_env import PlumeTraceEnv, joint_mask, joint_to_moves, moves_to_joint
from plumetrace.envs.parallel_env import PlumeTraceParallelEnv
from plumetrace.envs.registration import ENV_ID
from plumetrace.envs.sensors import standard_normal
from plumetrace.envs.vector_env import PlumeTraceVectorEnv
from plumetrace.errors import PlumetraceError

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


# ------------------------------------------------------------------ joint actions and masks


def test_joint_mode_is_discrete_and_passes_check_env(small_dataset):
    env = gym.make(ENV_ID, dataset=small_dataset, n_agents=3, action_mode="joint")
    assert env.action_space == gym.spaces.Discrete(6**3)
    check_env(env.unwrapped, skip_render_check=True)


def test_joint_actions_move_like_the_per_drone_actions(small_dataset):
    joint = PlumeTraceEnv(dataset=small_dataset, n_agents=3, action_mode="joint", max_steps=60)
    multi = PlumeTraceEnv(dataset=small_dataset, n_agents=3, max_steps=60)
    a, _ = joint.reset(seed=4)
    b, _ = multi.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(60):
        moves = rng.integers(6, size=3)
        ra = joint.step(moves_to_joint(moves))
        rb = multi.step(moves)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]
        if ra[2] or ra[3]:
            break
    assert joint_to_moves(moves_to_joint([5, 0, 3]), 3) == [5, 0, 3]
    assert moves_to_joint([1, 2]) == 1 + 2 * 6


def test_action_masks_per_drone_and_joint(small_dataset):
    env = PlumeTraceEnv(dataset=small_dataset, split="all")
    env.reset(seed=0, options={"starts": [[0, 0, 0], [7, 6, 5]]})
    mask = env.action_masks()
    assert mask.dtype == bool and mask.shape == (2, 6)
    assert mask[0].tolist() == [True, False, True, False, True, False]
    assert mask[1].tolist() == [False, True, False, True, False, True]
    jenv = PlumeTraceEnv(dataset=small_dataset, split="all", action_mode="joint")
    jenv.reset(seed=0, options={"starts": [[0, 0, 0], [7, 6, 5]]})
    jmask = jenv.action_masks()
    assert jmask.shape == (36,) and jmask.dtype == bool and jmask.sum() == 9
    for a in range(36):
        m0, m1 = joint_to_moves(a, 2)
        assert jmask[a] == (mask[0, m0] and mask[1, m1])
    np.testing.assert_array_equal(joint_mask(mask), jmask)
    vec = PlumeTraceVectorEnv(num_envs=3, dataset=small_dataset)
    vec.reset(seed=0)
    assert vec.action_masks().shape == (3, 2, 6)


def test_joint_mode_limits_and_bad_actions(small_dataset):
    with pytest.raises(PlumetraceError, match="action_mode 'both'"):
        PlumeTraceEnv(dataset=small_dataset, action_mode="both")
    with pytest.raises(PlumetraceError, match="6\\*\\*9"):
        PlumeTraceEnv(dataset=small_dataset, n_agents=9, action_mode="joint")
    env = PlumeTraceEnv(dataset=small_dataset, action_mode="joint")
    env.reset(seed=0)
    for bad in (36, -1, 3.0, [1, 2], True):
        with pytest.raises(PlumetraceError, match="action"):
            env.step(bad)
    env.step(np.int64(35))


# ------------------------------------------------------------------ silently accepted input, now refused


@pytest.mark.parametrize("bad", [np.array([0.7, 1.0]), [0.7, 1], [1, 2, 3], np.array([1, 6]), [True, 0]])
def test_gym_shell_refuses_bad_actions(small_dataset, bad):
    env = PlumeTraceEnv(dataset=small_dataset)
    env.reset(seed=0)
    with pytest.raises(PlumetraceError, match="action"):
        env.step(bad)


def test_vector_and_parallel_refuse_float_actions(small_dataset):
    vec = PlumeTraceVectorEnv(num_envs=2, dataset=small_dataset)
    vec.reset(seed=0)
    with pytest.raises(PlumetraceError, match="float64"):
        vec.step(np.full((2, 2), 0.7))
    par = PlumeTraceParallelEnv(dataset=small_dataset)
    par.reset(seed=0)
    with pytest.raises(PlumetraceError, match="0.7"):
        par.step({"drone_0": 0.7, "drone_1": 1})
    with pytest.raises(PlumetraceError, match="drone_7"):
        par.step({"drone_0": 0, "drone_1": 1, "drone_7": 2})
    for bad, message in (
        ([0, 1], "actions [0, 1] must be a dict of agent -> move"),
        ({"drone_0": 0}, "no action given for ['drone_1']"),
        ({"drone_0": 0, "drone_9": 1}, "no action given for ['drone_1']"),
        ({"drone_0": 0, "drone_1": True}, "action True of drone_1 must be an integer in 0..5"),
        ({"drone_0": 6, "drone_1": 0}, "action 6 of drone_0 must be an integer in 0..5"),
    ):
        with pytest.raises(PlumetraceError) as refused:
            par.step(bad)
        assert str(refused.value) == message
    par.step({"drone_0": np.int64(0), "drone_1": np.array(1)})


def test_step_after_the_episode_ended_is_refused(small_dataset):
    env = gym.make(ENV_ID, dataset=small_dataset, max_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        *_, truncated, _ = env.step(env.action_space.sample())
    assert truncated
    with pytest.raises(PlumetraceError, match="ended"):
        env.step(env.action_space.sample())
    env.reset()
    env.step(env.action_space.sample())


SHELLS = [
    lambda ds: PlumeTraceEnv(dataset=ds),
    lambda ds: PlumeTraceParallelEnv(dataset=ds),
    lambda ds: PlumeTraceVectorEnv(num_envs=3, dataset=ds),
]


@pytest.mark.parametrize("make", SHELLS)
@pytest.mark.parametrize(
    "options, pattern",
    [
        ({"starts": [[0, 0, 0]]}, "start cells of shape \\(1, 3\\)"),
        ({"starts": [[0, 0, 0], [1.5, 0, 0]]}, "must be integers"),
        ({"starts": [[0, 0, 0], [99, 0, 0]]}, "on the grid"),
        ({"noise_k": float("nan")}, "noise_k \\[?nan"),
        ({"noise_k": -0.1}, "noise_k"),
        ({"map_index": 1.5}, "map_index 1.5"),
        ({"map_index": 99}, "map_index"),
        ("map 3", "must be a dict"),
    ],
)
def test_reset_options_are_checked_the_same_way_in_every_shell(small_dataset, make, options, pattern):
    env = make(small_dataset)
    with pytest.raises(PlumetraceError, match=pattern):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize("make", SHELLS)
def test_reset_options_pin_the_episode_in_every_shell(small_dataset, make):
    env = make(small_dataset)
    out = env.reset(seed=0, options={"map_index": 1, "starts": [[1, 2, 3], [4, 5, 0]], "noise_k": 0.0})
    obs = out[0]
    obs = obs["drone_0"] if isinstance(obs, dict) else obs
    obs = np.atleast_2d(obs)
    np.testing.assert_array_equal(obs[:, [1, 2, 3, 5, 6, 7]], np.tile([1, 2, 3, 4, 5, 0], (len(obs), 1)))
    core = env.core
    field = core.fields[1]
    np.testing.assert_array_equal(obs[:, 0], field[core.flat(np.array([1, 2, 3]))])  # noise_k = 0: exact
    with pytest.warns(UserWarning, match="typo"):
        env.reset(seed=0, options={"typo": 1})


def test_vector_options_per_row_and_with_reset_mask(small_dataset):
    vec = PlumeTraceVectorEnv(num_envs=3, dataset=small_dataset)
    vec.reset(seed=0, options={"map_index": [0, 1, 2]})
    assert vec.state.map_index.tolist() == [0, 1, 2]
    vec.reset(options={"reset_mask": np.array([False, True, False]), "map_index": 0, "starts": [[0, 0, 0], [1, 1, 1]]})
    assert vec.state.map_index.tolist() == [0, 0, 2]
    assert vec.state.positions[1].tolist() == [[0, 0, 0], [1, 1, 1]]
    with pytest.raises(PlumetraceError, match="reset_mask"):
        vec.reset(options={"reset_mask": [1, 0, 1]})


def test_vector_reset_takes_a_seed_list(small_dataset):
    def first_obs(seed):
        return PlumeTraceVectorEnv(num_envs=3, dataset=small_dataset).reset(seed=seed)[0]

    np.testing.assert_array_equal(first_obs([1, 2, 3]), first_obs([1, 2, 3]))
    assert not np.array_equal(first_obs([1, 2, 3]), first_obs([1, 2, 4]))
    with pytest.raises(PlumetraceError, match="3 integers"):
        first_obs([1, 2])
    with pytest.raises(PlumetraceError, match="seed"):
        first_obs(-1)
    sync = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", dataset=small_dataset)
    sync.reset(seed=[5, 6, 7])


# ------------------------------------------------------------------ PettingZoo conventions, rendering


def test_pettingzoo_module_convention(small_dataset):
    api_test(plumetrace_v0.env(dataset=small_dataset, max_cycles=40), num_cycles=100)
    parallel_api_test(plumetrace_v0.parallel_env(dataset=small_dataset, max_cycles=40), num_cycles=100)
    parallel_seed_test(lambda: plumetrace_v0.parallel_env(dataset=small_dataset, max_cycles=40))
    render_test(lambda render_mode=None: plumetrace_v0.env(dataset=small_dataset, render_mode=render_mode))
    assert plumetrace_v0.raw_env(dataset=small_dataset).metadata["name"] == "plumetrace_v0"


def test_max_cycles_is_the_step_cap(small_dataset):
    env = plumetrace_v0.parallel_env(dataset=small_dataset, max_cycles=3)
    assert env.core.config.max_steps == 3
    env.reset(seed=0)
    for _ in range(3):
        _, _, _, truncs, _ = env.step({a: 0 for a in env.agents})
    assert all(truncs.values()) and env.agents == []
    with pytest.raises(PlumetraceError, match="max_cycles"):
        PlumeTraceParallelEnv(dataset=small_dataset, max_steps=4, max_cycles=3)


def test_human_mode_prints_and_rgb_frames_follow_the_drones(small_dataset, capsys):
    env = PlumeTraceEnv(dataset=small_dataset, render_mode="human")
    env.reset(seed=0)
    assert env.render() is None
    assert "found 0/2" in capsys.readouterr().out
    env = PlumeTraceEnv(dataset=small_dataset, render_mode="rgb_array")
    env.reset(seed=0)
    env.action_space.seed(0)  # unseeded, the walk could find both sources and end early: a flaky test
    first = env.render()
    for _ in range(50):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    frame = env.render()  # NumPy-drawn (benchmarks/README.md gives its speed)
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape == first.shape
    assert not np.array_equal(frame, first), "the drones moved"


def test_small_normal_draws_are_standard_and_bounded():
    rng = np.random.default_rng(0)
    z = np.concatenate([standard_normal(rng, (1, 2)).ravel() for _ in range(20000)]).astype(np.float64)
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1) < 0.03
    assert np.abs(z).max() <= 6
    assert standard_normal(rng, (1, 2)).dtype == np.float32


def test_vector_joint_mode_matches_per_drone_actions(small_dataset):
    joint = gym.make_vec(
        ENV_ID,
        num_envs=4,
        vectorization_mode="vector_entry_point",
        dataset=small_dataset,
        action_mode="joint",
        max_steps=20,
    )
    multi = PlumeTraceVectorEnv(num_envs=4, dataset=small_dataset, max_steps=20)
    assert joint.single_action_space == gym.spaces.Discrete(36)
    a, _ = joint.reset(seed=1)
    b, _ = multi.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(30):
        moves = rng.integers(6, size=(4, 2))
        ra = joint.step(moves[:, 0] + 6 * moves[:, 1])
        rb = multi.step(moves)
        for x, y in zip(ra[:4], rb[:4]):
            np.testing.assert_array_equal(x, y)
    masks = joint.unwrapped.action_masks()
    assert masks.shape == (4, 36)
    np.testing.assert_array_equal(masks[2], joint_mask(multi.action_masks()[2]))
    with pytest.raises(PlumetraceError, match="0..35"):
        joint.step(np.full(4, 36))
