"""The Bayesian planner under UAV faults (docs/faults.md): it folds, marks and credits only
current entries, never the failed-drone sentinel, gives goals only to live drones, and stays
bit-identical without faults."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plumetrace.envs.core import FIND_REWARD, MOVES
from plumetrace.envs.faults import FAILED_READING, FaultConfig
from plumetrace.evaluation.runner import make_suite_policy, run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.policies.base import TaskInfo, fault_view
from plumetrace.policies.bayes import BayesPolicy, evidence, goals
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate

PROFILES = ("none", "failures", "blackouts", "battery", "harsh")


@pytest.fixture(scope="module")
def dataset():
    return generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))


def _run(dataset, suite, **kw):
    return run_suite(make_suite_policy("bayes", suite, dataset), suite, dataset, progress=False, **kw)


def test_profile_none_and_inert_faults_play_the_fault_free_steps(dataset):
    suite = make_suite(dataset, n_episodes=24, n_agents=2, max_steps=300, seed=11)
    none = make_suite(dataset, n_episodes=24, n_agents=2, max_steps=300, seed=11, faults="none")
    inert = dataclasses.replace(
        suite,
        faults=FaultConfig(battery_moves=10**6),
        fault_profile="inert",
        fail_steps=np.zeros((24, 2), dtype=np.int64),
    )
    # no pinned step list: NumPy's exp/log differ in the last bits between SIMD levels (AVX2, AVX-512),
    # so the planner's exact paths depend on the CPU; what must hold everywhere is the parity below
    plain = _run(dataset, suite, record_paths=True)
    assert plain.found.any() and plain.steps.min() < 300
    for other in (none, inert):  # the fault path with faults that never trigger: the same moves
        got = _run(dataset, other, record_paths=True)
        assert np.array_equal(got.steps, plain.steps)
        assert all(np.array_equal(a, b) for a, b in zip(got.paths, plain.paths))


def _stats(st):
    return {f.name: getattr(st.belief.stats, f.name) for f in dataclasses.fields(st.belief.stats)}


def _counting(monkeypatch):
    calls = {"rebuild": 0, "bad_avail": 0, "nan": 0}
    rebuild, plan_goals, act = evidence.rebuild_row, goals.plan_goals, BayesPolicy.act
    alive_now = [None]

    def count_rebuild(*args):
        calls["rebuild"] += 1
        return rebuild(*args)

    def check_act(self, observation, state, episode_start, env_state=None, reward=None):
        alive_now[0] = fault_view(observation, self.model.n_agents)[0] if self.task.faults else None
        out = act(self, observation, state, episode_start, env_state, reward)
        calls["nan"] += int(any(np.isnan(v).any() for v in _stats(state).values()))
        return out

    def check_goals(m, bel, hist, probe_goal, rows, pos, score, cell_logp, best, avail, probe=True):
        if alive_now[0] is not None:
            calls["bad_avail"] += int((avail & ~alive_now[0][rows]).sum())
        goal, free, cand = plan_goals(m, bel, hist, probe_goal, rows, pos, score, cell_logp, best, avail, probe)
        if alive_now[0] is not None:
            calls["bad_avail"] += int((free & ~alive_now[0][rows]).sum())
        return goal, free, cand

    monkeypatch.setattr(evidence, "rebuild_row", count_rebuild)
    monkeypatch.setattr(BayesPolicy, "act", check_act)
    monkeypatch.setattr(goals, "plan_goals", check_goals)
    return calls


def test_failures_no_goal_for_a_failed_drone_and_no_rebuilds_from_the_sentinel(dataset, monkeypatch):
    calls = _counting(monkeypatch)
    early = FaultConfig(failures=1, failure_step_low=1, failure_step_high=10)
    suite = make_suite(dataset, n_episodes=24, n_agents=2, max_steps=300, seed=11, faults=early)
    failed = _run(dataset, suite)
    rebuilds_failed = calls["rebuild"]
    assert calls["bad_avail"] == 0 and calls["nan"] == 0
    calls["rebuild"] = 0
    plain = _run(dataset, make_suite(dataset, n_episodes=24, n_agents=2, max_steps=300, seed=11))
    # the failed drone's sentinel must not force rebuilds: about as many as without failures
    assert rebuilds_failed <= 2 * calls["rebuild"] + 10
    assert rebuilds_failed < 0.2 * failed.steps.sum()
    assert failed.success.mean() >= 0.95 and plain.success.all()


def _task(n_agents=1, n_sources=1):
    return TaskInfo(
        grid_shape=(8, 8, 8),
        cell_size=1.0,
        n_agents=n_agents,
        n_sources=n_sources,
        wind_direction=0.0,
        scheme="briggs_rural",
        max_steps=300,
        observe_found_count=False,
        faults=True,
    )


def _obs(entries, alive, ages):
    return np.array([[v for e in entries for v in e] + list(alive) + list(ages)], dtype=np.float64)


def test_a_stale_reading_is_not_folded_again_and_the_sentinel_never():
    policy = BayesPolicy(_task())
    st = policy.initial_state(1)
    _, st = policy.act(_obs([(0.0, 4, 4, 2)], [1], [0]), st, np.array([True]))
    _, st = policy.act(_obs([(0.02, 5, 4, 2)], [1], [0]), st, np.array([False]))
    snap = {f: v.copy() for f, v in _stats(st).items()}
    n_pos = int(st.belief.n_pos[0])
    for age in (1, 2, 3):  # the same message repeated while the radio is out
        _, st = policy.act(_obs([(0.02, 5, 4, 2)], [1], [age]), st, np.array([False]))
    for f, v in snap.items():
        assert np.array_equal(_stats(st)[f], v), f
    assert int(st.belief.n_pos[0]) == n_pos
    assert np.count_nonzero(~np.isnan(st.history.y[0, : st.history.length[0]])) == 2  # two delivered readings
    assert st.visited[0].sum() == 1  # the start cell is not visited (no move)
    _, st = policy.act(_obs([(FAILED_READING, 5, 4, 2)], [0], [0]), st, np.array([False]))
    for f, v in snap.items():
        assert np.array_equal(_stats(st)[f], v), f


def test_a_find_goes_to_a_drone_that_moved_never_to_one_failing_in_the_step():
    policy = BayesPolicy(_task(n_agents=2, n_sources=2))
    st = policy.initial_state(1)
    _, st = policy.act(_obs([(0.0, 1, 1, 1), (0.0, 6, 6, 2)], [1, 1], [0, 0]), st, np.array([True]), reward=np.zeros(1))
    # drone 0 fails in this step (sentinel at its cell); drone 1 reports; the reward tells one find
    _, st = policy.act(
        _obs([(FAILED_READING, 1, 1, 2), (0.5, 6, 5, 2)], [0, 1], [0, 0]),
        st,
        np.array([False]),
        reward=np.array([FIND_REWARD]),
    )
    assert st.finds.src_cell[0].tolist() == [int(np.ravel_multi_index((6, 5, 2), (8, 8, 8))), -1]


def test_a_find_while_the_finders_message_is_lost_goes_to_its_reckoned_cell():
    policy = BayesPolicy(_task(n_agents=2, n_sources=2))
    st = policy.initial_state(1)
    acts, st = policy.act(
        _obs([(0.0, 1, 1, 1), (0.0, 6, 6, 2)], [1, 1], [0, 0]), st, np.array([True]), reward=np.zeros(1)
    )
    ahead = np.clip(np.array([1, 1, 1]) + MOVES[acts[0, 0]], 0, 7)  # where drone 0's command took it
    assert st.swarm.finder[0].all()
    # drone 0's message is lost; its entry repeats its start cell; drone 1 reports a zero
    _, st = policy.act(
        _obs([(0.0, 1, 1, 1), (0.0, 6, 5, 2)], [1, 1], [1, 0]), st, np.array([False]), reward=np.array([FIND_REWARD])
    )
    assert st.swarm.finder[0].all()  # both drones moved in the step: either may have found it
    assert st.finds.src_cell[0, 0] in (
        int(np.ravel_multi_index(tuple(ahead), (8, 8, 8))),
        int(np.ravel_multi_index((6, 5, 2), (8, 8, 8))),
    )
    assert st.finds.src_cell[0, 0] != int(np.ravel_multi_index((1, 1, 1), (8, 8, 8)))  # not the stale cell


@pytest.mark.parametrize("profile", PROFILES)
def test_the_planner_finishes_a_small_suite_under_every_profile(dataset, profile):
    suite = make_suite(dataset, n_episodes=16, n_agents=2, max_steps=300, seed=12, faults=profile)
    results = _run(dataset, suite)
    assert results.success.mean() >= 0.9, results.success.mean()
