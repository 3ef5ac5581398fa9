"""The ``plumetrace`` command line: subcommands over the whole system.

Each area registers its own subcommands (``register(subparsers)`` in its ``commands`` module);
this file only wires them together and turns bad input into a one-line message with exit code 2.
"""

from __future__ import annotations

import argparse
import os
import sys

from plumetrace.errors import PlumetraceError
from plumetrace.memory import tune_for_batches


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit code 2 (argparse's own convention too)."""

    def error(self, message: str):  # noqa: D102
        self.exit(2, f"plumetrace: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from plumetrace import demo
    from plumetrace.evaluation import commands as evaluation_commands
    from plumetrace.experiments import commands as experiment_commands
    from plumetrace.learning import commands as learning_commands
    from plumetrace.scenarios import commands as scenario_commands

    from plumetrace import __version__

    parser = _Parser(prog="plumetrace", description="Multi-source plume tracing with drone swarms.")
    parser.add_argument("--version", action="version", version=f"plumetrace {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module in (scenario_commands, evaluation_commands, learning_commands, experiment_commands, demo):
        module.register(sub)
    return parser


RESUME_FIXED = ("--algo", "--preset", "--agents", "--seed")
"""train flags that a resumed run takes from its folder and that --resume therefore refuses."""


def check_train_args(args, argv: list[str]) -> None:
    """Argument checks of ``train`` made before any work: --resume refuses the flags it would
    ignore, and --out must be a folder this process can write (or a path it can create)."""
    from pathlib import Path

    from plumetrace.errors import check

    if getattr(args, "resume", False):
        given = [flag for flag in RESUME_FIXED if any(a == flag or a.startswith(flag + "=") for a in argv)]
        check(not given, f"train --resume continues the run as it was set up; {', '.join(given)} cannot change "
                         "it (drop them, or start a new run in another --out)")
    out = getattr(args, "out", None)
    if out:
        path = Path(out)
        check(not path.is_file(), f"train --out {out!r} is a file; it must be a run folder")
        existing = next((p for p in (path, *path.parents) if p.exists()), None)
        check(existing is None or os.access(existing, os.W_OK | os.X_OK),
              f"train --out {out!r}: {str(existing)!r} is not writable")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    tune_for_batches()  # freed arrays stay in the process: long batched runs fault less (plumetrace.memory)
    previous = _sigterm_as_sigint()
    try:
        if args.command == "train":
            check_train_args(args, argv)
        return int(args.run(args) or 0)
    except PlumetraceError as exc:
        print(f"plumetrace: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("plumetrace: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`plumetrace compare ... | head`): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush does not complain
        return 141
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


def _sigterm_as_sigint():
    """SIGTERM (a job scheduler's stop, `kill`) is handled as SIGINT (Ctrl-C) is: the signal is
    passed on as SIGINT, so whatever handles Ctrl-C at that moment (a trainer's checkpoint on
    interrupt, or Python's KeyboardInterrupt) handles it. Returns the previous handler (None when
    signals cannot be handled here, e.g. off the main thread)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, lambda signum, frame: os.kill(os.getpid(), signal.SIGINT))


if __name__ == "__main__":
    sys.exit(main())
