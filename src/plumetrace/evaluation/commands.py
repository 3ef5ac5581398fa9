"""Subcommands of the evaluation area: ``suite make``, ``evaluate``, ``compare``, ``simulate``."""

from __future__ import annotations

from pathlib import Path

from plumetrace.errors import PlumetraceError, check


SENSORS = ("paper", "ideal", "realistic")
SPLITS = ("train", "test", "all")
OBSERVATIONS = ("auto", "raw", "features", "features+delta")
MODEL_FILES = ("model", "best", "final", "checkpoint")
"""File stems that say nothing of the model: a result is named after the model's folder."""


def _policy_names() -> list[str]:
    from plumetrace.policies.registry import POLICIES

    return sorted(POLICIES)


def register(sub) -> None:
    """Add this area's subcommands to the top-level parser."""
    names = _policy_names()
    p = sub.add_parser("suite", help="make evaluation suites (fixed episode lists)")
    suite_sub = p.add_subparsers(dest="suite_command", required=True)
    make = suite_sub.add_parser("make", help="draw a suite of test-split episodes and save it")
    make.add_argument("--dataset", metavar="FILE", help="map dataset file (default: the cached paper dataset)")
    make.add_argument("--episodes", type=int, default=10000, help="episodes (default: 10000, as in the paper)")
    make.add_argument("--agents", type=int, default=2, help="drones N (default: 2)")
    make.add_argument("--max-steps", type=int, default=1000, help="evaluation step cap (default: 1000)")
    make.add_argument("--seed", type=int, default=0, help="root seed (default: 0)")
    make.add_argument("--split", default="test", choices=SPLITS, help="dataset split to draw maps from (default: test)")
    make.add_argument("--sensor", default="paper", choices=SENSORS, help="sensor model (default: paper)")
    make.add_argument("--faults", default="none", metavar="PROFILE",
                      help="UAV faults every episode runs under: none (default), failures, blackouts, battery, "
                           "harsh, or a TOML file of fault options (docs/faults.md)")
    make.add_argument("--out", required=True, metavar="FILE", help="suite FILE to write (.json)")
    make.set_defaults(run=run_suite_make)

    ev = sub.add_parser("evaluate", help="evaluate a policy on a suite")
    ev.add_argument("--policy", choices=names, metavar="NAME",
                    help=f"registered policy: {', '.join(names)}")
    ev.add_argument("--callable", dest="callable_", metavar="MODULE:NAME",
                    help="any policy: a function obs -> action (or an object with .predict, e.g. an SB3 model) "
                         "importable as MODULE:NAME (the current folder is on the path)")
    ev.add_argument("--observation", default="auto", choices=OBSERVATIONS,
                    help="what a --callable policy sees: the raw observation or the wrappers' features "
                         "(default auto: raw for a function, an SB3 model's own space)")
    ev.add_argument("--suite", required=True, metavar="FILE", help="suite file from `plumetrace suite make`")
    ev.add_argument("--dataset", metavar="FILE",
                    help="map dataset file the suite was made from (default: the one the suite names)")
    ev.add_argument("--out", default="out/eval", metavar="FOLDER",
                    help="FOLDER for <name>.json/.csv/.md and <name>_episodes.csv (default: out/eval)")
    ev.add_argument("--name", help="name of the result (default: the policy's name, a model's folder name, "
                                   "or the callable's name)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the policy's own random stream (default: 0)")
    ev.add_argument("--batch-size", type=int, default=None, help="episodes run together (default: 2000)")
    ev.add_argument("--workers", type=int, default=1,
                    help="processes that run batches in parallel (default 1; e.g. the number of cores)")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(run=run_evaluate)

    cmp_ = sub.add_parser("compare", help="put several results side by side (the paper's Table 2 layout)")
    cmp_.add_argument("results", nargs="+", metavar="FILE", help="result files (<name>.json) from `plumetrace evaluate`")
    cmp_.add_argument("--out", metavar="FILE", help="also write the table as Markdown to this FILE")
    cmp_.set_defaults(run=run_compare)

    sim = sub.add_parser("simulate", help="run one episode and draw the swarm's paths (PNG + GIF)")
    who = sim.add_mutually_exclusive_group(required=True)
    who.add_argument("--policy", choices=names, metavar="NAME", help=f"registered policy: {', '.join(names)}")
    who.add_argument("--checkpoint", metavar="FILE", help="a trained model file (best.pt, models/.../model.pt)")
    who.add_argument("--callable", dest="callable_", metavar="MODULE:NAME", help="as for evaluate --callable")
    sim.add_argument("--observation", default="auto", choices=OBSERVATIONS, help="as for evaluate --observation")
    where = sim.add_mutually_exclusive_group(required=True)
    where.add_argument("--map", type=int, help="map id in the dataset")
    where.add_argument("--scenario", metavar="FILE",
                       help="scenario file (TOML with [[sources]]) or a map dataset file (.npz)")
    sim.add_argument("--dataset", metavar="FILE", help="map dataset file for --map (default: the paper dataset)")
    sim.add_argument("--agents", type=int, default=2, help="drones N (default: 2)")
    sim.add_argument("--max-steps", type=int, default=1000, help="step cap (default: 1000)")
    sim.add_argument("--seed", type=int, default=0, help="seed of the start cells and noise (default: 0)")
    sim.add_argument("--sensor", default="paper", choices=SENSORS, help="sensor model (default: paper)")
    sim.add_argument("--faults", default="none", metavar="PROFILE",
                     help="UAV faults: none (default), failures, blackouts, battery, harsh or a TOML file "
                          "(docs/faults.md)")
    sim.add_argument("--out", default="out/simulate", metavar="FOLDER",
                     help="FOLDER for trajectory.png, trajectory.gif, episode.json (default: out/simulate)")
    sim.set_defaults(run=run_simulate)


