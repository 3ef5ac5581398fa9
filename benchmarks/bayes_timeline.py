"""When the Bayesian planner knows where each source is, and when it gets there (issue 11).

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


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", help="a suite file (default: the default suite, --agents 2)")
    p.add_argument("--dataset", help="the suite's map dataset file (default: the one the suite names)")
    p.add_argument("--episodes", type=int, default=300, help="the suite's first episodes (default 300)")
    p.add_argument("--known", type=float, nargs="+", default=[0.05, 0.3], help="probabilities (0.05 0.3)")
    args = p.parse_args()

    from bayes_eval import suite_head, visibility

    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.memory import tune_for_batches
    from plumetrace.policies.bayesian import BayesPolicy

    tune_for_batches()
    suite, dataset = suite_head(args.suite, args.dataset, args.episodes)
    n = suite.n_episodes
    policy = BayesPolicy(suite_task(suite, dataset), None, sensor=suite.sensor)
    L = policy.lattice
    cells = L.flat(dataset.cells[suite.map_ids])  # (E, M) the sources' cells, in the found set's order
    M, K = cells.shape[1], len(args.known)
    found_at = np.full((n, M), -1)
    known_at = np.full((K, n, M), -1)
    distance = np.full((K, n, M), -1)
    t = [0]
    act = policy.act

    def watched_act(obs, state, start, env_state=None):
        if start.all():
            t[0] = 0
        actions, state = act(obs, state, start, env_state)
        found = env_state.found
        found_at[found & (found_at < 0)] = t[0]
        rows = np.flatnonzero(~state.ended)
        if len(rows):
            p_main = policy.cell_posterior(state, rows)
            shadow = state.shadow
            p_next = None if shadow is None else policy.cell_posterior(shadow, rows)
            positions = obs[rows].reshape(len(rows), -1, 4)[:, :, 1:]
            for j in range(M):
                c = cells[rows, j]
                p = p_main[np.arange(len(rows)), c]
                if p_next is not None:  # the next-source belief, where the last plan used it
                    used = (shadow.conf_hyp[rows] >= 0).any(axis=1)
                    p = np.where(used, np.maximum(p, p_next[np.arange(len(rows)), c]), p)
                near = np.abs(positions - L.coords[c][:, None, :]).sum(-1).min(axis=1)
                for k, level in enumerate(args.known):
                    new = (p >= level) & (known_at[k, rows, j] < 0) & ~found[rows, j]
                    known_at[k, rows[new], j] = t[0]
                    distance[k, rows[new], j] = near[new]
        t[0] += 1
        return actions, state

    policy.act = watched_act
    res = run_suite(policy, suite, dataset, batch_size=n, progress=False, record_paths=True)  # rows stay put
    # a find in an episode's last step is seen by no later act (the batch stops when all have ended)
    found_at = np.where((found_at < 0) & res.success[:, None], res.steps[:, None], found_at)
    vis = visibility(dataset, suite.map_ids)
    order = np.argsort(found_at, axis=1)  # (E, M): the source found first, ..., last
    rr = np.arange(n)[:, None]
    print(f"{n} episodes, success {100 * res.success.mean():.1f} %; means over the successful ones, per visibility "
          "of the episode's least visible source")
    header = " | ".join(f"P >= {v:g} at (nearest drone)" for v in args.known)
    print(f"| episodes | source | {header} | found at |\n|---|---|" + "---|" * (K + 1))
    for v, name in enumerate(("visible", "faint", "hidden")):
        ok = (vis == v) & res.success
        if not ok.any():
            continue
        for rank, which in ((0, "first found"), (M - 1, "last found")):
            j = order[:, rank]
            found = found_at[rr[:, 0], j][ok]
            cols = []
            for k in range(K):
                at = known_at[k, rr[:, 0], j][ok]
                d = distance[k, rr[:, 0], j][ok]
                at = np.where(at < 0, found, at)  # never that likely before its find: known when found
                cols.append(f"{at.mean():.1f} ({d[d >= 0].mean():.1f})" if (d >= 0).any() else f"{at.mean():.1f}")
            print(f"| {name} ({ok.sum()}) | {which} | " + " | ".join(cols) + f" | {found.mean():.1f} |")


if __name__ == "__main__":
    main()
