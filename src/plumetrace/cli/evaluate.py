"""``plumetrace evaluate``: one policy on a suite -> <name>.json/.csv/.md and <name>_episodes.csv."""

from __future__ import annotations

from plumetrace.cli.common import (
    add_policy_arguments,
    build_policy,
    check_one_policy,
    check_writable_folder,
    dataset_from,
    policy_name,
)
from plumetrace.errors import check


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="evaluate a policy on a suite")
    add_policy_arguments(p, exclusive=False)
    p.add_argument(
        "--epsilon",
        type=float,
        default=0.0,
        metavar="E",
        help="with --checkpoint: a random legal move with probability E per drone and "
        "step, keyed per episode (default 0: greedy; docs/learning.md)",
    )
    p.add_argument(
        "--novelty",
        type=float,
        default=0.0,
        metavar="D",
        help="with --checkpoint: among moves within D of the best Q-value, take the best "
        "one into an unvisited cell (default 0: greedy; docs/learning.md)",
    )
    p.add_argument("--suite", required=True, metavar="FILE", help="suite file from `plumetrace suite make`")
    p.add_argument(
        "--dataset", metavar="FILE", help="map dataset file the suite was made from (default: the one the suite names)"
    )
    p.add_argument(
        "--out",
        default="out/eval",
        metavar="FOLDER",
        help="FOLDER for <name>.json/.csv/.md and <name>_episodes.csv (default: out/eval)",
    )
    p.add_argument(
        "--name", help="name of the result (default: the policy's name, a model's folder name, or the callable's name)"
    )
    p.add_argument("--force", action="store_true", help="replace a result of the same name in --out")
    p.add_argument("--seed", type=int, default=0, help="seed of the policy's own random stream (default: 0)")
    p.add_argument("--batch-size", type=int, default=None, help="episodes run together (default: 2000)")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes that run batches in parallel (default 1; e.g. the number of cores)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def check_learner_options(args) -> None:
    """--epsilon and --novelty: with --checkpoint only, and in range."""
    for flag in ("epsilon", "novelty"):
        check(not getattr(args, flag) or args.checkpoint, f"--{flag} applies to --checkpoint only")
    check(0 <= args.epsilon < 1, f"--epsilon {args.epsilon!r} must be in [0, 1)")
    check(args.novelty >= 0, f"--novelty {args.novelty!r} must be >= 0")


def check_no_result_there(out, name: str, force: bool) -> None:
    """An earlier result of the same name in ``out`` (perhaps a long run) is kept unless --force."""
    from plumetrace.reports.tables import result_file

    path = result_file(out, name)
    check(
        force or not path.exists(),
        f"evaluate: {str(path)!r} already holds a result named {name!r}; "
        "give --force to replace it or --name NAME to keep both",
    )


def run(args) -> int:
    from plumetrace.evaluation.records import evaluation_record
    from plumetrace.evaluation.runner import DEFAULT_BATCH, run_suite
    from plumetrace.evaluation.suite import load_suite
    from plumetrace.reports.tables import screen_table, write_result

    check_one_policy(args)
    check_learner_options(args)
    suite = load_suite(args.suite)
    dataset, label = dataset_from(args.dataset or (None if suite.dataset_label == "default" else suite.dataset_label))
    suite.check_dataset(dataset)
    name = args.name or policy_name(args, args.epsilon, args.novelty)
    check_writable_folder("evaluate", args.out)
    check_no_result_there(args.out, name, args.force)
    policy = build_policy(args, suite, dataset, args.epsilon, args.novelty)
    # the batch size does not follow --workers: the layout stays the same for any number of workers
    batch = DEFAULT_BATCH if args.batch_size is None else args.batch_size
    results = run_suite(
        policy, suite, dataset, batch_size=batch, progress=not args.quiet, name=name, workers=args.workers
    )
    record = evaluation_record(name, results, suite, dataset, label, args.suite)
    paths = write_result(args.out, record, episodes=results)
    print(screen_table([record]))
    print(f"results -> {paths['json']} (+ .csv, .md, _episodes.csv)")
    return 0
