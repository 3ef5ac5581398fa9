"""The ``plumetrace`` command line: one module per subcommand, wired together here.

Each subcommand module has ``register(subparsers)``, which adds its parser and sets ``run``, the
function that does the work. This is the only package with argparse; building the parser imports
no heavy module (torch, numba, matplotlib, ray), so ``--help`` is quick. Bad input is a
PlumetraceError, printed as one line with exit code 2.
"""

from __future__ import annotations

import os
import sys

from plumetrace.cli import compare, demo, evaluate, maps, models, reproduce, simulate, suite, train, view
from plumetrace.cli.common import Parser
from plumetrace.errors import PlumetraceError
from plumetrace.memory import tune_for_batches

COMMANDS = (maps, suite, evaluate, compare, simulate, view, train, reproduce, demo, models)
"""The subcommand modules, in the order ``--help`` lists them."""


def build_parser() -> Parser:
    """The top-level parser with every subcommand."""
    from plumetrace import __version__

    parser = Parser(prog="plumetrace", description="Multi-source plume tracing with drone swarms.")
    parser.add_argument("--version", action="version", version=f"plumetrace {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default: sys.argv[1:]); returns the exit code."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    tune_for_batches()  # freed arrays stay in the process: long batched runs fault less (plumetrace.memory)
    previous = _sigterm_as_sigint()
    try:
        return int(args.run(args) or 0)
    except PlumetraceError as exc:
        print(f"plumetrace: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("plumetrace: interrupted", file=sys.stderr)
        if argv is None:  # the console script: every output is whole by now, and the interpreter's
            sys.stdout.flush()  # exit hooks (Ray's, torch's) took another second of a SIGTERM stop
            sys.stderr.flush()
            os._exit(130)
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
    """SIGTERM (a job scheduler's stop, `kill`) is handled as SIGINT (Ctrl-C) is: whatever handles
    Ctrl-C at that moment (a trainer's checkpoint on interrupt, Tune's stop, or Python's
    KeyboardInterrupt) handles it. The handler is called here, not sent as SIGINT: a command
    started in the background by a script inherits SIGINT ignored, and would drop it. Returns the
    previous handler (None when signals cannot be handled here, e.g. off the main thread)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _on_sigterm)


def _on_sigterm(signum, frame):
    import signal

    handler = signal.getsignal(signal.SIGINT)
    if callable(handler):
        return handler(signal.SIGINT, frame)
    raise KeyboardInterrupt  # SIGINT ignored or default: stop as Ctrl-C would in a foreground run
