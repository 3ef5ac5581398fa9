"""Every policy on the steady plume and on moving plumes of several meander strengths.

    nice -n 10 .venv/bin/python benchmarks/moving_plume.py --episodes 500 --meanders 5,10,20 \\
        --bayes-episodes 200 --checkpoints addrqn-fast-n2 [--out benchmarks/results/moving]

One suite per plume, all drawn from the same seed (so the same maps, starts and noise seeds; the
puffs of an episode come from its noise seed): the paper's steady plume, `suite make --plume puff
--meander M` for each M and, with --realistic, the steady plume read by the realistic sensor (its
floor of 1e-3 of the map's peak is the puffs' detection threshold). Every policy runs on every
suite: the classical searchers, the oracle and each --checkpoints model (a packaged name or a
model file) on --episodes episodes, the Bayesian planner (its default likelihood, "auto": steady
on the steady plume, intermittent on puffs) on the first --bayes-episodes (it costs milliseconds
per step). Each result goes to OUT/<plume>/<policy>.json for `plumetrace compare`; the table
printed (and written to OUT/table.md) holds every result under OUT, so runs of a few policies
add to it: success (%) and mean steps over successful episodes, with the episodes run, per policy
and plume.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import fields
from pathlib import Path

from plumetrace.envs.moving import moving_plume
from plumetrace.evaluation.records import evaluation_record
from plumetrace.evaluation.runner import make_suite_policy, run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.files import write_text
from plumetrace.learning.pretrained import load_suite_policy, packaged_models
from plumetrace.physics.puffs import PuffConfig
from plumetrace.reports.tables import machine, write_result
from plumetrace.scenarios import GeneratorConfig, default_dataset, generate
from plumetrace.seeding import Streams

from common import load_average

SEARCHERS = ("oracle", "cast_surge", "greedy", "spiral_surge", "lawnmower", "random")


def model_file(name: str) -> Path:
    """A packaged model's file (by name) or a model file path."""
    return packaged_models().get(name) or Path(name)


def cell(record: dict) -> tuple[float, float]:
    """Success (%) and mean steps over successful episodes of a result record."""
    k = record["metrics"]
    return 100 * k["eval/success_rate"], k["eval/steps_success_mean"]