def _dataset(path):
    from plumetrace.scenarios import default_dataset, load

    return (load(path), str(path)) if path else (default_dataset(), "default")


def run_suite_make(args) -> int:
    from plumetrace.evaluation.suite import make_suite, save_suite

    dataset, label = _dataset(args.dataset)
    suite = make_suite(dataset, n_episodes=args.episodes, n_agents=args.agents, max_steps=args.max_steps,
                       seed=args.seed, split=args.split, sensor=args.sensor, dataset_label=label, faults=args.faults)
    path = save_suite(suite, args.out)
    print(f"suite {suite.fingerprint()}: {suite.n_episodes} episodes on {len(set(suite.map_ids.tolist()))} "
          f"{args.split} maps, N={suite.n_agents}, cap {suite.max_steps}, faults {suite.fault_profile} -> {path}")
    return 0


def model_result_name(path) -> str:
    """A learned model's result name: its folder's name when the file's stem says nothing
    (models/addrqn-fast-n2/model.pt -> addrqn-fast-n2, runs/x/best.pt -> x-best)."""
    path = Path(path)
    if path.stem in MODEL_FILES and path.parent.name:
        return path.parent.name if path.stem == "model" else f"{path.parent.name}-{path.stem}"
    return path.stem


def load_callable(spec: str):
    """The object named by "module:name" (dotted names allowed after the colon); the current
    folder is put on sys.path first, as ``python -m`` does."""
    import importlib
    import os
    import sys

    check(isinstance(spec, str) and spec.count(":") == 1 and all(spec.split(":")),
          f"--callable {spec!r} must be MODULE:NAME, e.g. mypolicies:act")
    module_name, attr = spec.split(":")
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise PlumetraceError(f"--callable {spec!r}: cannot import module {module_name!r} ({exc})") from None
    for part in attr.split("."):
        check(hasattr(obj, part), f"--callable {spec!r}: {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    check(callable(obj) or callable(getattr(obj, "predict", None)),
          f"--callable {spec!r} is a {type(obj).__name__}, neither callable nor with a .predict method")
    return obj


def _policy_from_args(args, suite, dataset):
    """The policy to evaluate: a checkpoint (learned), a callable, or a registered name."""
    from plumetrace.evaluation.runner import suite_task

    checkpoint = getattr(args, "checkpoint", None)  # the learning area adds --checkpoint to evaluate
    callable_spec = getattr(args, "callable_", None)
    given = [flag for flag, value in (("--policy", args.policy), ("--checkpoint", checkpoint),
                                      ("--callable", callable_spec)) if value]
    check(len(given) <= 1, f"give one of --policy, --checkpoint and --callable, not {' and '.join(given)}")
    check(given, "evaluate needs --policy NAME, --checkpoint FILE or --callable MODULE:NAME")
    for flag in ("epsilon", "novelty"):
        check(not getattr(args, flag, 0.0) or checkpoint, f"--{flag} applies to --checkpoint only")
    if checkpoint:
        try:
            from plumetrace.learning.policy import load_policy
        except ImportError:
            raise PlumetraceError("--checkpoint needs plumetrace.learning.policy, which this install lacks") from None
        from plumetrace.seeding import Streams

        check(Path(checkpoint).is_file(), f"--checkpoint {checkpoint!r} is not a file")
        epsilon = getattr(args, "epsilon", 0.0)
        check(0 <= epsilon < 1, f"--epsilon {epsilon!r} must be in [0, 1)")
        novelty = getattr(args, "novelty", 0.0)
        check(novelty >= 0, f"--novelty {novelty!r} must be >= 0")
        name = model_result_name(checkpoint) + (f"-eps{epsilon:g}" if epsilon > 0 else "") \
            + (f"-nov{novelty:g}" if novelty > 0 else "")
        return load_policy(checkpoint, suite_task(suite, dataset), Streams(args.seed).generator("policy"),
                           epsilon=epsilon, novelty=novelty), name
    if callable_spec:
        from plumetrace.evaluation.external import ExternalPolicy

        obj = load_callable(callable_spec)
        return ExternalPolicy(obj, suite_task(suite, dataset), observation=args.observation), \
            callable_spec.split(":")[1].split(".")[-1]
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
    # the batch size does not follow --workers: the layout stays the same for any number of workers
    batch = DEFAULT_BATCH if args.batch_size is None else args.batch_size
    results = run_suite(policy, suite, dataset, batch_size=batch,
                        progress=not args.quiet, name=name, workers=args.workers)
    record = result_record(name, summarize(results), evaluation_meta(suite, dataset, label, args.suite, results))
    paths = write_result(args.out, record, episodes=results)
    print(screen_table([record]))
    print(f"results -> {paths['json']} (+ .csv, .md, _episodes.csv)")
    return 0


def evaluation_meta(suite, dataset, label: str, suite_file, results=None) -> dict:
    """What a result file records about the run besides its metrics (with ``results``, also the
    batch layout it ran in: see evaluation.runner)."""
    from plumetrace.reports.tables import machine

    meta = {"suite": suite.fingerprint(), "suite_file": str(suite_file), "dataset": label,
            "episodes": suite.n_episodes, "n_agents": suite.n_agents, "n_sources": dataset.n_sources,
            "max_steps": suite.max_steps, "sensor": suite.sensor, "machine": machine()}
    if suite.faults.enabled:  # absent for profile "none", so those result files are as before
        meta["faults"] = suite.fault_profile
    if results is not None and getattr(results, "layout", None):
        meta["layout"] = dict(results.layout)
    return meta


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
