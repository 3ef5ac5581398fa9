"""What several subcommands (and the benchmark scripts) share: the parser class, lazily known
choices, the dataset and policy named by the arguments, the --set argument and the output-folder
check.

Heavy modules (torch, numba, matplotlib, ray) are imported inside the functions that need them,
so building the parser and printing help stay fast.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, Iterable
from pathlib import Path

from plumetrace.errors import PlumetraceError, check
from plumetrace.extras import require


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit code 2 (argparse's own convention too)."""

    def error(self, message: str):  # noqa: D102
        self.exit(2, f"plumetrace: error: {message}\n")


class LazyChoices:
    """argparse ``choices`` looked up on first use: the policy registry and the learner presets
    import numba or torch, so they are read only when a value is checked or a subcommand's own
    help is shown, never to build the parser. The argument needs a ``metavar`` (argparse lists
    the choices of one without it when the argument is added)."""

    def __init__(self, names: Callable[[], Iterable[str]]):
        self._names = names
        self._cached: tuple[str, ...] | None = None

    def _all(self) -> tuple[str, ...]:
        if self._cached is None:
            self._cached = tuple(self._names())
        return self._cached

    def __contains__(self, value) -> bool:
        return value in self._all()

    def __iter__(self):
        return iter(self._all())


def _policy_names() -> list[str]:
    from plumetrace.policies.registry import POLICIES

    return sorted(POLICIES)


POLICY_CHOICES = LazyChoices(_policy_names)
"""The registered policy names (plumetrace.policies.registry)."""


def dataset_from(path) -> tuple:
    """The map dataset at ``path`` (default: the cached paper dataset) and its label for results."""
    from plumetrace.scenarios import default_dataset, load

    return (load(path), str(path)) if path else (default_dataset(), "default")


def checkpoint_file(value: str) -> Path:
    """A --checkpoint value: a model file, or the name of a packaged model (models/<name>/model.pt)."""
    from plumetrace.learning.pretrained import packaged_models

    path = Path(value)
    if path.is_file():
        return path
    models = packaged_models()
    check(
        value in models,
        f"--checkpoint {value!r} is neither a model file nor a packaged model "
        f"({', '.join(models) or 'none installed'}; see `plumetrace models list`)",
    )
    return models[value]


def split_callable(spec: str) -> tuple[str, str]:
    """The module and the (dotted) attribute name of a --callable MODULE:NAME."""
    check(
        isinstance(spec, str) and spec.count(":") == 1 and all(spec.split(":")),
        f"--callable {spec!r} must be MODULE:NAME, e.g. mypolicies:act",
    )
    module_name, attr = spec.split(":")
    return module_name, attr


def load_callable(spec: str):
    """The object named by "module:name" (dotted names allowed after the colon); the current
    folder is put on sys.path first, as ``python -m`` does."""
    import importlib
    import sys

    module_name, attr = split_callable(spec)
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise PlumetraceError(f"--callable {spec!r}: cannot import module {module_name!r} ({exc})") from None
    for part in attr.split("."):
        check(hasattr(obj, part), f"--callable {spec!r}: {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    check(
        callable(obj) or callable(getattr(obj, "predict", None)),
        f"--callable {spec!r} is a {type(obj).__name__}, neither callable nor with a .predict method",
    )
    return obj


def add_policy_arguments(parser: argparse.ArgumentParser, exclusive: bool) -> None:
    """--policy, --checkpoint, --callable and --observation. With ``exclusive``, argparse requires
    exactly one of the three; without it the command checks that itself (check_one_policy)."""
    who = parser.add_mutually_exclusive_group(required=True) if exclusive else parser
    who.add_argument("--policy", choices=POLICY_CHOICES, metavar="NAME", help="registered policy: %(choices)s")
    who.add_argument(
        "--checkpoint",
        metavar="FILE_OR_NAME",
        help="a trained model file (best.pt, final.pt, models/.../model.pt) or the name of a "
        "packaged model (e.g. addrqn-fast-n2; `plumetrace models list`)",
    )
    who.add_argument(
        "--callable",
        dest="callable_",
        metavar="MODULE:NAME",
        help="any policy: a function obs -> action (or an object with .predict, e.g. an SB3 model) "
        "importable as MODULE:NAME (the current folder is on the path)",
    )
    parser.add_argument(
        "--observation",
        default="auto",
        choices=LazyChoices(_observations),
        metavar="KIND",
        help="what a --callable policy sees: %(choices)s; the raw observation or the wrappers' "
        "features (default auto: raw for a function, an SB3 model's own space)",
    )


