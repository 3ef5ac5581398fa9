"""Subcommands of the learning area: ``plumetrace train``."""

from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
    """Add this area's subcommands to the top-level parser."""
    p = sub.add_parser("train", help="train a Q-learner (dqn, drqn, ddrqn, adrqn, addrqn) into a run folder")
    from plumetrace.learning.config import ALGOS, preset_names

    p.add_argument("--algo", default="addrqn", choices=ALGOS, help="learner (default addrqn)")
    p.add_argument("--preset", default="fast", choices=preset_names(),
                   help="hyper-parameters: fast (the best on 2 CPU cores), paper (Table 1), replay (the replay "
                        "learner), tiny (seconds; default fast)")
    p.add_argument("--agents", type=int, default=None, help="drones N (default: the preset's, 2)")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting, e.g. learner.lr=3e-4 or train.episodes=500 (repeatable)")
    p.add_argument("--out", default=None, metavar="FOLDER", help="run folder (default runs/ALGO-PRESET-nN-sSEED)")
    p.add_argument("--resume", action="store_true", help="continue the stopped run in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)
    evaluate = sub.choices.get("evaluate")  # the evaluation area's parser: learned policies plug in here
    if evaluate is not None:
        evaluate.add_argument("--checkpoint", metavar="FILE",
                              help="a trained model file (best.pt, final.pt, models/...) instead of --policy")
        evaluate.add_argument("--epsilon", type=float, default=0.0, metavar="E",
                              help="with --checkpoint: a random legal move with probability E per drone and "
                                   "step, keyed per episode (default 0: greedy; docs/learning.md)")
        evaluate.add_argument("--novelty", type=float, default=0.0, metavar="D",
                              help="with --checkpoint: among moves within D of the best Q-value, take the best "
                                   "one into an unvisited cell (default 0: greedy; docs/learning.md)")


def run(args) -> int:
    from plumetrace.errors import check
    from plumetrace.learning.config import ALGOS, run_config
    from plumetrace.learning.trainer import resume, train

    check(args.algo in ALGOS, f"algo {args.algo!r} is not one of {', '.join(ALGOS)}")
    check(args.agents is None or 1 <= args.agents <= 5, f"--agents {args.agents!r} must be 1..5")
    if args.resume:
        check(args.out is not None, "--resume needs the run folder: --out runs/NAME")
        result = resume(args.out, progress=not args.quiet, overrides=args.overrides)
    else:
        config = run_config(args.algo, args.preset, n_agents=args.agents, seed=args.seed, overrides=args.overrides)
        out = args.out or f"runs/{args.algo}-{args.preset}-n{config.train.n_agents}-s{args.seed}"
        result = train(config, out, progress=not args.quiet)
    best = result.best
    val = "" if best.get("success_rate") is None else (
        f"; best validation success {best['success_rate']:.3f}, mean steps {best['steps_mean']:.1f}")
    print(f"train: {result.episodes} episodes, {result.updates} updates in {result.wall_s:.0f} s "
          f"(stopped: {result.stopped}){val} -> {Path(result.out)}")
    return 130 if result.stopped == "interrupted" else 0
