"""Wall time from start until fast-preset ADDRQN (N = 2) first meets the paper's Table 2 row.

    .venv/bin/python benchmarks/train_to_target.py [--budget-s 600] [--set key=value ...] [--out DIR]

Training validates every ``val_every`` updates on a fixed suite from the TRAINING maps (cap
``val_max_steps``, 400 in the fast preset); when a validation meets the target (TARGET_SUCCESS and
TARGET_STEPS: the success and the mean steps over all episodes of the paper's row) the run pauses
and its best model is confirmed on the 10,000-episode test suite (seed 0, cap 1000; the same suite
`plumetrace suite make` draws by default). Confirmed: done. Not confirmed: training resumes (the
resumed run is the uninterrupted one). The budget bounds the training wall time. A benchmark, not
a test: it prints and writes a JSON record.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from plumetrace.cli.common import add_set_argument
from plumetrace.experiments.reproduce import test_suite
from plumetrace.reports.tables import machine
from plumetrace.scenarios import default_dataset
from plumetrace.training import resume, train
from plumetrace.training.config import run_config

from common import run_model

TARGET_SUCCESS, TARGET_STEPS = 0.9597, 52.07
"""The paper's Table 2 row for ADDRQN, N = 2: success rate and mean steps."""


def numbers_on_test_suite(model: Path, n_agents: int, episodes: int = 10000) -> dict:
    """The model's success, mean steps and reward on the default test suite."""
    dataset = default_dataset()
    suite = test_suite(dataset, n_agents, episodes)
    res = run_model(model, suite, dataset)
    return {
        "success_rate": float(res.success.mean()),
        "steps_mean": float(res.steps.mean()),
        "reward_mean": float(res.reward.mean()),
        "episodes": episodes,
        "suite": suite.fingerprint(),
        "wall_s": res.wall_s,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget-s", type=float, default=600.0, help="training wall-time budget (default 600)")
    ap.add_argument("--seed", type=int, default=0)
    add_set_argument(ap, help="a training setting, as plumetrace train --set (repeatable)")
    ap.add_argument("--out", default="runs/train_to_target")
    ap.add_argument("--test-episodes", type=int, default=10000)
    args = ap.parse_args(argv)
    overrides = ["train.stop_at_target=true", f"train.time_limit_s={args.budget_s}", *args.overrides]
    config = run_config("addrqn", "fast", n_agents=2, seed=args.seed, overrides=overrides)
    out = Path(args.out)
    start = time.perf_counter()
    result = train(config, out, progress=True)
    checks = []
    while result.stopped == "target":
        test = numbers_on_test_suite(out / "best.pt", 2, args.test_episodes)
        checks.append({"train_wall_s": result.wall_s, "val": result.best, "test": test})
        print(
            f"target met on validation at {result.wall_s:.0f} s; test suite: success {test['success_rate']:.4f}, "
            f"mean steps {test['steps_mean']:.2f}"
        )
        if test["success_rate"] >= TARGET_SUCCESS and test["steps_mean"] <= TARGET_STEPS:
            break
        result = resume(out, progress=True)
    final = (
        checks[-1]["test"]
        if checks and result.stopped == "target"
        else numbers_on_test_suite(out / "best.pt", 2, args.test_episodes)
    )
    met = final["success_rate"] >= TARGET_SUCCESS and final["steps_mean"] <= TARGET_STEPS
    record = {
        "target_met": met,
        "train_wall_s": result.wall_s,
        "total_wall_s": time.perf_counter() - start,
        "stopped": result.stopped,
        "episodes": result.episodes,
        "updates": result.updates,
        "best_val": result.best,
        "test": final,
        "checks": checks,
        "overrides": overrides,
        "machine": f"{machine()}, torch threads {torch.get_num_threads()}",
    }
    (out / "train_to_target.json").write_text(json.dumps(record, indent=2))
    print(json.dumps({k: record[k] for k in ("target_met", "train_wall_s", "stopped", "test")}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
