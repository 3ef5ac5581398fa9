"""The planner's belief over the count (bayes.count) and its stopping rule in the declare task;
told the count (the paper's task on maps of varying count) it knows each map's own count."""

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.errors import PlumetraceError
from plumetrace.evaluation.metrics import summarize
from plumetrace.evaluation.runner import make_suite_policy, run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.policies.base import TaskInfo
from plumetrace.policies.bayes import BayesConfig, BayesPolicy, count
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate


@pytest.fixture(scope="module")
def varying():
    return generate(GeneratorConfig(grid=GridConfig(8, 8, 4), n_maps=10, n_train=5, n_sources=1, max_sources=3, seed=1))


def test_stop_risk_is_checked():
    assert BayesConfig().stop_risk == 0.003
    for bad in (0.0, 1.0, -0.1):
        with pytest.raises(PlumetraceError, match="stop_risk"):
            BayesConfig(stop_risk=bad)


def test_untouched_belief_leaves_all_the_mass_and_a_source_remains(varying):
    core = PlumeCore(varying, EnvConfig(task="declare"))
    policy = BayesPolicy(TaskInfo.from_core(core))
    state = policy.initial_state(3)
    score = np.zeros((3, policy.model.lattice.n_hyp), np.float32) + np.float32(np.log(6.9077554))
    assert np.allclose(count.log_mass_left(policy.model, score), 0.0, atol=1e-5)  # f = 1: nothing ruled out
    state.history.n_found[:] = [0, 1, 3]
    p = count.remain_probability(policy.model, state, np.arange(3), score)
    assert p[0] == 1.0  # nothing found yet: a source remains
    assert p[1] == pytest.approx(5 / 6)  # f = 1, one or two more: (C(2,1) + C(3,2)) / (1 + 2 + 3)
    assert p[2] == 0.0  # every slot found
    ruled_out = np.full_like(score, -40.0)
    assert count.remain_probability(policy.model, state, np.arange(3), ruled_out)[1] < 1e-10


@pytest.mark.parametrize("found", [1, 2])
def test_remain_probability_matches_the_count_of_source_sets(varying, found):
    """With r of the N cells open (every other cell ruled out) and k found, the exact posterior
    over the maps' sets of M distinct cells drawn uniformly (M uniform) weighs k + j sources by
    C(r, j) / C(N, k + j); the count belief must agree (its f**j alone is k + 1 times too small
    for one more)."""
    from math import comb

    core = PlumeCore(varying, EnvConfig(task="declare"))
    policy = BayesPolicy(TaskInfo.from_core(core))
    L = policy.model.lattice
    n_cells, open_cells, most = L.n_cells, 4, policy.model.n_src
    state = policy.initial_state(1)
    state.history.n_found[:] = found
    q_lo, q_hi = policy.model.config.belief.log_q_range
    score = np.full((1, L.n_classes, n_cells), -200.0, np.float32)
    score[:, :, :open_cells] = np.log(q_hi - q_lo)  # ratio 1: nothing rules these cells out
    p = count.remain_probability(policy.model, state, np.arange(1), score.reshape(1, -1))[0]
    weight = [comb(open_cells, j) / comb(n_cells, found + j) for j in range(most - found + 1)]
    assert p == pytest.approx(sum(weight[1:]) / sum(weight), rel=0.05)


def _run(dataset, task, n=24, **kw):
    suite = make_suite(dataset, n_episodes=n, max_steps=300, seed=2, task=task)
    policy = make_suite_policy("bayes", suite, dataset, **kw)
    return summarize(run_suite(policy, suite, dataset, progress=False))


def test_planner_declares_on_varying_counts_without_premature_stops(varying):
    out = _run(varying, "declare")
    assert out["eval/premature_rate"] == 0.0
    assert out["eval/success_rate"] >= 0.9
    told = _run(varying, "paper")
    assert told["eval/success_rate"] == 1.0
    assert told["eval/steps_mean"] < out["eval/declare_steps_mean"]  # the count costs steps
    risky = _run(varying, "declare", config=BayesConfig(stop_risk=0.5))
    assert risky["eval/declare_steps_mean"] < out["eval/declare_steps_mean"]


def test_told_planner_reads_the_count_and_the_hidden_one_does_not(varying):
    """Told (paper task), the padding slots found at the start are the count; in the declare
    task the planner's decisions do not change when the padding is hidden from its env_state."""
    rng = np.random.default_rng(0)
    paper = PlumeCore(varying, EnvConfig())
    told = BayesPolicy(TaskInfo.from_core(paper))
    st = paper.reset(4, rng, map_index=[0, 1, 2, 3])
    memory = told.initial_state(4)
    told.act(paper.observation(st), memory, np.ones(4, bool), st)
    assert np.array_equal(memory.belief.absent, varying.padding[:4].sum(axis=1))
    core = PlumeCore(varying, EnvConfig(task="declare"))
    st = core.reset(4, rng, map_index=[0, 1, 2, 3])
    plain = st.__class__(**{**st.__dict__, "found": st.found & ~varying.padding[:4]})
    a, b = BayesPolicy(TaskInfo.from_core(core)), BayesPolicy(TaskInfo.from_core(core))
    ma, mb = a.initial_state(4), b.initial_state(4)
    start = np.ones(4, bool)
    for _ in range(25):
        obs = core.observation(st)
        plain.found = st.found & ~varying.padding[:4]
        acts_a, ma = a.act(obs, ma, start, st)
        acts_b, mb = b.act(obs, mb, start, plain)
        assert np.array_equal(acts_a, acts_b)
        start = np.zeros(4, bool)
        core.step(st, acts_a, rng)
        plain.positions, plain.readings, plain.steps = st.positions, st.readings, st.steps
