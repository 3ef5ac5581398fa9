"""Searchers behind one protocol: classical, Bayesian and learned."""

from plumetrace.policies.base import Policy, TaskInfo, split_observation

__all__ = ["Policy", "TaskInfo", "split_observation"]