def table_markdown(out: Path) -> str:
    """Every result under OUT/steady*/ and OUT/puff-m*/ as one table: success % / steps, a column
    per plume (steady first, then by meander), a row per policy (the searchers, the planner, then
    the models); (n) the episodes run."""

    def meander(d: Path) -> float:
        return float(d.name[len("puff-m") :].split("-")[0]) if d.name.startswith("puff-m") else -1.0

    folders = (d for d in out.iterdir() if d.is_dir() and d.name.startswith(("steady", "puff-m")))
    plumes = sorted(folders, key=lambda d: (meander(d), d.name))
    rows: dict[str, dict[str, str]] = {}
    for d in plumes:
        for f in sorted(d.glob("*.json")):
            record = json.loads(f.read_text(encoding="utf-8"))
            (success, steps), n = cell(record), record["episodes"]
            text = f"{success:.1f} % / {steps:.1f} ({n})" if success else f"0 % / - ({n})"
            rows.setdefault(record["policy"], {})[d.name] = text
    order = [n for n in (*SEARCHERS, "bayes") if n in rows] + [n for n in rows if n not in (*SEARCHERS, "bayes")]
    lines = ["| policy | " + " | ".join(d.name for d in plumes) + " |", "|---|" + "---:|" * len(plumes)]
    lines += [f"| {n} | " + " | ".join(rows[n].get(d.name, "") for d in plumes) + " |" for n in order]
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=500, help="episodes per suite for the searchers")
    p.add_argument("--bayes-episodes", type=int, default=200, help="first episodes of each suite for the planner")
    p.add_argument("--meanders", default="5,10,20", help="comma-separated meander strengths (degrees)")
    p.add_argument("--seed", type=int, default=0, help="seed of every suite")
    p.add_argument("--map-seed", type=int, help="generated maps of this seed instead of the paper's (test split)")
    p.add_argument("--wind", type=float, default=0.0, help="the generated maps' wind heading, degrees")
    p.add_argument("--policies", default=",".join(SEARCHERS), help="comma-separated searchers")
    p.add_argument("--checkpoints", default="addrqn-fast-n2", help="comma-separated models ('' for none)")
    p.add_argument(
        "--realistic",
        action="store_true",
        help="also the steady plume with the realistic sensor (a 1e-3 floor, as the puffs' threshold)",
    )
    p.add_argument("--no-bayes", action="store_true", help="leave the planner out")
    p.add_argument("--workers", type=int, default=1, help="processes per evaluation")
    p.add_argument("--out", default="benchmarks/results/moving")
    p.add_argument(
        "--puff",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a PuffConfig setting of the moving plumes, e.g. relative_threshold=0 (repeatable)",
    )
    p.add_argument("--tag", default="", help="appended to the moving plumes' folder names, e.g. --tag=-thr0")
    args = p.parse_args(argv)
    puff_settings = {}
    names = {f.name for f in fields(PuffConfig)}
    for item in args.puff:
        key, _, value = item.partition("=")
        if key not in names:
            p.error(f"--puff {item!r}: {key!r} is not a PuffConfig setting ({', '.join(sorted(names))})")
        try:
            puff_settings[key] = int(value) if key == "puffs_per_step" else float(value)
        except ValueError:
            p.error(f"--puff {item!r}: {value!r} is not a number")
    fresh = args.map_seed is not None or args.wind
    maps = GeneratorConfig(seed=args.map_seed or 0, wind_direction=args.wind)
    dataset = generate(maps) if fresh else default_dataset()
    plumes = (
        {"steady": None}
        | ({"steady-realistic": None} if args.realistic else {})
        | {
            f"puff-m{float(m):g}{args.tag}": moving_plume(dataset, float(m), **puff_settings)
            for m in args.meanders.split(",")
            if m
        }
    )
    print(f"machine: {machine()}", flush=True)
    for label, puffs in plumes.items():
        sensor = "realistic" if label == "steady-realistic" else "paper"
        suite = make_suite(dataset, n_episodes=args.episodes, seed=args.seed, sensor=sensor, puffs=puffs)
        small = suite.select(slice(0, min(args.bayes_episodes, suite.n_episodes)))
        runs = [
            (name, suite, lambda s, name=name: make_suite_policy(name, s, dataset))
            for name in args.policies.split(",")
            if name
        ]
        if not args.no_bayes:
            runs.append(("bayes", small, lambda s: make_suite_policy("bayes", s, dataset)))
        for ckpt in filter(None, args.checkpoints.split(",")):
            name = Path(ckpt).parent.name if ckpt.endswith(".pt") else ckpt
            file = model_file(ckpt)
            runs.append(
                (name, suite, lambda s, f=file: load_suite_policy(f, s, dataset, Streams(0).generator("policy")))
            )
        for name, s, build in runs:
            start, cpu = time.perf_counter(), time.process_time()
            results = run_suite(build(s), s, dataset, progress=False, name=name, workers=args.workers)
            record = evaluation_record(name, results, s, dataset, "default", "(in memory)")
            write_result(Path(args.out) / label, record)
            success, steps = cell(record)
            print(
                f"{label:>10} {name:>15}: {s.n_episodes} episodes, {success:5.1f} %, {steps:6.1f} steps "
                f"({time.perf_counter() - start:.0f} s wall, {time.process_time() - cpu:.0f} s CPU, "
                f"load {load_average():.1f})",
                flush=True,
            )
    text = table_markdown(Path(args.out))
    print(text)
    write_text(Path(args.out) / "table.md", text)


if __name__ == "__main__":
    main()
