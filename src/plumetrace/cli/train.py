"""``plumetrace train``: train a Q-learner (dqn, drqn, ddrqn, adrqn, addrqn) into a run folder,
or continue a stopped run with --resume."""

from __future__ import annotations

from pathlib import Path

from plumetrace.cli.common import LazyChoices, add_set_argument, check_writable_folder
from plumetrace.errors import check
from plumetrace.extras import require

# --algo, --preset and --seed default to None (not given), so that --resume can refuse them.
DEFAULT_ALGO, DEFAULT_PRESET, DEFAULT_SEED = "addrqn", "fast", 0


def _algos():
    from plumetrace.training.config import ALGOS

    return ALGOS


def _presets():
    from plumetrace.training.config import preset_names

    return preset_names()


def register(sub) -> None:
    p = sub.add_parser("train", help="train a Q-learner (dqn, drqn, ddrqn, adrqn, addrqn) into a run folder")
    p.add_argument("--algo", choices=LazyChoices(_algos), metavar="ALGO", help="learner: %(choices)s (default addrqn)")
    p.add_argument(
        "--preset",
        choices=LazyChoices(_presets),
        metavar="PRESET",
        help="hyper-parameters: fast (the best on 2 CPU cores), paper (Table 1), replay (the replay "
        "learner), tiny (seconds; default fast)",
    )
    p.add_argument("--agents", type=int, default=None, help="drones N (default: the preset's, 2)")
    p.add_argument("--seed", type=int, default=None, help="root seed (default 0)")
    add_set_argument(p, help="override a setting, e.g. learner.lr=3e-4 or train.episodes=500 (repeatable)")
    p.add_argument("--out", default=None, metavar="FOLDER", help="run folder (default runs/ALGO-PRESET-nN-sSEED)")
    p.add_argument("--resume", action="store_true", help="continue the stopped run in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def check_arguments(args) -> None:
    """Checks made before any work: --resume refuses the flags it would ignore, and --out must be
    a folder this process can write (or a path it can create)."""
    if args.resume:
        given = [
            flag
            for flag, value in (
                ("--algo", args.algo),
                ("--preset", args.preset),
                ("--agents", args.agents),
                ("--seed", args.seed),
            )
            if value is not None
        ]
        check(
            not given,
            f"train --resume continues the run as it was set up; {', '.join(given)} cannot change "
            "it (drop them, or start a new run in another --out)",
        )
        check(args.out is not None, "--resume needs the run folder: --out runs/NAME")
    check(args.agents is None or 1 <= args.agents <= 5, f"--agents {args.agents!r} must be 1..5")
    if args.out:
        check_writable_folder("train", args.out)


def start(args):
    """Train (or resume) as the arguments say; returns the trainer's result."""
    from plumetrace.training import resume, train
    from plumetrace.training.config import run_config

    if args.resume:
        return resume(args.out, progress=not args.quiet, overrides=args.overrides)
    algo, preset = args.algo or DEFAULT_ALGO, args.preset or DEFAULT_PRESET
    seed = DEFAULT_SEED if args.seed is None else args.seed
    config = run_config(algo, preset, n_agents=args.agents, seed=seed, overrides=args.overrides)
    out = args.out or f"runs/{algo}-{preset}-n{config.train.n_agents}-s{seed}"
    return train(config, out, progress=not args.quiet)


def run(args) -> int:
    check_arguments(args)
    require("torch", extra="learn", needed_by="train")
    result = start(args)
    best = result.best
    val = (
        ""
        if best.get("success_rate") is None
        else (f"; best validation success {best['success_rate']:.3f}, mean steps {best['steps_mean']:.1f}")
    )
    print(
        f"train: {result.episodes} episodes, {result.updates} updates in {result.wall_s:.0f} s "
        f"(stopped: {result.stopped}){val} -> {Path(result.out)}"
    )
    return 130 if result.stopped == "interrupted" else 0
