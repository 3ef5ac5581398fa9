"""Subcommands of the evaluation area: ``suite make``, ``evaluate``, ``compare``, ``simulate``."""

from __future__ import annotations

from pathlib import Path

from plumetrace.errors import check


def register(sub) -> None:
    """Add this area's subcommands to the top-level parser."""
    p = sub.add_parser("suite", help="make evaluation suites (fixed episode lists)")
    suite_sub = p.add_subparsers(dest="suite_command", required=True)
    make = suite_sub.add_parser("make", help="draw a suite of test-split episodes and save it")
    make.add_argument("--dataset", help="map dataset file (default: the cached paper dataset)")
    make.add_argument("--episodes", type=int, default=10000, help="episodes (default: 10000, as in the paper)")
    make.add_argument("--agents", type=int, default=2, help="drones N (default: 2)")
    make.add_argument("--max-steps", type=int, default=1000, help="evaluation step cap (default: 1000)")
    make.add_argument("--seed", type=int, default=0, help="root seed (default: 0)")
    make.add_argument("--split", default="test", help="dataset split to draw maps from (default: test)")
    make.add_argument("--sensor", default="paper", help="sensor model: paper, ideal or realistic (default: paper)")
    make.add_argument("--out", required=True, help="suite file to write (.json)")
    make.set_defaults(run=run_suite_make)

    ev = sub.add_parser("evaluate", help="evaluate a policy on a suite")
    ev.add_argument("--policy", help="registered policy name (see the error for the list)")
    ev.add_argument("--suite", required=True, help="suite file from `plumetrace suite make`")
    ev.add_argument("--dataset", help="map dataset file the suite was made from (default: the paper dataset)")
    ev.add_argument("--out", default="out/eval", help="folder for <policy>.json/.csv/.md (default: out/eval)")
    ev.add_argument("--name", help="name of the result (default: the policy name)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the policy's own random stream (default: 0)")
    ev.add_argument("--batch-size", type=int, default=None, help="episodes run together (default: 2000)")
    ev.add_argument("--workers", type=int, default=1,
                    help="processes that run batches in parallel (default 1; e.g. the number of cores)")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(run=run_evaluate)

    cmp_ = sub.add_parser("compare", help="put several results side by side (the paper's Table 2 layout)")
    cmp_.add_argument("results", nargs="+", help="result files (<policy>.json) from `plumetrace evaluate`")
    cmp_.add_argument("--out", help="also write the table as Markdown to this file")
    cmp_.set_defaults(run=run_compare)

    sim = sub.add_parser("simulate", help="run one episode and draw the swarm's paths (PNG + GIF)")
    sim.add_argument("--policy", required=True, help="registered policy name")
    where = sim.add_mutually_exclusive_group(required=True)
    where.add_argument("--map", type=int, help="map id in the dataset")
    where.add_argument("--scenario", help="scenario file (TOML with [[sources]]) or a map dataset file (.npz)")
    sim.add_argument("--dataset", help="map dataset file for --map (default: the paper dataset)")
    sim.add_argument("--agents", type=int, default=2, help="drones N (default: 2)")
    sim.add_argument("--max-steps", type=int, default=1000, help="step cap (default: 1000)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the start cells and noise (default: 0)")
    sim.add_argument("--sensor", default="paper", help="sensor model (default: paper)")
    sim.add_argument("--out", default="out/simulate", help="output folder (default: out/simulate)")
    sim.set_defaults(run=run_simulate)


def _dataset(path):
    from plumetrace.scenarios import default_dataset, load

    return (load(path), str(path)) if path else (default_dataset(), "default")


def run_suite_make(args) -> int:
    from plumetrace.evaluation.suite import make_suite, save_suite

    dataset, label = _dataset(args.dataset)
    suite = make_suite(dataset, n_episodes=args.episodes, n_agents=args.agents, max_steps=args.max_steps,
                       seed=args.seed, split=args.split, sensor=args.sensor, dataset_label=label)
    path = save_suite(suite, args.out)
    print(f"suite {suite.fingerprint()}: {suite.n_episodes} episodes on {len(set(suite.map_ids.tolist()))} "
          f"{args.split} maps, N={suite.n_agents}, cap {suite.max_steps} -> {path}")
    return 0


def _policy_from_args(args, suite, dataset):
    """The policy to evaluate: a checkpoint (learned) or a registered name."""
    checkpoint = getattr(args, "checkpoint", None)  # the learning area adds --checkpoint
    if checkpoint:
        try:
            from plumetrace.learning.policy import load_policy
        except ImportError:
            from plumetrace.errors import PlumetraceError

            raise PlumetraceError("--checkpoint needs plumetrace.learning.policy, which this install lacks") from None
        from plumetrace.evaluation.runner import suite_task
        from plumetrace.seeding import Streams

        return load_policy(checkpoint, suite_task(suite, dataset), Streams(args.seed).generator("policy")), \
            Path(checkpoint).stem
    check(args.policy is not None, "evaluate needs --policy NAME (or --checkpoint FILE)")
    from plumetrace.evaluation.runner import make_suite_policy

    return make_suite_policy(args.policy, suite, dataset, seed=args.seed), args.policy


def run_evaluate(args) -> int:
    from plumetrace.evaluation.metrics import summarize
    from plumetrace.evaluation.runner import DEFAULT_BATCH, run_suite
    from plumetrace.evaluation.suite import load_suite
    from plumetrace.reports.tables import result_record, screen_table, write_result

    suite = load_suite(args.suite)
    dataset, label = _dataset(args.dataset or (None if suite.dataset_label == "default" else suite.dataset_label))
    suite.check_dataset(dataset)
    policy, default_name = _policy_from_args(args, suite, dataset)
    name = args.name or default_name
    batch = DEFAULT_BATCH if args.batch_size is None else args.batch_size
    if args.workers > 1 and args.batch_size is None:
        batch = max(1, -(-suite.n_episodes // (4 * args.workers)))  # enough batches to share out
    results = run_suite(policy, suite, dataset, batch_size=batch,
                        progress=not args.quiet, name=name, workers=args.workers)
    record = result_record(name, summarize(results), evaluation_meta(suite, dataset, label, args.suite))
    paths = write_result(args.out, record, episodes=results)
    print(screen_table([record]))
    print(f"results -> {paths['json']} (+ .csv, .md, _episodes.csv)")
    return 0


def evaluation_meta(suite, dataset, label: str, suite_file) -> dict:
    """What a result file records about the run besides its metrics."""
    from plumetrace.reports.tables import machine

    return {"suite": suite.fingerprint(), "suite_file": str(suite_file), "dataset": label,
            "episodes": suite.n_episodes, "n_agents": suite.n_agents, "n_sources": dataset.n_sources,
            "max_steps": suite.max_steps, "sensor": suite.sensor, "machine": machine()}


def run_compare(args) -> int:
    from plumetrace.reports.tables import compare_markdown, read_result, screen_table
    from plumetrace.files import write_text

    records = [read_result(p) for p in args.results]
    print(screen_table(records))
    if args.out:
        text = compare_markdown(records)
        write_text(Path(args.out), text)
        print(f"table -> {args.out}")
    return 0


def run_simulate(args) -> int:
    from plumetrace.evaluation.simulate import simulate

    paths = simulate(args)
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0
