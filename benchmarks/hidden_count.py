"""Benchmark of the hidden-count (declare) task: the Bayesian planner's trade-off between steps
to declaration and missed sources over its stopping risk, against the same planner told the
count on the same episodes, with the oracle and classical searchers as rows.

    nice -n 10 .venv/bin/python benchmarks/hidden_count.py --episodes 1000 --risks 0.01
    nice -n 10 .venv/bin/python benchmarks/hidden_count.py --episodes 300 --risks 0.1,0.03,0.01,0.003

Maps: the paper's generator with each map's count drawn from --sources (default 1-4; 40 maps,
--map-seed 0, wind --wind 0 degrees, the test split). Suite: the first --episodes of a
--suite-episodes (10,000) suite, --suite-seed 1, N=2, cap 1000; the told and the hidden suite
hold the same episodes (maps, starts, noise seeds), the hidden one with task "declare". Episodes
run in chunks of --chunk; after each chunk every run's result so far (the first K episodes) is
written to --out: <name>.json (for `plumetrace compare`), <name>_episodes.csv (declared and each
episode's count included) and summary.json (the Markdown table's rows), so a long run stopped
early leaves a whole result of what it ran.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np


def concat(parts):
    """One EpisodeResults of consecutive chunks of the same suite (arrays joined, walls summed)."""
    first = parts[0]
    joined = {}
    for f in fields(first):
        value = getattr(first, f.name)
        if isinstance(value, np.ndarray):
            joined[f.name] = np.concatenate([getattr(p, f.name) for p in parts])
    return replace(first, **joined, wall_s=sum(p.wall_s for p in parts), paths=None)


def row_of(name, risk, results, kpis, told, cpu_s):
    """The summary row of a declare-task run (``told``: the told planner on the same episodes)."""
    declared = results.declared
    counts = results.source_counts
    return {
        "policy": name,
        "risk": risk,
        "episodes": results.n_episodes,
        "success": kpis["eval/success_rate"],
        "success_ci": [kpis["eval/success_ci_low"], kpis["eval/success_ci_high"]],
        "premature": kpis["eval/premature_rate"],
        "premature_ci": [kpis["eval/premature_ci_low"], kpis["eval/premature_ci_high"]],
        "missed_mean": kpis["eval/missed_mean"],
        "undeclared": kpis["eval/undeclared_rate"],
        "declare_steps_mean": kpis["eval/declare_steps_mean"],
        "told_steps_same_episodes": float(told.steps[declared].mean()) if declared.any() else None,
        "steps_by_count": {int(c): float(results.steps[counts == c].mean()) for c in np.unique(counts)},
        "told_steps_by_count": {int(c): float(told.steps[counts == c].mean()) for c in np.unique(counts)},
        "cpu_s": cpu_s,
    }


def markdown(row) -> str:
    fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    pct = lambda v: f"{100 * v:.2f}%"  # noqa: E731
    ci = lambda c: f"[{100 * c[0]:.2f}, {100 * c[1]:.2f}]"  # noqa: E731
    risk = "-" if row["risk"] is None else f"{row['risk']:g}"
    return (
        f"| {row['policy']} | {risk} | {row['episodes']} | {pct(row['success'])} {ci(row['success_ci'])} | "
        f"{pct(row['premature'])} {ci(row['premature_ci'])} | {fmt(row['missed_mean'])} | "
        f"{pct(row['undeclared'])} | {fmt(row['declare_steps_mean'])} | {fmt(row['told_steps_same_episodes'])} |"
    )


HEADER = (
    "| policy | stop_risk | episodes | success [95% CI] | premature [95% CI] | missed / declared | undeclared | "
    "steps to declaration | told, same episodes |\n|---|---:|---:|---|---|---:|---:|---:|---:|"
)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=1000, help="episodes run (the suite's first)")
    p.add_argument("--suite-episodes", type=int, default=10000, help="size of the suite they are the first of")
    p.add_argument("--chunk", type=int, default=500, help="episodes per chunk (results written after each)")
    p.add_argument("--risks", default="0.01", help="BayesConfig.stop_risk values, comma-separated")
    p.add_argument("--sources", default="1-4", help="count range LO-HI of the maps")
    p.add_argument("--map-seed", type=int, default=0, help="seed of the generated maps (default 0)")
    p.add_argument("--wind", type=float, default=0.0, help="wind heading of the maps, degrees (default 0)")
    p.add_argument("--suite-seed", type=int, default=1, help="seed of the suite (default 1)")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--baselines", default="oracle,lawnmower,greedy", help="comma-separated others ('' for none)")
    p.add_argument("--out", default="benchmarks/results/hidden_count/run", help="FOLDER for the results")
    args = p.parse_args()

    from plumetrace.evaluation.metrics import summarize
    from plumetrace.evaluation.records import evaluation_record
    from plumetrace.evaluation.runner import make_suite_policy, run_suite
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.policies.bayes import BayesConfig
    from plumetrace.reports.tables import machine, write_result
    from plumetrace.scenarios import GeneratorConfig, generate

    low, high = (int(v) for v in args.sources.split("-"))
    most = high if high > low else None
    maps = GeneratorConfig(n_sources=low, max_sources=most, seed=args.map_seed, wind_direction=args.wind)
    dataset = generate(maps)
    label = f"generate(n_sources={low}, max_sources={high}, seed={args.map_seed}, wind_direction={args.wind:g})"
    common = dict(n_episodes=args.suite_episodes, n_agents=args.agents, max_steps=args.max_steps, seed=args.suite_seed)
    told_suite = make_suite(dataset, **common)
    hidden_suite = make_suite(dataset, **common, task="declare")
    runs = [("bayes-told", told_suite, {}, None)]
    runs += [
        (f"bayes-risk{r}", hidden_suite, {"config": BayesConfig(stop_risk=float(r))}, float(r))
        for r in args.risks.split(",")
        if r
    ]
    runs += [(name, hidden_suite, {}, None) for name in args.baselines.split(",") if name]
    parts = {name: [] for name, *_ in runs}
    cpu = dict.fromkeys(parts, 0.0)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    load_start = os.getloadavg()
    for start in range(0, args.episodes, args.chunk):
        keep = slice(start, min(start + args.chunk, args.episodes))
        for name, suite, kwargs, _ in runs:
            chunk = suite.select(keep)
            before = time.process_time()
            policy = make_suite_policy(name.split("-")[0], chunk, dataset, **kwargs)
            parts[name].append(run_suite(policy, chunk, dataset, progress=False, workers=args.workers, name=name))
            cpu[name] += time.process_time() - before
        done = suite.select(slice(0, keep.stop))
        told = concat(parts["bayes-told"])
        rows = [
            {
                "policy": "bayes-told",
                "episodes": told.n_episodes,
                "steps_mean": float(told.steps.mean()),
                "success": float(told.success.mean()),
                "cpu_s": cpu["bayes-told"],
            }
        ]
        for name, suite, _, risk in runs:
            results = concat(parts[name])
            write_result(
                out,
                evaluation_record(name, results, suite.select(slice(0, keep.stop)), dataset, label, "-"),
                episodes=results,
            )
            if name != "bayes-told":
                rows.append(row_of(name, risk, results, summarize(results), told, cpu[name]))
        steps = sum(int(r.steps.sum()) for name in parts if name.startswith("bayes") for r in parts[name])
        bayes_cpu = sum(v for name, v in cpu.items() if name.startswith("bayes"))
        record = {
            "args": vars(args),
            "machine": machine(),
            "loadavg_start": load_start,
            "loadavg_now": os.getloadavg(),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "suite": done.fingerprint(),
            "bayes_ms_per_episode_step": 1000 * bayes_cpu / max(steps, 1),
            "rows": rows,
        }
        (out / "summary.json").write_text(json.dumps(record, indent=1) + "\n")
        print(f"{keep.stop} episodes, told steps {told.steps.mean():.2f}, load {os.getloadavg()[0]:.2f}", flush=True)
    print(HEADER)
    for row in rows[1:]:
        print(markdown(row))
    print(f"-> {out}")


if __name__ == "__main__":
    main()
