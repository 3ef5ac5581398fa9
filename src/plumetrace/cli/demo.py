"""``plumetrace demo``: the main job, end to end: maps -> figures -> suite -> searchers ->
ADDRQN (trained here, and the committed model) -> the comparison table."""

from __future__ import annotations

import math
from pathlib import Path

from plumetrace.cli.common import check_writable_folder
from plumetrace.errors import check
from plumetrace.extras import require

DEMO_FIGURE_MAPS = (0, 1)
"""Maps whose Fig. 1 the demo renders (map 0 and one more)."""

DEMO_SEARCHERS = ("random", "lawnmower", "greedy", "cast_surge", "spiral_surge", "oracle")
"""Policies the demo evaluates on the default suite (all classical searchers and the bound)."""


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main job end to end into an output folder")
    p.add_argument("--out", default="out/demo", metavar="FOLDER", help="output FOLDER (default: out/demo)")
    p.add_argument(
        "--pretrained",
        action="store_true",
        help="skip training; evaluate only the committed ADDRQN model (models/addrqn-fast-n2)",
    )
    p.add_argument(
        "--with-bayes",
        action="store_true",
        help="also evaluate the Bayesian planner (about 1-1.5 h on 2 cores for 10,000 episodes)",
    )
    p.add_argument(
        "--train-minutes",
        type=float,
        default=10.0,
        help="wall-time budget in minutes of the demo's fast ADDRQN training, > 0 (default: 10)",
    )
    p.set_defaults(run=run)


def run(args) -> int:
    minutes = args.train_minutes
    check(
        isinstance(minutes, (int, float)) and math.isfinite(minutes) and minutes > 0,
        f"--train-minutes {minutes!r} must be a number of minutes > 0",
    )
    check_writable_folder("demo", args.out)
    # checked before the first step: the learner step comes last, after minutes of searchers
    require("torch", extra="learn", needed_by="demo (its ADDRQN step)")
    if args.with_bayes:
        require("numba", extra="bayes", needed_by="demo --with-bayes")
    out = Path(args.out)
    dataset = maps_step(out)
    map_figures_step(out, dataset)
    suite = suite_step(out, dataset)
    searchers = DEMO_SEARCHERS + (("bayes",) if args.with_bayes else ())
    records = evaluate_step(out, dataset, suite, searchers)
    records.extend(learner_step(out, dataset, suite, args.pretrained, args.train_minutes))
    compare_step(out, records)
    return 0


def maps_step(out: Path):
    """The paper's 40-map dataset (seed 0, 20 train / 20 test) -> OUT/maps/paper.npz."""
    from plumetrace.scenarios import GeneratorConfig, generate, save

    dataset = generate(GeneratorConfig())
    path = save(dataset, out / "maps" / "paper.npz")
    print(f"maps: {dataset.n_maps} maps -> {path}")
    return dataset


def map_figures_step(out: Path, dataset) -> list[Path]:
    """The paper's Fig. 1 (3-D scatter + contour at the first source's height) for a few maps
    -> OUT/figures/map<ID>.png."""
    from plumetrace.reports.maps import save_fig1

    paths = [save_fig1(dataset, m, out / "figures" / f"map{m}.png") for m in DEMO_FIGURE_MAPS]
    print(f"figures: Fig. 1 of maps {', '.join(map(str, DEMO_FIGURE_MAPS))} -> {out / 'figures'}")
    return paths


def suite_step(out: Path, dataset):
    """The default evaluation suite (10,000 test-split episodes, N=2, cap 1000, seed 0)
    -> OUT/eval/suite.json."""
    from plumetrace.evaluation.suite import make_suite, save_suite

    suite = make_suite(dataset, dataset_label=str(out / "maps" / "paper.npz"))
    path = save_suite(suite, out / "eval" / "suite.json")
    print(f"suite: {suite.n_episodes} episodes ({suite.fingerprint()}) -> {path}")
    return suite


def _write_evaluation(out: Path, dataset, suite, name: str, policy) -> dict:
    """``policy`` on the suite -> OUT/eval/<name>.json/.csv/.md; returns the record."""
    from plumetrace.evaluation.records import evaluation_record
    from plumetrace.evaluation.runner import run_suite
    from plumetrace.reports.tables import write_result

    results = run_suite(policy, suite, dataset, name=name)
    record = evaluation_record(name, results, suite, dataset, suite.dataset_label, out / "eval" / "suite.json")
    write_result(out / "eval", record, episodes=results)
    return record


def evaluate_step(out: Path, dataset, suite, searchers=DEMO_SEARCHERS) -> list[dict]:
    """Each named searcher (default: every classical one and the oracle) on the suite
    -> OUT/eval/<policy>.json/.csv/.md."""
    from plumetrace.evaluation.runner import make_suite_policy

    return [_write_evaluation(out, dataset, suite, name, make_suite_policy(name, suite, dataset)) for name in searchers]


def learner_step(out: Path, dataset, suite, pretrained: bool, minutes: float) -> list[dict]:
    """Fast-preset ADDRQN (N=2): trained for ``minutes`` into OUT/train/addrqn (its best
    validation model) unless ``pretrained``, and the committed model; each evaluated on the
    suite -> OUT/eval/<name>.json/.csv/.md."""
    from plumetrace.learning.pretrained import pretrained_model

    models = {}
    if not pretrained:
        from plumetrace.training import train
        from plumetrace.training.config import run_config

        config = run_config(
            "addrqn", "fast", n_agents=suite.n_agents, seed=0, overrides=[f"train.time_limit_s={minutes * 60.0}"]
        )
        result = train(config, out / "train" / "addrqn")
        models[f"addrqn ({minutes:g} min here)"] = result.out / "best.pt"
        print(f"train: {result.episodes} episodes in {result.wall_s:.0f} s -> {result.out / 'best.pt'}")
    models["addrqn (pretrained)"] = pretrained_model()
    return [evaluate_model(out, dataset, suite, name, path) for name, path in models.items()]


def evaluate_model(out: Path, dataset, suite, name: str, model: Path) -> dict:
    """One learned checkpoint on the suite -> OUT/eval/<name>.json/.csv/.md."""
    from plumetrace.learning.pretrained import load_suite_policy
    from plumetrace.seeding import Streams

    policy = load_suite_policy(model, suite, dataset, Streams(0).generator("policy"))
    return _write_evaluation(out, dataset, suite, name, policy)


def compare_step(out: Path, records: list[dict]) -> Path:
    """The comparison table (the paper's Table 2 layout) on screen -> OUT/eval/compare.md."""
    from plumetrace.files import write_text
    from plumetrace.reports.tables import compare_markdown, screen_table

    print(screen_table(records))
    path = out / "eval" / "compare.md"
    write_text(path, compare_markdown(records))
    print(f"compare: {len(records)} policies -> {path}")
    return path
