"""``plumetrace maps ...`` subcommands."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("maps", help="generate and inspect map datasets")
    maps_sub = p.add_subparsers(dest="maps_command", required=True)
    del maps_sub  # filled in by the foundation work
