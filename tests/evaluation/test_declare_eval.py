"""Evaluating the declare task: the oracle knows the count (it declares the step after its last
find), classical searchers declare by coverage, and results carry the hidden-count KPIs."""

import numpy as np
import pytest

from plumetrace.evaluation.metrics import summarize
from plumetrace.evaluation.runner import make_suite_policy, run_suite
from plumetrace.evaluation.suite import load_suite, make_suite, save_suite
from plumetrace.policies.declaring import CoverageStop
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate


@pytest.fixture(scope="module")
def varying():
    return generate(GeneratorConfig(grid=GridConfig(8, 8, 4), n_maps=10, n_train=5, n_sources=1, max_sources=4, seed=1))


def test_suite_file_carries_the_task_and_paper_suites_are_unchanged(varying, tmp_path):
    paper = make_suite(varying, n_episodes=5, seed=0)
    hidden = make_suite(varying, n_episodes=5, seed=0, task="declare")
    assert np.array_equal(paper.starts, hidden.starts) and np.array_equal(paper.noise_seeds, hidden.noise_seeds)
    assert paper.fingerprint() != hidden.fingerprint()
    assert "task" not in paper._body()
    assert load_suite(save_suite(hidden, tmp_path / "h.json")).task == "declare"
    assert load_suite(save_suite(paper, tmp_path / "p.json")).fingerprint() == paper.fingerprint()


def test_oracle_declares_right_after_its_last_find(varying):
    suite = make_suite(varying, n_episodes=30, max_steps=200, seed=1, task="declare")
    results = run_suite(make_suite_policy("oracle", suite, varying), suite, varying, progress=False)
    assert results.declared.all() and results.success.all()
    assert np.array_equal(results.steps, results.oracle_steps + 1)
    assert np.array_equal(results.found, varying.source_counts[suite.map_ids])
    out = summarize(results)
    assert out["eval/premature_rate"] == 0.0 and out["eval/missed_mean"] == 0.0


def test_paper_task_on_varying_counts_counts_real_sources_only(varying):
    suite = make_suite(varying, n_episodes=30, max_steps=200, seed=1)
    results = run_suite(make_suite_policy("oracle", suite, varying), suite, varying, progress=False)
    assert results.declared is None and results.success.all()
    assert np.array_equal(results.steps, results.oracle_steps)
    assert np.array_equal(results.found, varying.source_counts[suite.map_ids])
    assert "eval/premature_rate" not in summarize(results)


def test_classical_searchers_declare_by_coverage(varying):
    suite = make_suite(varying, n_episodes=20, max_steps=400, seed=1, task="declare")
    policy = make_suite_policy("lawnmower", suite, varying, coverage=0.25)
    assert isinstance(policy, CoverageStop)
    results = run_suite(policy, suite, varying, progress=False)
    assert results.declared.all()
    assert (results.steps <= 0.25 * 256 + 5).all()  # two drones sweep about two new cells a step
    premature = (results.found < results.source_counts).mean()
    full = run_suite(make_suite_policy("lawnmower", suite, varying, coverage=1.0), suite, varying, progress=False)
    assert (full.found >= results.found).all()
    assert (full.found < full.source_counts).mean() <= premature


def test_a_declare_results_episodes_csv_has_declared_and_the_count(varying):
    from plumetrace.reports.tables import episodes_csv

    suite = make_suite(varying, n_episodes=6, max_steps=20, seed=2, task="declare")
    results = run_suite(make_suite_policy("lawnmower", suite, varying), suite, varying, progress=False)
    rows = [line.split(",") for line in episodes_csv(results).splitlines()]
    assert rows[0][-2:] == ["declared", "n_sources"]
    assert [int(r[-2]) for r in rows[1:]] == results.declared.astype(int).tolist()
    assert [int(r[-1]) for r in rows[1:]] == varying.source_counts[suite.map_ids].tolist()
    told = make_suite(varying, n_episodes=6, max_steps=20, seed=2)
    paper = episodes_csv(run_suite(make_suite_policy("lawnmower", told, varying), told, varying, progress=False))
    assert "declared" not in paper.splitlines()[0]
