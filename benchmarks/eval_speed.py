"""Evaluation speed: every classical searcher (and the oracle) on the default 10,000-episode
suite (paper dataset, test split, N=2, cap 1000), one process.

    nice -n 10 .venv/bin/python benchmarks/eval_speed.py [--episodes 10000] [--out out/bench_eval]

Prints wall and CPU seconds (the process is single-threaded, so CPU seconds are what an idle
2-core machine would take) and episodes/s per policy, writes each result (<policy>.json/.csv/.md) to
--out and the side-by-side table to --out/compare.md. Target: <= 30 s per searcher on 2 cores.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from plumetrace.evaluation.records import evaluation_record
from plumetrace.evaluation.runner import make_suite_policy, run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.reports.tables import compare_markdown, machine, screen_table, write_result
from plumetrace.scenarios import default_dataset

from common import load_average

POLICIES = ("random", "lawnmower", "greedy", "cast_surge", "spiral_surge", "oracle")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10000)
    parser.add_argument("--batch-size", type=int, default=2000)
    parser.add_argument("--policies", default=",".join(POLICIES))
    parser.add_argument("--out", default="out/bench_eval")
    args = parser.parse_args(argv)
    dataset = default_dataset()
    suite = make_suite(dataset, n_episodes=args.episodes)
    print(f"suite {suite.fingerprint()}: {suite.n_episodes} episodes; machine: {machine()}")
    records = []
    for name in args.policies.split(","):
        start, cpu = time.perf_counter(), time.process_time()
        policy = make_suite_policy(name, suite, dataset)
        results = run_suite(policy, suite, dataset, batch_size=args.batch_size, progress=False, name=name)
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
        print(
            f"{name:>13}: {wall:6.1f} s wall  {cpu:6.1f} s CPU  {suite.n_episodes / wall:8.0f} episodes/s "
            f"(load {load_average():.1f})",
            flush=True,
        )
        record = evaluation_record(name, results, suite, dataset, "default", "(in memory)")
        write_result(args.out, record)
        records.append(record)
    print(screen_table(records))
    Path(args.out, "compare.md").write_text(compare_markdown(records), encoding="utf-8")


if __name__ == "__main__":
    main()
