"""The hidden-count task (EnvConfig.task = "declare"): a seventh action DECLARE ends the episode;
the last find does not; a declaration with sources left costs miss_penalty per missed source;
padding slots of maps with a varying count start found; nothing observed tells the count."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.declare import DECLARE
from plumetrace.envs.faults import FaultConfig
from plumetrace.envs.gym_env import PlumeTraceEnv
from plumetrace.envs.parallel_env import PlumeTraceParallelEnv
from plumetrace.envs.vector_env import PlumeTraceVectorEnv
from plumetrace.errors import PlumetraceError
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate

GRID = GridConfig(nx=8, ny=7, nz=4)


@pytest.fixture(scope="module")
def varying():
    return generate(GeneratorConfig(grid=GRID, n_maps=12, n_train=6, n_sources=1, max_sources=4, seed=3))


def core_on(dataset, **config):
    return PlumeCore(dataset, EnvConfig(**config))


def test_config_of_the_task():
    assert EnvConfig().task == "paper" and EnvConfig().n_actions == 6
    assert EnvConfig(task="declare").n_actions == 7
    with pytest.raises(PlumetraceError, match="observe_found_count"):
        EnvConfig(task="declare", observe_found_count=True)
    with pytest.raises(PlumetraceError, match="task"):
        EnvConfig(task="hidden")
    with pytest.raises(PlumetraceError, match="miss_penalty"):
        EnvConfig(task="declare", miss_penalty=-1.0)


def test_padding_starts_found_and_is_not_counted(varying):
    core = core_on(varying, task="declare")
    state = core.reset(12, np.random.default_rng(0), map_index=np.arange(12))
    assert np.array_equal(state.found, varying.padding)
    assert np.array_equal(core.found_count(state), np.zeros(12))


def _on_source(core, map_index, slot=0):
    """Starts with drone 0 one Forward move (+x) away from a real source (the source is not on x = 0)."""
    cell = core.source_cells[map_index, slot]
    assert cell[0] > 0
    return np.array([[cell - [1, 0, 0], cell - [1, 0, 0]]])


def test_declaring_ends_the_episode_and_charges_the_missed_sources(varying):
    core = core_on(varying, task="declare", miss_penalty=100.0)
    rng = np.random.default_rng(1)
    m = int(np.flatnonzero(varying.source_counts >= 2)[0])
    if varying.cells[m, 0, 0] == 0:
        pytest.skip("first source on the x = 0 face")
    state = core.reset(1, rng, map_index=[m], starts=_on_source(core, m))
    before = state.positions.copy()
    # drone 0 finds source 0 while drone 1 declares in the same step (it stays put)
    reward, terminated, truncated = core.step(state, np.array([[0, DECLARE]]), rng)
    count = int(varying.source_counts[m])
    assert terminated[0] and not truncated[0] and state.declared[0]
    assert np.array_equal(state.positions[0, 1], before[0, 1])
    assert core.found_count(state)[0] == 1
    assert reward[0] == pytest.approx(10.0 - 100.0 * (count - 1))


def test_the_last_find_does_not_end_it_and_the_cap_leaves_it_undeclared(varying):
    m = int(np.flatnonzero(varying.source_counts == 1)[0])
    if varying.cells[m, 0, 0] == 0:
        pytest.skip("source on the x = 0 face")
    rng = np.random.default_rng(2)
    paper, hidden = core_on(varying, max_steps=3), core_on(varying, task="declare", max_steps=3)
    for core in (paper, hidden):
        state = core.reset(1, rng, map_index=[m], starts=_on_source(core, m))
        reward, terminated, _ = core.step(state, np.array([[0, 0]]), rng)
        assert reward[0] == 10.0  # the padding slots add nothing
        assert terminated[0] == (core is paper)
    for _ in range(2):
        reward, terminated, truncated = hidden.step(state, np.array([[1, 1]]), rng)
        assert reward[0] == -1.0 and not terminated[0]
    assert truncated[0] and not state.declared[0]
    # a declaration with every source found costs nothing beyond the step
    state = hidden.reset(1, rng, map_index=[m], starts=_on_source(hidden, m))
    hidden.step(state, np.array([[0, 0]]), rng)
    reward, terminated, _ = hidden.step(state, np.array([[DECLARE, 1]]), rng)
    assert terminated[0] and reward[0] == -1.0


def test_actions_past_declare_and_declare_in_the_paper_task_are_refused(varying):
    rng = np.random.default_rng(0)
    for core, bad in ((core_on(varying), DECLARE), (core_on(varying, task="declare"), DECLARE + 1)):
        state = core.reset(1, rng)
        with pytest.raises(PlumetraceError, match="actions must be integers"):
            core.step(state, np.array([[0, bad]]), rng)


def test_a_failed_drones_declare_is_ignored(varying):
    faults = FaultConfig(failures=1, failure_step_low=1, failure_step_high=1)
    core = core_on(varying, task="declare", faults=faults)
    rng = np.random.default_rng(0)
    state = core.reset(1, rng, fail_steps=[[1, 0]])
    _, terminated, _ = core.step(state, np.array([[DECLARE, 0]]), rng)  # drone 0 fails in step 1: no act
    assert not state.alive[0, 0] and not terminated[0]
    _, terminated, _ = core.step(state, np.array([[DECLARE, 0]]), rng)
    assert not terminated[0]
    _, terminated, _ = core.step(state, np.array([[0, DECLARE]]), rng)
    assert terminated[0]


def test_action_mask_allows_declare_everywhere(varying):
    core = core_on(varying, task="declare")
    mask = core.action_mask(core.reset(5, np.random.default_rng(0)))
    assert mask.shape == (5, 2, 7) and mask[..., DECLARE].all()


def test_gymnasium_shell(varying):
    env = PlumeTraceEnv(dataset=varying, task="declare", max_steps=40)
    check_env(env, skip_render_check=True)
    assert env.action_space.nvec.tolist() == [7, 7]
    assert PlumeTraceEnv(dataset=varying, task="declare", action_mode="joint").action_space.n == 49
    obs, info = env.reset(seed=0)
    assert obs.shape == (8,) and not info["is_success"]
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step([0, 2])
        assert not info["is_success"]  # nothing before the end tells how many remain
    obs, reward, terminated, truncated, info = env.step([DECLARE, 0])
    assert terminated and info["is_success"] == (info["found"] == varying.source_counts[info["map_id"]])


def test_pettingzoo_shell_and_its_state_hide_the_count(varying):
    env = PlumeTraceParallelEnv(dataset=varying, task="declare", max_steps=40)
    parallel_api_test(env, num_cycles=60)
    assert env.action_space("drone_0").n == 7
    env.reset(seed=1)
    found = env.state()[6:10]
    assert not found.any()  # the padding slots (found from the start) are not shown
    _, rewards, terminations, _, _ = env.step({"drone_0": DECLARE, "drone_1": 0})
    assert all(terminations.values()) and env.agents == []


def test_vector_shell(varying):
    env = PlumeTraceVectorEnv(num_envs=6, dataset=varying, task="declare", max_steps=40)
    assert env.single_action_space.nvec.tolist() == [7, 7]
    env.reset(seed=0)
    actions = np.zeros((6, 2), dtype=np.int64)
    actions[:3, 0] = DECLARE
    _, reward, terminated, truncated, info = env.step(actions)
    assert terminated.tolist() == [True] * 3 + [False] * 3
    assert (reward[:3] <= -1.0 - 100.0).all() and (reward[3:] == -1.0).all()  # nothing found in one step
    assert not info["is_success"].any()
    _, reward, terminated, _, info = env.step(np.zeros((6, 2), dtype=np.int64))
    assert (reward[:3] == 0.0).all() and not terminated[:3].any()  # those rows were reset


def test_paper_task_on_varying_counts_ends_at_the_last_real_find(varying):
    env = PlumeTraceVectorEnv(num_envs=1, dataset=varying, max_steps=400, map_ids=[0])
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    total, info = 0.0, None
    for _ in range(400):
        _, reward, terminated, truncated, info = env.step(rng.integers(6, size=(1, 2)))
        total += reward[0] if reward[0] > 0 else 0.0
        if terminated[0] or truncated[0]:
            break
    if terminated[0]:
        assert info["is_success"][0] and info["found"][0] == varying.source_counts[0]
        assert total == 10.0 * varying.source_counts[0]
