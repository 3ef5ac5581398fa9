"""The ``plumetrace`` command line: subcommands over the whole system.

Each area registers its own subcommands (``register(subparsers)`` in its ``commands`` module);
this file only wires them together and turns bad input into a one-line message with exit code 2.
"""

from __future__ import annotations

import argparse
import sys

from plumetrace.errors import PlumetraceError


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit code 2 (argparse's own convention too)."""

    def error(self, message: str):  # noqa: D102
        self.exit(2, f"plumetrace: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from plumetrace import demo
    from plumetrace.evaluation import commands as evaluation_commands
    from plumetrace.learning import commands as learning_commands
    from plumetrace.scenarios import commands as scenario_commands

    from plumetrace import __version__

    parser = _Parser(prog="plumetrace", description="Multi-source plume tracing with drone swarms.")
    parser.add_argument("--version", action="version", version=f"plumetrace {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module in (scenario_commands, evaluation_commands, learning_commands, demo):
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except PlumetraceError as exc:
        print(f"plumetrace: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("plumetrace: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
