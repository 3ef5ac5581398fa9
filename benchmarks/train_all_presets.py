"""Train every named learner the same way and evaluate each best model on the test suite.

    .venv/bin/python benchmarks/train_all_presets.py [--algos dqn,drqn,ddrqn,adrqn,addrqn]
        [--preset fast] [--budget-s 600] [--test-episodes 10000] [--set key=value ...] [--out runs/presets]

Each algo trains with the same preset, seed and wall-time budget (one after another, so they do
not share the CPU), keeps its best validation model (training maps only), and is evaluated on
the test suite (seed 0, cap 1000 unless --eval-cap). Prints a table and writes presets.json. A
benchmark, not a test.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from plumetrace.cli.common import add_set_argument, dataset_from
from plumetrace.experiments.reproduce import test_suite
from plumetrace.training import train
from plumetrace.training.config import run_config

from common import run_model


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", default="dqn,drqn,ddrqn,adrqn,addrqn")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--agents", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budget-s", type=float, default=600.0)
    ap.add_argument("--test-episodes", type=int, default=10000)
    add_set_argument(ap, help="a training setting for every algo, as plumetrace train --set (repeatable)")
    ap.add_argument("--dataset", default=None, help="map dataset file (default: the paper's 40 maps)")
    ap.add_argument("--eval-cap", type=int, default=1000, help="test-suite step cap (default 1000)")
    ap.add_argument("--out", default="runs/presets")
    args = ap.parse_args(argv)
    dataset, label = dataset_from(args.dataset)
    suite = test_suite(dataset, args.agents, args.test_episodes, label, max_steps=args.eval_cap)
    if args.dataset:
        args.overrides.insert(0, f'train.dataset="{args.dataset}"')
    rows = []
    for algo in args.algos.split(","):
        config = run_config(
            algo,
            args.preset,
            n_agents=args.agents,
            seed=args.seed,
            overrides=[f"train.time_limit_s={args.budget_s}", *args.overrides],
        )
        result = train(config, Path(args.out) / algo, progress=True)
        res = run_model(result.out / "best.pt", suite, dataset, algo)
        rows.append(
            {
                "algo": algo,
                "train_wall_s": result.wall_s,
                "episodes": result.episodes,
                "updates": result.updates,
                "best_val": result.best,
                "test_success_rate": float(res.success.mean()),
                "test_steps_mean": float(res.steps.mean()),
                "test_reward_mean": float(res.reward.mean()),
                "test_found_mean": float(res.found.mean()),
            }
        )
        print(json.dumps(rows[-1]))
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "presets.json").write_text(json.dumps({"suite": suite.fingerprint(), "rows": rows}, indent=2))
    print(f"{'algo':8s} {'success':>8s} {'steps':>8s} {'found':>6s} {'train s':>8s}")
    for r in rows:
        print(
            f"{r['algo']:8s} {r['test_success_rate']:8.4f} {r['test_steps_mean']:8.1f} "
            f"{r['test_found_mean']:6.2f} {r['train_wall_s']:8.0f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
