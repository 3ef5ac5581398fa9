"""How far the Bayesian planner's floor estimates lie from the realistic sensor's true floor
(``BayesConfig.floor_from_sources``).

    .venv/bin/python benchmarks/bayes_floor.py --suite real_tune.json --episodes 60

The realistic sensor reports 0 below a floor of 1e-3 of the map's largest concentration, which
the planner is not told. It has two estimates: the smallest positive reading so far (the floor
lies below it) and, once a source is confirmed with q pinned by readings, the sensor's share of
the confirmed sources' largest predicted concentration in the grid (``confirmed_floor``, computed
here whether or not the planner uses it: ``--off`` runs one that does not). Runs the suite's first
episodes through the planner and prints, over every joint step at which exactly one source is
found (the search for the second), each estimate minus the true log floor, in nats (mean,
median, 10th and 90th percentiles). Positive: the estimate lies above the floor, so a zero
bounds less than it could; negative: below, so a zero claims more than it says.
"""

from __future__ import annotations

import argparse

import numpy as np


def floor_gaps(policy, suite, dataset) -> tuple[np.ndarray, np.ndarray]:
    """(K, 2) log floor estimates minus the true log floor (smallest positive reading; the
    confirmed sources'), over the (episode, joint step) pairs with one source found and both
    estimates known, and the (K,) map ids of those pairs."""
    from plumetrace.evaluation.runner import run_suite
    from plumetrace.policies.bayes.evidence import confirmed_floor

    rel, q_min = policy.sensor.relative_floor, policy.config.belief.log_q_range[0]
    true_floor = np.log(policy.sensor.relative_floor * dataset.fields.reshape(len(dataset.fields), -1).max(axis=1))
    true_floor = true_floor[suite.map_ids]
    gaps, maps = [], []
    act = policy.act

    def watched_act(obs, state, start, env_state=None):
        actions, state = act(obs, state, start, env_state)
        rows = np.flatnonzero((env_state.found.sum(axis=1) == 1) & ~state.ended)
        bel = state.belief
        implied = confirmed_floor(policy.lattice, bel.conf_hyp[rows], bel.conf_lq[rows], rel, q_min)
        gaps.append(np.stack([state.history.floor_log[rows], implied], axis=1) - true_floor[rows, None])
        maps.append(suite.map_ids[rows])
        return actions, state

    policy.act = watched_act
    run_suite(policy, suite, dataset, batch_size=suite.n_episodes, progress=False, record_paths=True)  # rows stay put
    out, maps = np.concatenate(gaps), np.concatenate(maps)
    known = np.isfinite(out).all(axis=1)
    return out[known], maps[known]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", help="a suite file with the realistic sensor (default: the default suite, realistic)")
    p.add_argument("--dataset", help="the suite's map dataset file (default: the one the suite names)")
    p.add_argument("--episodes", type=int, default=60, help="the suite's first episodes (default 60)")
    p.add_argument(
        "--off",
        action="store_true",
        help="run the planner with floor_from_sources=False (its zeros use the smallest reading)",
    )
    args = p.parse_args()

    from bayes_eval import suite_and_dataset

    from plumetrace.evaluation.runner import suite_task
    from plumetrace.memory import tune_for_batches
    from plumetrace.policies.bayes import BayesConfig, BayesPolicy

    tune_for_batches()
    suite, dataset = suite_and_dataset(args.suite, args.dataset, args.episodes, sensor="realistic")
    n = suite.n_episodes
    config = BayesConfig(floor_from_sources=not args.off)
    policy = BayesPolicy(suite_task(suite, dataset), None, config=config, sensor=suite.sensor)
    if policy.sensor.relative_floor <= 0:
        p.error(f"the suite's sensor {suite.sensor!r} has no relative floor: use a realistic suite")
    gaps, maps = floor_gaps(policy, suite, dataset)
    print(f"{n} episodes, {len(gaps)} joint steps with one source found; estimate - true log floor, nats:")
    print("| estimate | mean | median | 10th percentile | 90th percentile |\n|---|---:|---:|---:|---:|")
    for k, name in enumerate(("smallest positive reading", "confirmed sources (floor_from_sources)")):
        g = gaps[:, k]
        print(
            f"| {name} | {g.mean():+.2f} | {np.median(g):+.2f} | {np.percentile(g, 10):+.2f} | "
            f"{np.percentile(g, 90):+.2f} |"
        )
    low = [(int(m), gaps[maps == m, 1].mean()) for m in np.unique(maps)]
    low = [f"{m} ({g:+.2f})" for m, g in low if g < -0.5]
    print(
        "maps where the confirmed sources' estimate lies more than 0.5 nats low on average "
        f"(the remaining source is the stronger one): {', '.join(low) or 'none'}"
    )


if __name__ == "__main__":
    main()