def _observations() -> tuple[str, ...]:
    from plumetrace.evaluation.external import OBSERVATIONS

    return OBSERVATIONS


def check_one_policy(args) -> None:
    """Exactly one of --policy, --checkpoint and --callable."""
    given = [
        flag
        for flag, value in (
            ("--policy", args.policy),
            ("--checkpoint", args.checkpoint),
            ("--callable", args.callable_),
        )
        if value
    ]
    check(len(given) <= 1, f"give one of --policy, --checkpoint and --callable, not {' and '.join(given)}")
    check(given, "give --policy NAME, --checkpoint FILE_OR_NAME or --callable MODULE:NAME")


def policy_name(args, epsilon: float = 0.0, novelty: float = 0.0) -> str:
    """The default result name of the policy the arguments name (before it is built)."""
    if args.checkpoint:
        from plumetrace.evaluation.records import model_result_name

        return (
            model_result_name(checkpoint_file(args.checkpoint))
            + (f"-eps{epsilon:g}" if epsilon > 0 else "")
            + (f"-nov{novelty:g}" if novelty > 0 else "")
        )
    if args.callable_:
        return split_callable(args.callable_)[1].split(".")[-1]
    return args.policy


def build_policy(args, suite, dataset, epsilon: float = 0.0, novelty: float = 0.0):
    """The policy the arguments name, built for ``suite``: a learned model, a callable or a
    registered searcher, its own random stream seeded by --seed."""
    from plumetrace.evaluation.runner import make_suite_policy, suite_task

    if args.checkpoint:
        require("torch", extra="learn", needed_by="--checkpoint")
        from plumetrace.learning.pretrained import load_suite_policy
        from plumetrace.seeding import Streams

        rng = Streams(args.seed).generator("policy")
        return load_suite_policy(checkpoint_file(args.checkpoint), suite, dataset, rng, epsilon, novelty)
    if args.callable_:
        from plumetrace.evaluation.external import ExternalPolicy

        return ExternalPolicy(load_callable(args.callable_), suite_task(suite, dataset), observation=args.observation)
    return make_suite_policy(args.policy, suite, dataset, seed=args.seed)


def add_set_argument(parser: argparse.ArgumentParser, help: str) -> None:
    """A repeatable ``--set KEY=VALUE`` into ``args.overrides`` (a list, empty when not given)."""
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=help)


def check_writable_folder(command: str, out: str) -> None:
    """``out`` is a folder this process can write, or a path it can create."""
    path = Path(out)
    check(not path.is_file(), f"{command} --out {out!r} is a file; it must be a folder")
    existing = next((p for p in (path, *path.parents) if p.exists()), None)
    check(
        existing is None or os.access(existing, os.W_OK | os.X_OK),
        f"{command} --out {out!r}: {str(existing)!r} is not writable",
    )


PLUMES = ("steady", "puff")


def add_plume_arguments(p) -> None:
    """--plume and --meander: the plume the episodes run on (suite make, simulate, view)."""
    p.add_argument(
        "--plume",
        default="steady",
        choices=PLUMES,
        help="the maps' steady plume (default) or the moving plume of puffs on a meandering wind (docs/physics.md)",
    )
    p.add_argument(
        "--meander",
        type=float,
        default=None,
        metavar="DEG",
        help="with --plume puff: std of the wind heading's wander, degrees (default: 10)",
    )


def plume_from(args, dataset):
    """The PuffConfig (None: steady) that --plume and --meander name for ``dataset``'s maps."""
    from plumetrace.errors import check

    check(args.plume == "puff" or args.meander is None, "--meander needs --plume puff")
    if args.plume != "puff":
        return None
    from plumetrace.envs.moving import DEFAULT_MEANDER, moving_plume

    return moving_plume(dataset, meander=DEFAULT_MEANDER if args.meander is None else args.meander)
