"""Train the pretrained fast-preset ADDRQN models and package each as models/addrqn-fast-nN/.

    .venv/bin/python benchmarks/pretrain_models.py --agents 2 [--budget-s 600] [--test-episodes 10000]
        [--set key=value ...] [--runs runs/pretrain] [--resume] [--no-package]

For each N: `plumetrace train --algo addrqn --preset fast --agents N` into RUNS/addrqn-fast-nN
(``--resume`` continues a stopped run there with the new budget), then its best validation model
(training-map validation only) is evaluated on the default test suite for N (seed 0, cap 1000,
--test-episodes episodes), and model.pt, config.toml, metrics.csv, learning_curve.png,
training_summary.json and evaluation.json/.md are copied to models/addrqn-fast-nN/ with a
README.md written from those files (``--readme-only`` rewrites just the READMEs). A benchmark,
not a test.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from plumetrace.cli.common import add_set_argument
from plumetrace.evaluation.records import evaluation_record
from plumetrace.experiments.reproduce import test_suite
from plumetrace.files import write_text
from plumetrace.reports.tables import compare_markdown
from plumetrace.scenarios import default_dataset
from plumetrace.training import resume, train
from plumetrace.training.config import run_config

from common import run_model

MODELS = Path(__file__).resolve().parents[1] / "models"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="2", help="comma-separated swarm sizes (default 2)")
    ap.add_argument("--budget-s", type=float, default=600.0, help="training wall time per model (default 600)")
    ap.add_argument("--test-episodes", type=int, default=10000)
    add_set_argument(ap, help="a training setting, as plumetrace train --set (repeatable)")
    ap.add_argument("--runs", default="runs/pretrain", help="folder of the run folders")
    ap.add_argument("--resume", action="store_true", help="continue the stopped runs with the new budget")
    ap.add_argument("--no-package", action="store_true", help="train and evaluate only")
    ap.add_argument("--readme-only", action="store_true", help="rewrite the model folders' README.md only")
    ap.add_argument("--note", default="", help="a sentence on the machine's load, for the README")
    args = ap.parse_args(argv)
    if args.readme_only:
        for n in (int(a) for a in args.agents.split(",")):
            write_readme(MODELS / f"addrqn-fast-n{n}", args.note)
        return 0
    dataset = default_dataset()
    for n in (int(a) for a in args.agents.split(",")):
        name = f"addrqn-fast-n{n}"
        run = Path(args.runs) / name
        budget = [f"train.time_limit_s={args.budget_s}"]
        if args.resume:
            result = resume(run, overrides=budget + args.overrides)
        else:
            result = train(run_config("addrqn", "fast", n_agents=n, seed=0, overrides=budget + args.overrides), run)
        suite = test_suite(dataset, n, args.test_episodes)
        results = run_model(run / "best.pt", suite, dataset, name, progress=True)
        record = evaluation_record(name, results, suite, dataset, "default", "(in memory)")
        m = record["metrics"]
        print(
            f"{name}: {result.updates} updates, {result.env_steps} env-steps in {result.wall_s:.0f} s; test "
            f"{100 * m['eval/success_rate']:.2f} % [{100 * m['eval/success_ci_low']:.2f}, "
            f"{100 * m['eval/success_ci_high']:.2f}], steps {m['eval/steps_mean']:.2f} "
            f"(successes {m['eval/steps_success_mean'] or float('nan'):.2f})",
            flush=True,
        )
        if args.no_package:
            continue
        folder = MODELS / name
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(run / "best.pt", folder / "model.pt")
        for file in ("config.toml", "metrics.csv", "learning_curve.png"):
            shutil.copyfile(run / file, folder / file)
        shutil.copyfile(run / "summary.json", folder / "training_summary.json")
        write_text(folder / "evaluation.json", json.dumps(record, indent=2) + "\n")
        write_text(folder / "evaluation.md", compare_markdown([record]))
        write_readme(folder, args.note)
        print(f"  -> {folder}", json.dumps({k: m[k] for k in ("eval/success_rate", "eval/steps_mean")}))
    return 0


def write_readme(folder: Path, note: str = "") -> None:
    """README.md of a model folder, from its training summary and evaluation."""
    summary = json.loads((folder / "training_summary.json").read_text())
    record = json.loads((folder / "evaluation.json").read_text())
    m, n = record["metrics"], record["n_agents"]
    best = summary["best"]
    val = (
        ""
        if best.get("success_rate") is None
        else (
            f" Best validation (200 episodes on the dataset's 20 training maps, cap 400): "
            f"{100 * best['success_rate']:.1f} % at update {best['updates']:,}."
        )
    )
    text = f"""# ADDRQN, fast preset, N = {n} (pretrained)

The paper's learner (LSTM + previous-action input + double-Q target) trained with the `fast`
preset of `src/plumetrace/presets/learners.toml` (the rollout path: docs/learning.md), {n}
drone(s), seed {summary["seed"]}, on fresh maps from the paper's generator (never a test-split
map), on the 2-core CPU of the project sandbox (one torch thread). {note}

    .venv/bin/python benchmarks/pretrain_models.py --agents {n} --budget-s {summary["wall_s"]:.0f}
    plumetrace suite make --agents {n} --out suite.json     # {record["episodes"]:,} test episodes, cap 1000, seed 0
    plumetrace evaluate --checkpoint models/{folder.name}/model.pt --suite suite.json

Training: {summary["episodes"]:,} episodes, {summary["env_steps"]:,} env-steps, {summary["updates"]:,}
updates, {summary["wall_s"]:.0f} s wall time (stopped: {summary["stopped"]}).{val}

Test suite ({record["episodes"]:,} episodes on the 20 test maps, cap 1000, seed 0, suite
{record["suite"]}): **{100 * m["eval/success_rate"]:.2f} % success** (95 % CI
{100 * m["eval/success_ci_low"]:.2f}-{100 * m["eval/success_ci_high"]:.2f} %), mean steps
{m["eval/steps_mean"]:.2f} over all episodes (failures at the cap), {m["eval/steps_success_mean"]:.2f}
over successful ones, {m["eval/found_mean"]:.2f} sources found on average.

| file | what |
|---|---|
| `model.pt` | the model file (the run's best validation model; `torch.load(weights_only=True)`-safe) |
| `config.toml` | the run's resolved config |
| `evaluation.json`, `evaluation.md` | KPIs on the test suite |
| `metrics.csv`, `learning_curve.png` | the run's training metrics and learning curve |
| `training_summary.json` | episodes, updates, wall time, best validation |

Inputs beyond the paper (all documented in docs/learning.md): the number of sources found so far
(from the env state during evaluation), each drone's change of log reading since its previous
step, which moves lead to cells the swarm has visited (and the visited share of the cells up to 4
moves ahead), all in the wind's frame.
"""
    write_text(folder / "README.md", text)


if __name__ == "__main__":
    raise SystemExit(main())
