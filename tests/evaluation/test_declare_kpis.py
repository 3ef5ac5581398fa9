"""The hidden-count KPIs (declare task): computed only for results that carry declarations,
and shown by compare only for such results."""

from types import SimpleNamespace

import numpy as np
import pytest

from plumetrace.evaluation.metrics import HIDDEN_KEYS, KEYS, summarize, wilson_interval
from plumetrace.reports.tables import compare_markdown, result_record


def results(declared=None, counts=None, found=(2, 1, 3, 0), steps=(10, 20, 30, 100), success=None):
    n = len(found)
    return SimpleNamespace(
        success=np.zeros(n, bool) if success is None else np.asarray(success),
        steps=np.asarray(steps),
        reward=np.zeros(n),
        found=np.asarray(found),
        visited_share=np.zeros(n),
        oracle_steps=np.full(n, 5),
        wall_s=1.0,
        declared=None if declared is None else np.asarray(declared),
        source_counts=None if counts is None else np.asarray(counts),
    )


def test_paper_results_have_no_hidden_kpis():
    out = summarize(results())
    assert set(out) == set(KEYS)
    assert not set(HIDDEN_KEYS) & set(out)


def test_hidden_kpis_count_misses_premature_and_undeclared():
    # episode 0: all 2 found, declared; 1: declared with 1 of 3 found (2 missed); 2: declared,
    # all 3 found; 3: never declared (cap)
    out = summarize(
        results(declared=[True, True, True, False], counts=[2, 3, 3, 1], success=[True, False, True, False])
    )
    assert set(HIDDEN_KEYS) <= set(out)
    assert out["eval/success_rate"] == pytest.approx(0.5)
    assert out["eval/declare_steps_mean"] == pytest.approx(20.0)
    assert out["eval/missed_mean"] == pytest.approx(2 / 3)
    assert out["eval/premature_rate"] == pytest.approx(0.25)
    assert (out["eval/premature_ci_low"], out["eval/premature_ci_high"]) == pytest.approx(wilson_interval(1, 4))
    assert out["eval/undeclared_rate"] == pytest.approx(0.25)


def test_none_declared_gives_no_step_or_miss_means():
    out = summarize(results(declared=[False] * 4, counts=[2, 1, 3, 1]))
    assert out["eval/declare_steps_mean"] is None and out["eval/missed_mean"] is None
    assert out["eval/premature_rate"] == 0.0 and out["eval/undeclared_rate"] == 1.0


def test_compare_shows_the_hidden_rows_only_for_declare_results():
    paper = result_record("greedy", summarize(results()), {"suite": "a"})
    hidden = result_record(
        "bayes", summarize(results(declared=[True, True, True, False], counts=[2, 3, 3, 1])), {"suite": "b"}
    )
    assert "Premature declarations" not in compare_markdown([paper])
    text = compare_markdown([paper, hidden])
    assert "Premature declarations" in text and "Steps to declaration" in text
    assert "25.00%" in text  # the premature and undeclared rates of the declare result


def test_protocol_line_names_the_declare_task():
    paper = result_record("greedy", summarize(results()), {"suite": "a", "n_sources": 2})
    hidden = result_record(
        "bayes",
        summarize(results(declared=[True] * 4, counts=[2, 1, 3, 1])),
        {"suite": "b", "n_sources": "1-4", "task": "declare"},
    )
    text = compare_markdown([paper, hidden])
    assert "M=1-4 sources" in text and "task declare (count hidden)" in text
    assert "task" not in compare_markdown([paper]).split("Suite")[1]
