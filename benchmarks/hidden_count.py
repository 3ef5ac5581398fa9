"""Benchmark of the hidden-count (declare) task: the Bayesian planner's trade-off between steps
to declaration and missed sources over its stopping risk, against the same planner told the
count on the same episodes, with the oracle and a classical searcher as rows.

    nice -n 10 .venv/bin/python benchmarks/hidden_count.py --episodes 200 --risks 0.1,0.05,0.02,0.01,0.005
    .venv/bin/python benchmarks/hidden_count.py --episodes 10000 --risks 0.01 --workers 16

Maps: the paper's generator with each map's count drawn from --sources (default 1-4; 40 maps,
seed 0, the test split). Suites: seed 1, N=2, cap 1000; the told and the hidden suite hold the
same episodes (maps, starts, noise seeds), the hidden one with task "declare". Prints one
Markdown row per run and writes them to --out as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--risks", default="0.1,0.05,0.02,0.01,0.005", help="BayesConfig.stop_risk values, comma-separated")
    p.add_argument("--sources", default="1-4", help="count range LO-HI of the maps")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--baselines", default="oracle,lawnmower,greedy", help="comma-separated others ('' for none)")
    p.add_argument("--out", default="benchmarks/results/hidden_count/results.json")
    args = p.parse_args()

    import numpy as np

    from plumetrace.evaluation.metrics import summarize
    from plumetrace.evaluation.runner import make_suite_policy, run_suite
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.policies.bayes import BayesConfig
    from plumetrace.reports.tables import machine
    from plumetrace.scenarios import GeneratorConfig, generate

    low, high = (int(v) for v in args.sources.split("-"))
    dataset = generate(GeneratorConfig(n_sources=low, max_sources=high if high > low else None, seed=0))
    common = dict(n_episodes=args.episodes, n_agents=args.agents, max_steps=args.max_steps, seed=1)
    told_suite = make_suite(dataset, **common)
    hidden_suite = make_suite(dataset, **common, task="declare")
    counts = dataset.source_counts[hidden_suite.map_ids]

    def run(name, suite, **kwargs):
        start = time.perf_counter()
        policy = make_suite_policy(name, suite, dataset, **kwargs)
        results = run_suite(policy, suite, dataset, progress=False, workers=args.workers)
        return results, summarize(results), time.perf_counter() - start

    told, told_kpis, told_wall = run("bayes", told_suite)
    rows = [
        {
            "policy": "bayes (told the count)",
            "risk": None,
            "success": told_kpis["eval/success_rate"],
            "steps_mean": told_kpis["eval/steps_mean"],
            "wall_s": told_wall,
        }
    ]
    print(
        "| policy | risk | success [95% CI] | premature [95% CI] | missed / declared | undeclared | "
        "steps to declaration | told steps, same episodes | wall s |"
    )
    print("|---|---:|---|---|---:|---:|---:|---:|---:|")
    print(
        f"| bayes, told | - | {100 * told_kpis['eval/success_rate']:.2f}% | - | - | - | - | "
        f"{told_kpis['eval/steps_mean']:.2f} | {told_wall:.0f} |"
    )
    runs = [("bayes", {"config": BayesConfig(stop_risk=float(r))}, float(r)) for r in args.risks.split(",") if r]
    runs += [(name, {}, None) for name in args.baselines.split(",") if name]
    for name, kwargs, risk in runs:
        results, k, wall = run(name, hidden_suite, **kwargs)
        declared = results.declared
        row = {
            "policy": name,
            "risk": risk,
            "success": k["eval/success_rate"],
            "success_ci": [k["eval/success_ci_low"], k["eval/success_ci_high"]],
            "premature": k["eval/premature_rate"],
            "premature_ci": [k["eval/premature_ci_low"], k["eval/premature_ci_high"]],
            "missed_mean": k["eval/missed_mean"],
            "undeclared": k["eval/undeclared_rate"],
            "declare_steps_mean": k["eval/declare_steps_mean"],
            "told_steps_same_episodes": float(told.steps[declared].mean()) if declared.any() else None,
            "steps_by_count": {int(c): float(results.steps[counts == c].mean()) for c in np.unique(counts)},
            "wall_s": wall,
        }
        rows.append(row)
        fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
        print(
            f"| {name} | {'-' if risk is None else f'{risk:g}'} | {100 * row['success']:.2f}% "
            f"[{100 * row['success_ci'][0]:.2f}, {100 * row['success_ci'][1]:.2f}] | "
            f"{100 * row['premature']:.2f}% [{100 * row['premature_ci'][0]:.2f}, {100 * row['premature_ci'][1]:.2f}] | "
            f"{fmt(row['missed_mean'])} | {100 * row['undeclared']:.2f}% | {fmt(row['declare_steps_mean'])} | "
            f"{fmt(row['told_steps_same_episodes'])} | {wall:.0f} |",
            flush=True,
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    record = {"args": vars(args), "machine": machine(), "suite": hidden_suite.fingerprint(), "rows": rows}
    out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"-> {out}")


if __name__ == "__main__":
    main()
