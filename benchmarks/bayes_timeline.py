"""When the Bayesian planner knows where each source is, and when it gets there.

    .venv/bin/python benchmarks/bayes_timeline.py --suite tune300.json
    .venv/bin/python benchmarks/bayes_timeline.py --episodes 300           # the default suite's first 300

Per episode and source: the joint step at which the belief first gives the source's cell a
probability >= ``--known`` (0.05 and 0.3 by default; the main belief or, while it is in use, the
next-source belief given the best cell's hypothesis), the distance of the nearest drone then,
and the step of its find. Printed per plume visibility (benchmarks/bayes_eval.py's classes) for
the source found first and the one found last, over the successful episodes. The gap between
"known" and "found" is travel; the time before "known" is search. Slower than bayes_eval.py
(the cell posterior of every running episode is computed again each step).
"""

from __future__ import annotations

import argparse

import numpy as np


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", help="a suite file (default: the default suite, --agents 2)")
    p.add_argument("--dataset", help="the suite's map dataset file (default: the one the suite names)")
    p.add_argument("--episodes", type=int, default=300, help="the suite's first episodes (default 300)")
    p.add_argument("--known", type=float, nargs="+", default=[0.05, 0.3], help="probabilities (0.05 0.3)")
    return p.parse_args()


class Watch:
    """Per episode and source: the step of its find, and for every level of ``known`` the step at
    which the belief first gave its cell that probability and the nearest drone's distance then.
    Wraps ``policy.act``; rows must stay put (one batch)."""

    def __init__(self, policy, source_cells: np.ndarray, known: list[float]):
        n, M, K = source_cells.shape[0], source_cells.shape[1], len(known)
        self.policy, self.cells, self.known = policy, source_cells, known
        self.found_at = np.full((n, M), -1)
        self.known_at = np.full((K, n, M), -1)
        self.distance = np.full((K, n, M), -1)
        self.t = 0
        self.act = policy.act
        policy.act = self.watched_act

    def watched_act(self, obs, state, start, env_state=None):
        if start.all():
            self.t = 0
        actions, state = self.act(obs, state, start, env_state)
        found = env_state.found
        self.found_at[found & (self.found_at < 0)] = self.t
        rows = np.flatnonzero(~state.ended)
        if len(rows):
            self.record(state, rows, obs[rows].reshape(len(rows), -1, 4)[:, :, 1:], found)
        self.t += 1
        return actions, state

    def record(self, state, rows, positions, found) -> None:
        """The levels the rows' source cells reach this step (the main belief or, where the last
        plan used it, the next-source belief)."""
        policy, L = self.policy, self.policy.lattice
        p_main = policy.cell_posterior(state, rows)
        shadow = state.shadow
        p_next = None if shadow is None else policy.cell_posterior(state, rows, belief=shadow)
        k_rows = np.arange(len(rows))
        for j in range(self.cells.shape[1]):
            c = self.cells[rows, j]
            p = p_main[k_rows, c]
            if p_next is not None:
                used = (shadow.conf_hyp[rows] >= 0).any(axis=1)
                p = np.where(used, np.maximum(p, p_next[k_rows, c]), p)
            near = np.abs(positions - L.coords[c][:, None, :]).sum(-1).min(axis=1)
            for k, level in enumerate(self.known):
                new = (p >= level) & (self.known_at[k, rows, j] < 0) & ~found[rows, j]
                self.known_at[k, rows[new], j] = self.t
                self.distance[k, rows[new], j] = near[new]


def print_table(watch: Watch, res, vis: np.ndarray) -> None:
    """Means over the successful episodes per visibility, for the source found first and last."""
    n, M = watch.found_at.shape
    # a find in an episode's last step is seen by no later act (the batch stops when all have ended)
    found_at = np.where((watch.found_at < 0) & res.success[:, None], res.steps[:, None], watch.found_at)
    order = np.argsort(found_at, axis=1)  # (E, M): the source found first, ..., last
    rr = np.arange(n)
    print(
        f"{n} episodes, success {100 * res.success.mean():.1f} %; means over the successful ones, per visibility "
        "of the episode's least visible source"
    )
    header = " | ".join(f"P >= {v:g} at (nearest drone)" for v in watch.known)
    print(f"| episodes | source | {header} | found at |\n|---|---|" + "---|" * (len(watch.known) + 1))
    for v, name in enumerate(("visible", "faint", "hidden")):
        ok = (vis == v) & res.success
        if not ok.any():
            continue
        for rank, which in ((0, "first found"), (M - 1, "last found")):
            j = order[:, rank]
            found = found_at[rr, j][ok]
            cols = []
            for k in range(len(watch.known)):
                at = watch.known_at[k, rr, j][ok]
                d = watch.distance[k, rr, j][ok]
                at = np.where(at < 0, found, at)  # never that likely before its find: known when found
                cols.append(f"{at.mean():.1f} ({d[d >= 0].mean():.1f})" if (d >= 0).any() else f"{at.mean():.1f}")
            print(f"| {name} ({ok.sum()}) | {which} | " + " | ".join(cols) + f" | {found.mean():.1f} |")


def main() -> None:
    args = parse_args()

    from bayes_eval import suite_and_dataset, visibility

    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.memory import tune_for_batches
    from plumetrace.policies.bayes import BayesPolicy

    tune_for_batches()
    suite, dataset = suite_and_dataset(args.suite, args.dataset, args.episodes)
    policy = BayesPolicy(suite_task(suite, dataset), None, sensor=suite.sensor)
    # the sources' cells, in the found set's order
    watch = Watch(policy, policy.lattice.flat(dataset.cells[suite.map_ids]), args.known)
    res = run_suite(policy, suite, dataset, batch_size=suite.n_episodes, progress=False, record_paths=True)
    print_table(watch, res, visibility(dataset, suite.map_ids))


if __name__ == "__main__":
    main()
