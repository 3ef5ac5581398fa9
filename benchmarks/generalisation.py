"""A learned model on the test suite and on maps it never saw: other seeds and other wind headings.

    .venv/bin/python benchmarks/generalisation.py --checkpoint models/addrqn-fast-n2/model.pt \
        [--episodes 2000] [--test-episodes 10000] [--out benchmarks/results/generalisation.json]

Suites (cap 1000, N from the model or ``--agents``, which a model with the teammate encoder
accepts for any team size):
- ``test``: the default test suite (the paper's maps, test split, suite seed 0), --test-episodes;
- ``test-seed1``: the same maps, starts and noise from suite seed 1;
- ``maps-seed7``: a dataset generated with seed 7 (its test split), wind at 0 degrees;
- ``wind-90`` / ``wind-180`` / ``wind-270``: datasets of seed 0 with the wind turned;
- ``maps-seed8-wind-180``: a dataset of seed 8 with the wind at 180 degrees.
A benchmark, not a test: it prints a table and writes a JSON record, with the policy's CPU time per
episode-step on each suite (``--workers 1``: this process's time over episodes x mean steps).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from plumetrace.evaluation.metrics import summarize
from plumetrace.evaluation.suite import make_suite
from plumetrace.learning.checkpoint import load_model
from plumetrace.reports.tables import machine
from plumetrace.scenarios import GeneratorConfig, default_dataset, generate

from common import run_model

SUITES = ("test", "test-seed1", "maps-seed7", "wind-90", "wind-180", "wind-270", "maps-seed8-wind-180")


def dataset_of(name: str):
    if name == "maps-seed8-wind-180":
        return generate(GeneratorConfig(seed=8, wind_direction=180.0))
    if name.startswith("wind-"):
        return generate(GeneratorConfig(wind_direction=float(name.split("-")[1])))
    if name == "maps-seed7":
        return generate(GeneratorConfig(seed=7))
    return default_dataset()


def evaluate(
    checkpoint: Path,
    name: str,
    episodes: int,
    n_agents: int,
    workers: int,
    faults: str = "none",
    epsilon: float = 0.0,
    novelty: float = 0.0,
) -> dict:
    dataset = dataset_of(name)
    suite = make_suite(
        dataset,
        n_episodes=episodes,
        n_agents=n_agents,
        max_steps=1000,
        seed=1 if name == "test-seed1" else 0,
        faults=faults,
    )
    cpu = time.process_time()
    res = run_model(checkpoint, suite, dataset, name, workers=workers, epsilon=epsilon, novelty=novelty)
    cpu = time.process_time() - cpu  # this process only: with --workers > 1 the workers' time is not in it
    row = {"suite": name, "fingerprint": suite.fingerprint(), **summarize(res)}
    steps = row["eval/steps_mean"] * row["eval/episodes"]
    return {**row, "cpu_s": cpu, "cpu_us_per_episode_step": 1e6 * cpu / steps if workers == 1 else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True, help="model file")
    ap.add_argument("--episodes", type=int, default=2000, help="episodes of each generalisation suite")
    ap.add_argument("--test-episodes", type=int, default=10000, help="episodes of the test suite")
    ap.add_argument("--suites", default=",".join(SUITES), help=f"comma-separated subset of {', '.join(SUITES)}")
    ap.add_argument("--workers", type=int, default=1, help="processes per suite")
    ap.add_argument("--agents", type=int, default=0, help="drones N of every suite (default: the model's)")
    ap.add_argument("--faults", default="none", help="fault profile of every suite (docs/faults.md; default none)")
    ap.add_argument(
        "--epsilon", type=float, default=0.0, help="epsilon-greedy moves, as `evaluate --epsilon` (default 0)"
    )
    ap.add_argument("--novelty", type=float, default=0.0, help="the loop-breaking rule, as `evaluate --novelty`")
    ap.add_argument("--out", default=None, help="JSON file to write (default: print only)")
    args = ap.parse_args(argv)
    checkpoint = Path(args.checkpoint)
    n_agents = args.agents or int(load_model(checkpoint)["n_agents"])
    rows = []
    for name in args.suites.split(","):
        start = time.perf_counter()
        row = evaluate(
            checkpoint,
            name,
            args.test_episodes if name == "test" else args.episodes,
            n_agents,
            args.workers,
            args.faults,
            args.epsilon,
            args.novelty,
        )
        rows.append(row)
        print(
            f"{name:11s} {row['eval/episodes']:6d} ep  success {100 * row['eval/success_rate']:6.2f} % "
            f"[{100 * row['eval/success_ci_low']:.2f}, {100 * row['eval/success_ci_high']:.2f}]  "
            f"steps {row['eval/steps_mean']:7.2f} (successes {row['eval/steps_success_mean'] or float('nan'):6.2f})"
            f"  {time.perf_counter() - start:5.0f} s"
            + (f", {row['cpu_us_per_episode_step']:.1f} CPU us/episode-step" if row["cpu_us_per_episode_step"] else ""),
            flush=True,
        )
    if args.out:
        record = {
            "checkpoint": str(checkpoint),
            "n_agents": n_agents,
            "faults": args.faults,
            "epsilon": args.epsilon,
            "novelty": args.novelty,
            "rows": rows,
            "machine": machine(),
        }
        Path(args.out).write_text(json.dumps(record, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
