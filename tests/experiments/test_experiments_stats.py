"""The interval arithmetic of the reproduced tables, on hand-made numbers, against scipy."""

import math

import numpy as np
import pytest
from scipy import stats

from plumetrace.experiments.stats import t_cdf, t_interval, t_quantile
from plumetrace.experiments.tables import learner_cell


@pytest.mark.parametrize("df", [1, 2, 3, 4, 7, 19, 120])
@pytest.mark.parametrize("p", [0.5, 0.6, 0.9, 0.975, 0.995, 0.025])
def test_t_quantile_matches_scipy(df, p):
    assert t_quantile(p, df) == pytest.approx(stats.t.ppf(p, df), rel=1e-9, abs=1e-12)
    assert t_cdf(stats.t.ppf(p, df), df) == pytest.approx(p, abs=1e-12)


@pytest.mark.parametrize(
    "values", [[0.61, 0.58, 0.64], [0.5, 0.7], [52.07, 59.12, 86.92, 84.80, 61.0], [-28.0, -35.5, -30.25, -29.0]]
)
def test_t_interval_matches_scipy(values):
    mean, low, high = t_interval(values)
    want = stats.t.interval(0.95, len(values) - 1, loc=np.mean(values), scale=stats.sem(values))
    assert mean == pytest.approx(np.mean(values))
    assert (low, high) == pytest.approx(want, rel=1e-9)


def test_t_interval_by_hand():
    # [1, 2, 3]: mean 2, s = 1, t(0.975, 2) = 4.302652729911275, half width 4.3027 / sqrt(3)
    mean, low, high = t_interval([1.0, 2.0, 3.0])
    half = 4.302652729911275 / math.sqrt(3)
    assert (mean, low, high) == pytest.approx((2.0, 2.0 - half, 2.0 + half), rel=1e-9)
    assert t_interval([4.0, 4.0, 4.0]) == (4.0, 4.0, 4.0)  # no spread, no width


def test_one_seed_has_no_interval_and_none_values_are_skipped():
    assert t_interval([0.7]) == (0.7, None, None)
    assert t_interval([0.7, None]) == (0.7, None, None)
    mean, low, high = t_interval([])
    assert math.isnan(mean) and low is None and high is None


def test_a_table_cell_shows_mean_interval_best_and_paper():
    trials = [{"seed": s, "eval/success_rate": v, "eval/steps_mean": 100.0 - s} for s, v in enumerate([0.5, 0.7, 0.6])]
    cell = learner_cell(trials, "eval/success_rate", "pct", {"success": 0.9597}, "success")
    low, high = stats.t.interval(0.95, 2, loc=0.6, scale=stats.sem([0.5, 0.7, 0.6]))
    assert cell == f"60.00% [{100 * low:.2f}, {100 * high:.2f}] · best 70.00% · paper 95.97%"
    # two seeds far apart: the t interval (t = 12.7) leaves 0-100 %, and the table clips it there
    wide = learner_cell(trials[:2], "eval/success_rate", "pct", None, None)
    assert wide == "60.00% [0.00, 100.00] · best 70.00%"
