"""How fast zero readings shrink the Bayesian planner's hypothesis support.

    .venv/bin/python benchmarks/bayes_support.py --episodes 30 --steps 40

Runs the first episodes of the default test suite (seed 0, N = 2, paper sensor) through the
planner and prints, every 5 joint steps, the share of the 24,576 (class, cell) hypotheses that
are still possible: not on a visited cell, and not ruled out by zero readings (their tightest
bound leaves no q in the prior's range: zb1 + log q_min > 0). Mean and maximum over episodes:
a batch can only shrink to its largest row.

The last column is the spread of the belief itself: the number of cells that hold 90 % of the
posterior mass of the next unfound source (the smallest such set; mean over the episodes with
a source found and another still to find, their number in brackets). It stays in the thousands
after the first find, because a weak source can hide under
the first source's plume: a reading there shows it only where it adds a clear share.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--steps", type=int, default=40)
    args = p.parse_args()

    from plumetrace.evaluation.runner import suite_core
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.policies.base import TaskInfo
    from plumetrace.policies.bayes import BayesPolicy
    from plumetrace.scenarios import default_dataset

    dataset = default_dataset()
    suite = make_suite(dataset, n_episodes=args.episodes)
    core = suite_core(suite, dataset)
    policy = BayesPolicy(TaskInfo.from_core(core))
    rng = np.random.default_rng(0)
    state = core.reset(args.episodes, rng, map_index=suite.map_ids, starts=suite.starts)
    memory, start = policy.initial_state(args.episodes), np.ones(args.episodes, bool)
    q_min = policy.config.belief.log_q_range[0]
    print(
        "| joint step | possible hypotheses, mean | max over episodes | sources found (mean) | "
        "cells with 90 % of the next source's belief (episodes) |"
    )
    print("|---:|---:|---:|---:|---:|")
    for t in range(1, args.steps + 1):
        actions, memory = policy.act(core.observation(state), memory, start, state)
        start[:] = False
        core.step(state, actions, rng)
        if t % 5 == 0:
            ruled_out = memory.belief.stats.zb1 + q_min > 0
            visited = np.tile(memory.visited, policy.lattice.n_classes)
            possible = (~(ruled_out | visited)).mean(axis=1)
            n_found = state.found.sum(axis=1)
            searching = np.flatnonzero((n_found >= 1) & (n_found < dataset.n_sources))
            spread = (
                f"{credible_cells(policy.cell_posterior(memory, searching), 0.9).mean():.0f} ({len(searching)})"
                if len(searching)
                else "-"
            )
            print(f"| {t} | {possible.mean():.1%} | {possible.max():.1%} | {n_found.mean():.2f} | {spread} |")


def credible_cells(posterior: np.ndarray, mass: float) -> np.ndarray:
    """(R,) the number of cells in the smallest set holding ``mass`` of each row's posterior
    (R, n_cells)."""
    top = -np.sort(-posterior, axis=1)
    return (np.cumsum(top, axis=1) < mass * posterior.sum(axis=1, keepdims=True)).sum(axis=1) + 1


if __name__ == "__main__":
    main()
