"""The fault model of the batched core: failures, dropouts, battery, no-fly cells,
collisions, on hand-built moves and over random play."""

import dataclasses

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

from plumetrace.envs import plumetrace_v0
from plumetrace.envs.core import OBS_PER_AGENT, EnvConfig, PlumeCore
from plumetrace.envs.faults import FAILED_READING, PROFILES, FaultConfig, collision_pairs, resolve_profile
from plumetrace.envs.gym_env import PlumeTraceEnv
from plumetrace.envs.parallel_env import PlumeTraceParallelEnv
from plumetrace.envs.sensors import SensorConfig
from plumetrace.envs.vector_env import PlumeTraceVectorEnv
from plumetrace.errors import PlumetraceError

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
FORWARD, BACKWARD, LEFT, RIGHT, UP, DOWN = range(6)


def core_with(dataset, n_agents=2, max_steps=500, **faults):
    return PlumeCore(
        dataset,
        EnvConfig(
            n_agents=n_agents, max_steps=max_steps, sensor=SensorConfig.named("ideal"), faults=FaultConfig(**faults)
        ),
    )


def with_obstacles(dataset, boxes):
    """The dataset with the cells of ``boxes`` ((lo, hi) inclusive cell corners) blocked on every map."""
    blocked = np.zeros(dataset.fields.shape, dtype=bool)
    for lo, hi in boxes:
        blocked[:, lo[0] : hi[0] + 1, lo[1] : hi[1] + 1, lo[2] : hi[2] + 1] = True
    flat_sources = dataset.cells @ np.array([dataset.grid.shape[1] * dataset.grid.shape[2], dataset.grid.shape[2], 1])
    blocked.reshape(dataset.n_maps, -1)[np.arange(dataset.n_maps)[:, None], flat_sources] = False
    return dataclasses.replace(dataset, blocked=blocked)


def test_faults_are_off_by_default_and_profile_none_is_the_fault_free_core(small_dataset):
    assert not FaultConfig().enabled and resolve_profile("none") == ("none", FaultConfig())
    core = PlumeCore(small_dataset, EnvConfig(n_agents=2))
    assert not core.faulty and core.config.obs_size == 2 * OBS_PER_AGENT
    state = core.reset(4, np.random.default_rng(0))
    assert state.alive is None and state.heard is None
    for name, config in PROFILES.items():
        assert config.enabled == (name != "none")


def test_failure_draws_are_deterministic_per_seed(small_dataset):
    core = core_with(small_dataset, n_agents=3, failures=2, failure_step_low=3, failure_step_high=9)
    a = core.reset(200, np.random.default_rng(7)).fail_steps
    b = core.reset(200, np.random.default_rng(7)).fail_steps
    c = core.reset(200, np.random.default_rng(8)).fail_steps
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert ((a > 0).sum(axis=1) == 2).all(), "exactly two drones of three fail in every episode"
    assert a[a > 0].min() >= 3 and a.max() <= 9
    assert set(np.flatnonzero((a > 0).any(axis=0))) == {0, 1, 2}, "every drone can be the one that fails"


def test_absent_drones_vary_the_team_size_and_leave_one_drone_flying(small_dataset):
    core = core_with(small_dataset, n_agents=3, failures=1, absent=2, failure_step_low=5, failure_step_high=9)
    steps = core.reset(600, np.random.default_rng(3)).fail_steps
    absent = (steps == 1).sum(axis=1)
    assert set(absent) == {0, 1, 2}, "every count of absent drones 0..absent is drawn"
    failing = ((steps >= 5) & (steps <= 9)).sum(axis=1)
    assert np.array_equal(failing, np.minimum(1, 2 - absent)), "the failures strike the others, never the last"
    assert ((steps == 0) | (steps == 1) | ((steps >= 5) & (steps <= 9))).all()
    assert set(np.flatnonzero((steps == 1).any(axis=0))) == {0, 1, 2}, "any drone can be absent"
    assert np.array_equal(steps, core.reset(600, np.random.default_rng(3)).fail_steps)
    assert "absent" not in PROFILES["failures"].to_dict(), "suites made before absent existed keep their fingerprint"
    config = FaultConfig(failures=1, absent=2)
    assert FaultConfig.from_dict(config.to_dict()) == config and config.to_dict()["absent"] == 2
    lone = core_with(small_dataset, n_agents=1, failures=1, absent=3).reset(50, np.random.default_rng(0)).fail_steps
    assert (lone == 0).all(), "a lone drone is never absent, nor struck by the failures absent makes room for"


