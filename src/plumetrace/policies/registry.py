"""Policy names for the CLI and the runner: an explicit dict of factories.

    policy = make_policy("greedy", task, rng)

A factory is ``factory(task: TaskInfo, rng: np.random.Generator, **kwargs) -> Policy``. Other
areas add their searcher with one line (``POLICIES["bayes"] = ...``); learned policies load from a
checkpoint instead (plumetrace.learning.policy.load_policy).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from plumetrace.errors import check
from plumetrace.policies import classical, oracle
from plumetrace.policies.base import Policy, TaskInfo
from plumetrace.policies.bayes import BayesPolicy

Factory = Callable[..., Policy]

POLICIES: dict[str, Factory] = {
    "random": classical.RandomWalk,
    "lawnmower": classical.Lawnmower,
    "greedy": classical.GreedyClimber,
    "cast_surge": classical.CastAndSurge,
    "spiral_surge": classical.SpiralSurge,
    "oracle": oracle.OraclePolicy,
    "bayes": BayesPolicy,
}

PRIVILEGED = frozenset({"oracle"})
"""Policies that read the core's state (they need ``core=`` and are bounds, not searchers)."""


def make_policy(name: str, task: TaskInfo, rng: np.random.Generator, **kwargs) -> Policy:
    """The policy registered as ``name``, built for ``task``; unknown names list the allowed ones."""
    check(name in POLICIES, f"policy {name!r} is not one of {', '.join(sorted(POLICIES))}")
    return POLICIES[name](task, rng, **kwargs)
