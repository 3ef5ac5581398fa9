"""The KPIs of the evaluation protocol, under stable namespaced keys.

    summarize(results) -> {"eval/success_rate": 0.93, "eval/success_ci_low": ..., ...}

- success rate with its 95% Wilson score interval;
- mean steps over all episodes (failures counted at the cap) and over successful ones only
  (the paper's random-walk row fits the latter, see docs/evaluation.md);
- mean reward (return), mean sources found, mean share of grid cells visited;
- steps relative to the oracle lower bound: mean steps / mean oracle steps over all episodes,
  and the same over successful episodes only;
- episodes per second of wall time;
- fault KPIs (docs/faults.md): colliding drone pairs per episode (summed over steps), moves per
  episode of all drones together (the energy spent) and drones alive at the end.
- hidden-count KPIs (docs/hidden-count.md), only for results of the declare task (results
  that carry ``declared``): success there is every source found *and* the search declared;
  mean steps to declaration (over declared episodes), sources missed at declaration (mean
  over declared episodes), the premature-declaration rate (declared with a source left, over
  all episodes) with its Wilson interval, and the undeclared rate (ended at the cap).
Values with no episodes to average (e.g. steps over successes when none succeeded) are None.
"""

from __future__ import annotations

import math

import numpy as np

Z95 = 1.959963984540054  # two-sided 95% normal quantile

KEYS = (
    "eval/episodes",
    "eval/success_rate",
    "eval/success_ci_low",
    "eval/success_ci_high",
    "eval/steps_mean",
    "eval/steps_success_mean",
    "eval/reward_mean",
    "eval/found_mean",
    "eval/visited_share",
    "eval/oracle_steps_mean",
    "eval/oracle_ratio",
    "eval/oracle_ratio_success",
    "eval/episodes_per_s",
    "eval/wall_s",
    "eval/collisions_mean",
    "eval/moves_mean",
    "eval/alive_mean",
)
"""Every key summarize() returns, in display order (plus ``HIDDEN_KEYS`` for the declare task)."""

HIDDEN_KEYS = (
    "eval/declare_steps_mean",
    "eval/missed_mean",
    "eval/premature_rate",
    "eval/premature_ci_low",
    "eval/premature_ci_high",
    "eval/undeclared_rate",
)
"""The hidden-count KPIs summarize() adds for results of the declare task."""


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (n > 0)."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(results, oracle_steps: np.ndarray | None = None) -> dict:
    """KPIs of an EpisodeResults; ``oracle_steps`` overrides the bound stored in the results."""
    success = np.asarray(results.success, dtype=bool)
    steps = np.asarray(results.steps, dtype=np.float64)
    bound = np.asarray(results.oracle_steps if oracle_steps is None else oracle_steps, dtype=np.float64)
    n = int(success.shape[0])
    k = int(success.sum())
    low, high = wilson_interval(k, n)
    wall = float(results.wall_s)
    out = {
        "eval/episodes": n,
        "eval/success_rate": k / n if n else None,
        "eval/success_ci_low": low if n else None,
        "eval/success_ci_high": high if n else None,
        "eval/steps_mean": _mean(steps),
        "eval/steps_success_mean": _mean(steps[success]),
        "eval/reward_mean": _mean(np.asarray(results.reward, dtype=np.float64)),
        "eval/found_mean": _mean(np.asarray(results.found, dtype=np.float64)),
        "eval/visited_share": _mean(np.asarray(results.visited_share, dtype=np.float64)),
        "eval/oracle_steps_mean": _mean(bound),
        "eval/oracle_ratio": _ratio(steps, bound),
        "eval/oracle_ratio_success": _ratio(steps[success], bound[success]),
        "eval/episodes_per_s": n / wall if wall > 0 else None,
        "eval/wall_s": wall,
        "eval/collisions_mean": _optional_mean(results, "collisions"),
        "eval/moves_mean": _optional_mean(results, "moves"),
        "eval/alive_mean": _optional_mean(results, "alive"),
    }
    if getattr(results, "declared", None) is not None:
        out.update(hidden_count_kpis(results))
    return out


def hidden_count_kpis(results) -> dict:
    """The ``HIDDEN_KEYS`` of a declare-task run: ``results.declared`` (bool per episode),
    ``results.source_counts`` (each episode's true count) and ``results.found``."""
    declared = np.asarray(results.declared, dtype=bool)
    missed = np.asarray(results.source_counts, dtype=np.int64) - np.asarray(results.found, dtype=np.int64)
    n = int(declared.shape[0])
    premature = declared & (missed > 0)
    low, high = wilson_interval(int(premature.sum()), n)
    return {
        "eval/declare_steps_mean": _mean(np.asarray(results.steps, dtype=np.float64)[declared]),
        "eval/missed_mean": _mean(missed[declared].astype(np.float64)),
        "eval/premature_rate": float(premature.mean()) if n else None,
        "eval/premature_ci_low": low if n else None,
        "eval/premature_ci_high": high if n else None,
        "eval/undeclared_rate": float((~declared).mean()) if n else None,
    }


def _optional_mean(results, name: str):
    """Mean of a per-episode array the results may lack (older results have no fault KPIs)."""
    values = getattr(results, name, None)
    return None if values is None else _mean(np.asarray(values, dtype=np.float64))


def _mean(x: np.ndarray):
    return float(x.mean()) if x.size else None


def _ratio(steps: np.ndarray, bound: np.ndarray):
    return float(steps.mean() / bound.mean()) if steps.size and bound.mean() > 0 else None