def test_a_failed_drone_never_moves_again_and_shows_the_sentinel(small_dataset):
    core = core_with(small_dataset, n_agents=3, failures=1, failure_step_low=1, failure_step_high=20)
    rng = np.random.default_rng(1)
    state = core.reset(64, rng)
    fail = state.fail_steps.copy()
    frozen = {}
    for t in range(1, 60):
        before = state.positions.copy()
        core.step(state, rng.integers(6, size=(64, 3)), rng)
        failing_now = fail == t
        assert np.array_equal(state.positions[failing_now], before[failing_now]), "no move at the failure step"
        for (e, a), cell in frozen.items():
            assert np.array_equal(state.positions[e, a], cell)
        for e, a in zip(*np.nonzero(failing_now)):
            frozen[(e, a)] = state.positions[e, a].copy()
        assert np.array_equal(~state.alive, (fail > 0) & (fail <= t))
    obs = core.observation(state)
    per_agent = obs[:, : 3 * OBS_PER_AGENT].reshape(64, 3, OBS_PER_AGENT)
    dead = ~state.alive
    assert (per_agent[dead][:, 0] == FAILED_READING).all() and (per_agent[~dead][:, 0] >= 0).all()
    assert np.array_equal(per_agent[dead][:, 1:], state.positions[dead]), "a wreck stays visible at its cell"
    assert np.array_equal(obs[:, 12:15], state.alive.astype(float))


def test_a_failed_drone_finds_nothing(tiny_dataset):
    core = core_with(tiny_dataset, n_agents=1, failures=1)
    source = tiny_dataset.cells[0, 0]
    start = source - np.array([1, 0, 0]) if source[0] > 0 else source + np.array([1, 0, 0])
    move = FORWARD if source[0] > 0 else BACKWARD
    state = core.reset(1, np.random.default_rng(0), map_index=0, starts=start[None], fail_steps=np.array([[1]]))
    core.step(state, np.array([[move]]), np.random.default_rng(0))
    assert np.array_equal(state.positions[0, 0], start) and not state.found.any()


def test_battery_runs_out_exactly_at_its_budget(small_dataset):
    core = core_with(small_dataset, n_agents=2, battery_moves=5)
    rng = np.random.default_rng(0)
    state = core.reset(1, rng, map_index=0, starts=np.array([[3, 3, 3], [0, 0, 0]]))
    # drone 0 shuttles (every move changes its cell); drone 1 pushes against the grid edge (never moves)
    for t in range(1, 12):
        core.step(state, np.array([[FORWARD if t % 2 else BACKWARD, BACKWARD]]), rng)
        assert state.moves[0, 0] == min(t, 5) and state.moves[0, 1] == 0
        assert state.alive[0, 0] == (t < 5), f"after step {t}"
        assert state.alive[0, 1], "moves that stay put cost no battery"
    assert np.array_equal(state.positions[0, 0], [4, 3, 3]), "it stopped where its fifth move took it"


def test_collisions_are_counted_on_hand_built_moves(small_dataset):
    core = core_with(small_dataset, n_agents=3, battery_moves=10**6)  # faults on, nothing fails
    rng = np.random.default_rng(0)
    state = core.reset(1, rng, map_index=0, starts=np.array([[0, 2, 0], [2, 2, 0], [1, 3, 0]]))
    core.step(state, np.array([[FORWARD, BACKWARD, UP]]), rng)  # 0 and 1 meet in (1, 2, 0)
    assert state.collisions[0] == 1
    core.step(state, np.array([[UP, UP, DOWN]]), rng)  # 0 and 1 rise together; 2 comes down
    assert state.collisions[0] == 2
    core.step(state, np.array([[BACKWARD, DOWN, RIGHT]]), rng)  # 1 comes down, 2 moves over: they meet
    assert np.array_equal(state.positions[0, 1], [1, 2, 0]) and np.array_equal(state.positions[0, 2], [1, 2, 0])
    assert state.collisions[0] == 3
    flat = np.array([[5, 5, 5, 2], [1, 2, 3, 4]])
    assert collision_pairs(flat).tolist() == [3, 0]
    assert collision_pairs(flat, np.array([[False, False, True, True], [True] * 4])).tolist() == [2, 0], (
        "two wrecks in one cell do not collide"
    )


