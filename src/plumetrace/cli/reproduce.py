"""``plumetrace reproduce table2|table3``: the paper's tables with seeds and intervals, as Ray Tune
trials in a sweep folder."""

from __future__ import annotations

from pathlib import Path

from plumetrace.cli.common import LazyChoices, add_set_argument, check_writable_folder
from plumetrace.errors import check
from plumetrace.extras import require


def _presets():
    from plumetrace.training.config import preset_names

    return preset_names()


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's Table 2 (learners) or Table 3 (swarm sizes) with "
        "seeds and 95%% intervals, as Ray Tune trials",
    )
    _add_table_arguments(p)
    _add_budget_arguments(p)
    _add_run_arguments(p)
    p.set_defaults(run=run)


def _add_table_arguments(p) -> None:
    """What to reproduce: the table, the learner preset, the seeds and the swarm sizes."""
    p.add_argument(
        "table",
        choices=("table2", "table3"),
        help="table2: dqn, drqn, ddrqn, adrqn, addrqn at N agents; table3: addrqn at N = 1..5",
    )
    p.add_argument(
        "--preset",
        default="fast",
        choices=LazyChoices(_presets),
        metavar="PRESET",
        help="learner preset: %(choices)s (default fast)",
    )
    p.add_argument("--seeds", type=int, default=5, help="seeds per cell, 0..K-1 (default 5, as the paper)")
    p.add_argument(
        "--agents",
        default=None,
        metavar="N[,N...]",
        help="table2: the swarm size (default 2); table3: the sizes (default 1,2,3,4,5)",
    )


def _add_budget_arguments(p) -> None:
    """How much each trial trains and tests."""
    p.add_argument(
        "--budget-s",
        type=float,
        default=None,
        metavar="S",
        help="training wall time per trial in seconds (default: the preset's, 600 for fast)",
    )
    p.add_argument(
        "--budget-updates",
        type=int,
        default=None,
        metavar="U",
        help="gradient updates per trial (train.max_updates): the same experience on any "
        "machine or load; without --budget-s it lifts the preset's wall-time limit",
    )
    p.add_argument(
        "--test-episodes",
        type=int,
        default=10000,
        metavar="E",
        help="episodes of the test suite per trial (default 10000, as the paper)",
    )


def _add_run_arguments(p) -> None:
    """Where and how the sweep runs: settings for every trial, the Ray cluster, resuming and outputs."""
    add_set_argument(p, help="a setting for every trial, as train --set (e.g. train.dataset=maps.npz; repeatable)")
    p.add_argument(
        "--address",
        default=None,
        metavar="RAY_ADDRESS",
        help="join this Ray cluster (e.g. auto or HOST:6379) instead of starting a local Ray on this machine's cores",
    )
    p.add_argument("--resume", action="store_true", help="keep the finished trials in --out and run only the others")
    p.add_argument(
        "--searchers",
        default="benchmarks/results/*.json",
        metavar="GLOB",
        help="stored searcher results to add as columns when they ran on the same suite "
        "(default benchmarks/results/*.json; '' for none)",
    )
    p.add_argument("--out", required=True, metavar="FOLDER", help="sweep folder: trials/, results.json, table.md")


def parse_agents(table: str, text: str | None) -> tuple[int, ...]:
    """The --agents value: one swarm size or a comma-separated list (default per table)."""
    from plumetrace.experiments.reproduce import TABLE3_AGENTS

    if text is None:
        return (2,) if table == "table2" else TABLE3_AGENTS
    parts = [p.strip() for p in text.split(",")]
    check(all(p.isdigit() for p in parts), f"--agents {text!r} must be swarm sizes 1..5, e.g. 2 or 1,2,3")
    return tuple(int(p) for p in parts)


def run(args) -> int:
    from plumetrace.experiments.outputs import write_sweep_outputs
    from plumetrace.experiments.reproduce import Settings, plan, reproduce

    check_writable_folder("reproduce", args.out)
    # the [ray] extra brings the learner too (plumetrace[learn])
    require("ray.tune", extra="ray", needed_by="reproduce", package="ray[tune]")
    require("torch", extra="ray", needed_by="reproduce")
    out = Path(args.out)
    settings = Settings(
        table=args.table,
        preset=args.preset,
        seeds=args.seeds,
        agents=parse_agents(args.table, args.agents),
        budget_s=args.budget_s,
        budget_updates=args.budget_updates,
        test_episodes=args.test_episodes,
        overrides=tuple(args.overrides),
    )
    records, failures = reproduce(settings, out, address=args.address, resume=args.resume)
    written = write_sweep_outputs(settings, records, out, args.searchers)
    if records:
        print(f"reproduce: {len(records)} trials -> {', '.join(map(str, written))}")
    for line in failures:
        print(f"plumetrace: {line}")
    if failures:
        print(
            f"plumetrace: {len(failures)} trials failed; fix the cause and rerun with --resume "
            "(the finished trials are kept)"
        )
        return 1
    planned = len(plan(settings))
    if len(records) < planned:  # stopped (Ctrl-C, SIGTERM) before every trial finished
        print(
            f"plumetrace: interrupted: {len(records)} of {planned} trials finished; continue with the same "
            "command and --resume"
        )
        return 130
    return 0
