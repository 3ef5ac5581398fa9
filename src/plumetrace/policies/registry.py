"""Policy names for the CLI and the runner: an explicit dict of factories.

    policy = make_policy("greedy", task, rng)

A factory is ``factory(task: TaskInfo, rng: np.random.Generator, **kwargs) -> Policy``. The
Bayesian planner's factory imports it on first use: its kernels are compiled with numba, which a
command that only lists the names (``--help``) should not load. Learned policies load from a model
file instead (plumetrace.learning.policy.load_policy).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from plumetrace.errors import check
from plumetrace.policies import classical, oracle
from plumetrace.policies.base import Policy, TaskInfo

Factory = Callable[..., Policy]


def bayes_policy(task: TaskInfo, rng: np.random.Generator, **kwargs) -> Policy:
    """The Bayesian planner (plumetrace.policies.bayes.BayesPolicy)."""
    from plumetrace.policies.bayes import BayesPolicy

    return BayesPolicy(task, rng, **kwargs)


POLICIES: dict[str, Factory] = {
    "random": classical.RandomWalk,
    "lawnmower": classical.Lawnmower,
    "greedy": classical.GreedyClimber,
    "cast_surge": classical.CastAndSurge,
    "spiral_surge": classical.SpiralSurge,
    "oracle": oracle.OraclePolicy,
    "bayes": bayes_policy,
}

PRIVILEGED = frozenset({"oracle"})
"""Policies that read the core's state (they need ``core=`` and are bounds, not searchers)."""


COUNT_AWARE = frozenset({"oracle", "bayes"})
"""Policies with their own end in the declare task (the oracle knows the count; the planner infers
it); the others get the coverage rule of ``policies.declaring``."""


def make_policy(name: str, task: TaskInfo, rng: np.random.Generator, **kwargs) -> Policy:
    """The policy registered as ``name``, built for ``task``; unknown names list the allowed ones.
    In the declare task (``task.declare``) a searcher without its own end declares by coverage
    (``coverage=`` sets the share; policies.declaring)."""
    check(name in POLICIES, f"policy {name!r} is not one of {', '.join(sorted(POLICIES))}")
    coverage = kwargs.pop("coverage", None)
    policy = POLICIES[name](task, rng, **kwargs)
    if getattr(task, "declare", False) and name not in COUNT_AWARE:
        from plumetrace.policies.declaring import DEFAULT_COVERAGE, CoverageStop

        return CoverageStop(policy, task, DEFAULT_COVERAGE if coverage is None else coverage)
    return policy
