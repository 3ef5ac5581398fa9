"""KPI arithmetic, including the Wilson interval against published values."""

import numpy as np
import pytest

from plumetrace.evaluation.metrics import KEYS, summarize, wilson_interval
from plumetrace.evaluation.runner import EpisodeResults


@pytest.mark.parametrize(
    "k,n,low,high",
    [
        (5, 10, 0.2366, 0.7634),  # Wilson (1927) / Newcombe (1998) worked values
        (0, 10, 0.0, 0.2775),
        (81, 263, 0.2553, 0.3662),  # Newcombe (1998), Table I example 81/263
        (10, 10, 0.7225, 1.0),
    ],
)
def test_wilson_interval_matches_published_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=1e-4) and hi == pytest.approx(high, abs=1e-4)


def _results(success, steps, oracle, reward=None, found=None, visited=None, wall=2.0):
    n = len(success)
    return EpisodeResults(
        policy="p",
        suite="s",
        n_agents=2,
        n_sources=2,
        n_cells=100,
        max_steps=10,
        map_ids=np.zeros(n, dtype=np.int64),
        success=np.array(success, dtype=bool),
        steps=np.array(steps),
        reward=np.array(reward if reward is not None else [0.0] * n),
        found=np.array(found if found is not None else [2] * n),
        visited_share=np.array(visited if visited is not None else [0.1] * n),
        oracle_steps=np.array(oracle),
        wall_s=wall,
    )


def test_summary_arithmetic():
    r = _results(
        [True, True, False, False],
        [4, 6, 10, 10],
        [2, 3, 5, 5],
        reward=[16, 14, -10, -10],
        found=[2, 2, 1, 0],
        visited=[0.1, 0.2, 0.3, 0.4],
    )
    m = summarize(r)
    assert list(m) == list(KEYS)
    assert m["eval/episodes"] == 4 and m["eval/success_rate"] == 0.5
    assert (m["eval/success_ci_low"], m["eval/success_ci_high"]) == pytest.approx(wilson_interval(2, 4))
    assert m["eval/steps_mean"] == 7.5  # failures at the cap
    assert m["eval/steps_success_mean"] == 5.0
    assert m["eval/reward_mean"] == 2.5 and m["eval/found_mean"] == 1.25
    assert m["eval/visited_share"] == pytest.approx(0.25)
    assert m["eval/oracle_steps_mean"] == 3.75
    assert m["eval/oracle_ratio"] == pytest.approx(7.5 / 3.75)
    assert m["eval/oracle_ratio_success"] == pytest.approx(5.0 / 2.5)
    assert m["eval/episodes_per_s"] == 2.0


def test_no_success_gives_none_not_nan():
    m = summarize(_results([False, False], [10, 10], [3, 3]))
    assert m["eval/success_rate"] == 0.0 and m["eval/success_ci_low"] == 0.0
    assert m["eval/steps_success_mean"] is None and m["eval/oracle_ratio_success"] is None
    override = summarize(_results([False, False], [10, 10], [3, 3]), oracle_steps=np.array([5, 5]))
    assert override["eval/oracle_ratio"] == 2.0
