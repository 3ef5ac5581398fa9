"""The oracle's plan: hand-checked small cases, brute force, and the env reproducing it."""

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.errors import PlumetraceError
from plumetrace.physics import Source
from plumetrace.policies.base import TaskInfo
from plumetrace.policies.oracle import OraclePolicy, brute_force_steps, oracle_steps, plan
from plumetrace.scenarios import GridConfig, from_sources

GRID = (16, 16, 16)


def steps(starts, cells, grid=GRID):
    return int(oracle_steps(np.array([starts]), np.array([cells]), grid)[0])


def test_one_agent_visits_sources_along_a_line():
    assert steps([[0, 0, 5]], [[3, 0, 5], [5, 0, 5]]) == 5
    # order matters: the far one first would cost 5 + 2
    assert steps([[4, 0, 5]], [[3, 0, 5], [9, 0, 5]]) == 1 + 6


def test_two_agents_split_the_sources():
    assert steps([[0, 5, 5], [15, 5, 5]], [[2, 5, 5], [13, 5, 5]]) == 2
    # both sources near agent 0: sending agent 1 to one of them is worse than agent 0 doing both
    assert steps([[0, 5, 5], [15, 15, 15]], [[1, 5, 5], [2, 5, 5]]) == 2


def test_start_on_a_source_costs_one_on_the_edge_and_two_inside():
    assert steps([[0, 3, 3]], [[0, 3, 3]]) == 1  # a move off the grid keeps it there, and counts
    assert steps([[5, 5, 5]], [[5, 5, 5]]) == 2  # step away and back


@pytest.mark.parametrize("n_agents,n_sources", [(1, 3), (2, 2), (3, 3), (2, 4)])
def test_dp_matches_brute_force(n_agents, n_sources):
    rng = np.random.default_rng(n_agents * 10 + n_sources)
    grid = (6, 6, 6)
    for _ in range(25):
        cells = np.stack(np.unravel_index(rng.choice(216, n_sources, replace=False), grid), -1)
        starts = rng.integers(0, 6, size=(n_agents, 3))
        assert steps(starts, cells, grid) == brute_force_steps(starts, cells, grid)


def test_plan_orders_cover_every_source_once():
    rng = np.random.default_rng(3)
    starts = rng.integers(0, 16, size=(50, 3, 3))
    cells = np.stack([np.stack(np.unravel_index(rng.choice(4096, 4, replace=False), GRID), -1) for _ in range(50)])
    _, orders = plan(starts, cells, GRID)
    for e in range(50):
        assert sorted(orders[e][orders[e] >= 0].tolist()) == [0, 1, 2, 3]


def test_oracle_policy_finds_all_sources_in_exactly_the_planned_steps():
    sources = [
        Source(x=2, y=3, height=4, emission_rate=10, wind_speed=4, stability="D"),
        Source(x=6, y=1, height=0, emission_rate=10, wind_speed=4, stability="C"),
        Source(x=7, y=7, height=7, emission_rate=10, wind_speed=4, stability="B"),
    ]
    dataset = from_sources(sources, GridConfig(8, 8, 8))
    core = PlumeCore(dataset, EnvConfig(n_agents=2, max_steps=200))
    rng = np.random.default_rng(0)
    starts = rng.integers(0, 8, size=(200, 2, 3))
    starts[0] = [[2, 3, 4], [0, 0, 0]]  # agent 0 starts on an interior source
    starts[1] = [[7, 7, 7], [7, 7, 7]]  # both agents on an edge source
    state = core.reset(200, rng, map_index=np.zeros(200, dtype=np.int64), starts=starts)
    policy = OraclePolicy(TaskInfo.from_core(core), rng, core=core)
    memory = policy.initial_state(200)
    expected = oracle_steps(starts, dataset.cells[np.zeros(200, dtype=np.int64)], (8, 8, 8))
    done_at = np.zeros(200, dtype=np.int64)
    start = np.ones(200, dtype=bool)
    for t in range(1, 60):
        actions, memory = policy.act(core.observation(state), memory, start, state)
        start[:] = False
        _, terminated, _ = core.step(state, actions, rng)
        done_at[(done_at == 0) & terminated] = t
    assert (done_at == expected).all()


def test_oracle_needs_the_core_and_refuses_too_many_sources():
    dataset = from_sources(
        [Source(x=1, y=1, height=1, emission_rate=1, wind_speed=2, stability="D")], GridConfig(4, 4, 4)
    )
    task = TaskInfo.from_core(PlumeCore(dataset))
    with pytest.raises(PlumetraceError):
        OraclePolicy(task, np.random.default_rng(0))
    with pytest.raises(PlumetraceError, match="at most"):
        oracle_steps(np.zeros((1, 1, 3), dtype=int), np.arange(33).reshape(1, 11, 3), (40, 40, 40))
