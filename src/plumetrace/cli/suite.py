"""``plumetrace suite make``: draw a fixed list of test-split episodes and save it."""

from __future__ import annotations

from plumetrace.cli.common import Parser, add_plume_arguments, dataset_from, plume_from
from plumetrace.envs.sensors import SENSOR_MODELS

SPLITS = ("train", "test", "all")


def register(sub) -> None:
    p = sub.add_parser("suite", help="make evaluation suites (fixed episode lists)")
    suite_sub = p.add_subparsers(dest="suite_command", required=True, parser_class=Parser)
    make = suite_sub.add_parser("make", help="draw a suite of test-split episodes and save it")
    make.add_argument("--dataset", metavar="FILE", help="map dataset file (default: the cached paper dataset)")
    make.add_argument("--episodes", type=int, default=10000, help="episodes (default: 10000, as in the paper)")
    make.add_argument("--agents", type=int, default=2, help="drones N (default: 2)")
    make.add_argument("--max-steps", type=int, default=1000, help="evaluation step cap (default: 1000)")
    make.add_argument("--seed", type=int, default=0, help="root seed (default: 0)")
    make.add_argument("--split", default="test", choices=SPLITS, help="dataset split to draw maps from (default: test)")
    make.add_argument("--sensor", default="paper", choices=SENSOR_MODELS, help="sensor model (default: paper)")
    make.add_argument(
        "--faults",
        default="none",
        metavar="PROFILE",
        help="UAV faults every episode runs under: none (default), failures, blackouts, battery, "
        "harsh, or a TOML file of fault options (docs/faults.md)",
    )
    add_plume_arguments(make)
    make.add_argument(
        "--task",
        default="paper",
        choices=("paper", "declare"),
        help="paper (default: the episode ends at the last find) or declare (the count is hidden and the "
        "swarm declares the end: docs/hidden-count.md)",
    )
    make.add_argument("--out", required=True, metavar="FILE", help="suite FILE to write (.json)")
    make.set_defaults(run=run_make)


def run_make(args) -> int:
    from plumetrace.evaluation.suite import make_suite, save_suite

    dataset, label = dataset_from(args.dataset)
    puffs = plume_from(args, dataset)
    suite = make_suite(
        dataset,
        n_episodes=args.episodes,
        n_agents=args.agents,
        max_steps=args.max_steps,
        seed=args.seed,
        split=args.split,
        sensor=args.sensor,
        dataset_label=label,
        faults=args.faults,
        puffs=puffs,
        task=args.task,
    )
    path = save_suite(suite, args.out)
    print(
        f"suite {suite.fingerprint()}: {suite.n_episodes} episodes on {len(set(suite.map_ids.tolist()))} "
        f"{args.split} maps, N={suite.n_agents}, cap {suite.max_steps}, faults {suite.fault_profile}, "
        f"plume {_plume_label(suite)}" + (f", task {suite.task}" if suite.task != "paper" else "") + f" -> {path}"
    )
    return 0


def _plume_label(suite) -> str:
    return "steady" if suite.puffs is None else f"puff (meander {suite.puffs.meander:g} deg)"
