"""Subcommands of the evaluation area."""

from __future__ import annotations


def register(sub) -> None:
    """Add this area's subcommands to the top-level parser."""