def test_collision_rules_forbid_and_penalise(small_dataset):
    starts = np.array([[0, 2, 0], [2, 2, 0]])
    forbid = core_with(small_dataset, n_agents=2, collision_rule="forbid")
    rng = np.random.default_rng(0)
    state = forbid.reset(1, rng, map_index=0, starts=starts)
    reward, _, _ = forbid.step(state, np.array([[FORWARD, BACKWARD]]), rng)
    assert np.array_equal(state.positions[0], starts), "both moves into the shared cell are undone"
    assert state.collisions[0] == 0 and reward[0] == -1.0 and state.moves.sum() == 0
    forbid.step(state, np.array([[FORWARD, FORWARD]]), rng)  # 1 moves away first, so 0 may follow
    assert np.array_equal(state.positions[0], [[1, 2, 0], [3, 2, 0]])
    penalise = core_with(small_dataset, n_agents=2, collision_rule="penalise", collision_penalty=2.5)
    state = penalise.reset(1, rng, map_index=0, starts=starts)
    reward, _, _ = penalise.step(state, np.array([[FORWARD, BACKWARD]]), rng)
    assert reward[0] == -1.0 - 2.5 and state.collisions[0] == 1


def test_dropouts_keep_the_last_message_and_count_its_age(small_dataset):
    core = core_with(small_dataset, n_agents=2, dropout_probability=0.5)
    rng = np.random.default_rng(0)
    state = core.reset(1, rng, map_index=0, starts=np.array([[0, 0, 0], [4, 4, 4]]))
    core.step(state, np.array([[FORWARD, FORWARD]]), rng, dropped=np.array([[True, False]]))
    core.step(state, np.array([[FORWARD, FORWARD]]), rng, dropped=np.array([[True, False]]))
    obs = core.observation(state)[0]
    assert obs[1:4].tolist() == [0, 0, 0] and obs[5:8].tolist() == [6, 4, 4]
    assert obs[10:12].tolist() == [2, 0], "ages: two steps for drone 0, current for drone 1"
    own = core.own_view(state, core.observation(state), 0)[0]
    assert own[1:4].tolist() == [2, 0, 0] and own[10] == 0, "a drone always knows its own cell"
    core.step(state, np.array([[FORWARD, FORWARD]]), rng, dropped=np.array([[False, False]]))
    assert core.observation(state)[0][1:4].tolist() == [3, 0, 0]
    drawn = core_with(small_dataset, n_agents=2, dropout_probability=0.3)
    state = drawn.reset(2000, rng)
    drawn.step(state, rng.integers(6, size=(2000, 2)), rng)
    assert abs((state.age > 0).mean() - 0.3) < 0.03


def test_an_obstacle_cell_is_never_entered(small_dataset):
    dataset = with_obstacles(small_dataset, [((3, 0, 0), (3, 6, 5)), ((0, 3, 0), (7, 3, 2))])
    core = PlumeCore(dataset, EnvConfig(n_agents=3))
    assert core.faulty and core.config.obs_size == 12, "no-fly cells alone add no observation entries"
    blocked = core.blocked
    rng = np.random.default_rng(0)
    state = core.reset(256, rng)
    rows, agents = np.arange(256)[:, None], np.arange(3)[None, :]
    assert not blocked[state.map_index[:, None], core.flat(state.positions)].any(), "no start in a blocked cell"
    refused = 0
    for _ in range(100):
        allowed = core.action_mask(state)
        actions = rng.integers(6, size=(256, 3))
        before = state.positions.copy()
        core.step(state, actions, rng)
        assert not blocked[state.map_index[:, None], core.flat(state.positions)].any()
        moved = (state.positions != before).any(axis=-1)
        assert np.array_equal(moved, allowed[rows, agents, actions]), "a move is legal exactly when it is made"
        refused += int((~allowed[rows, agents, actions] & core.inside[core.flat(before), actions]).sum())
        core.reset_where(state, state.found.all(axis=1), rng)
    assert refused > 100, "the walls were tried often (moves on the grid refused by no-fly cells)"
    with pytest.raises(PlumetraceError, match="blocked"):
        core.reset(1, rng, map_index=0, starts=np.array([[3, 0, 0]] * 3))


def test_scenario_file_obstacles(tmp_path):
    from plumetrace.scenarios.scenario_file import load_scenario

    path = tmp_path / "site.toml"
    path.write_text(
        "grid = [8, 8, 4]\n[[sources]]\nx = 1.0\ny = 4.0\nheight = 1.0\nemission_rate = 5.0\n"
        'wind_speed = 3.0\nstability = "C"\n[[obstacles]]\nmin = [4, 0, 0]\nmax = [4, 5, 3]\n'
    )
    dataset = load_scenario(path)
    assert dataset.blocked.shape == (1, 8, 8, 4) and dataset.blocked.sum() == 6 * 4
    assert dataset.blocked[0, 4, :6].all() and not dataset.blocked[0, 4, 6:].any()
    env = PlumeTraceEnv(scenario=path, n_agents=2, action_mask_in_info=True)
    check_env(env, skip_render_check=True)
    path.write_text(path.read_text().replace("max = [4, 5, 3]", "max = [4, 9, 3]"))
    with pytest.raises(PlumetraceError, match=r"obstacles\[0\]\.max"):
        load_scenario(path)


def test_dataset_files_round_trip_their_obstacles(small_dataset, tmp_path):
    from plumetrace.scenarios.dataset import load, save

    dataset = with_obstacles(small_dataset, [((2, 2, 2), (3, 3, 3))])
    back = load(save(dataset, tmp_path / "maps.npz"))
    assert np.array_equal(back.blocked, dataset.blocked) and back.checksum() == dataset.checksum()
    assert load(save(small_dataset, tmp_path / "plain.npz")).blocked is None
    assert dataset.checksum() != small_dataset.checksum()


FAULTY = [
    FaultConfig(failures=1, failure_step_high=15, dropout_probability=0.3, battery_moves=25),
    FaultConfig(failures=2, failure_step_high=6, collision_rule="forbid"),
]


@pytest.mark.parametrize("faults", FAULTY)
def test_shells_pass_their_api_checks_with_faults(small_dataset, faults):
    check_env(
        PlumeTraceEnv(dataset=small_dataset, n_agents=3, faults=faults, max_steps=60, action_mask_in_info=True),
        skip_render_check=True,
    )
    parallel_api_test(
        PlumeTraceParallelEnv(n_agents=3, dataset=small_dataset, faults=faults, max_steps=80), num_cycles=300
    )
    parallel_seed_test(lambda: PlumeTraceParallelEnv(n_agents=3, dataset=small_dataset, faults=faults, max_steps=80))
    api_test(plumetrace_v0.env(n_agents=3, dataset=small_dataset, faults=faults, max_cycles=80), num_cycles=300)
    vec = PlumeTraceVectorEnv(num_envs=8, n_agents=3, dataset=small_dataset, faults=faults, max_steps=60)
    obs, info = vec.reset(seed=0)
    assert obs.shape == (8, 18) and vec.single_observation_space.contains(obs[0]) and info["alive"].all()
    for _ in range(80):
        obs, *_, info = vec.step(vec.action_space.sample())
        assert all(vec.single_observation_space.contains(o) for o in obs)


def test_pettingzoo_failed_agent_leaves_agents(small_dataset):
    env = PlumeTraceParallelEnv(n_agents=3, dataset=small_dataset, faults=FaultConfig(failures=1), max_steps=100)
    env.reset(seed=0, options={"fail_steps": np.array([0, 4, 0])})
    for t in range(1, 6):
        obs, rewards, terms, truncs, infos = env.step({a: 0 for a in env.agents})
        if t < 4:
            assert env.agents == ["drone_0", "drone_1", "drone_2"]
        elif t == 4:
            assert terms["drone_1"] and not terms["drone_0"] and not infos["drone_1"]["alive"]
            assert env.agents == ["drone_0", "drone_2"]
        else:
            assert "drone_1" not in obs and env.agents == ["drone_0", "drone_2"]
    assert obs["drone_0"][4] == FAILED_READING and env.state()[-3:].tolist() == [1, 0, 1]


def test_gymnasium_ignores_a_failed_drones_actions(small_dataset):
    env = PlumeTraceEnv(n_agents=2, dataset=small_dataset, faults=FaultConfig(failures=1), max_steps=100)
    env.reset(seed=0, options={"starts": np.array([[1, 1, 1], [5, 5, 5]]), "fail_steps": np.array([3, 0])})
    for t in range(1, 8):
        obs, _, _, _, info = env.step(np.array([FORWARD, LEFT]))
        assert obs[1] == min(t, 2) + 1 and obs[6] == min(5 + t, 6), f"step {t}"
        assert info["alive"].tolist() == [t < 3, True]
