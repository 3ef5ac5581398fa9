"""Commands and API names quoted inline in the docs (`` `plumetrace ...` `` in prose) stay real.

tests/test_docs_run.py runs the fenced blocks; prose also quotes commands, often as synopses with
placeholders (``--checkpoint M --epsilon E``). Those are not run, but every subcommand and flag they
name must exist, every ``plumetrace.x.y`` name must import, and every benchmark script that
benchmarks/README.md quotes must exist and take the flags it is quoted with.
"""

from __future__ import annotations

import argparse
import importlib
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from plumetrace.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "benchmarks" / "README.md"]
SPAN = re.compile(r"`([^`\n]+)`")
FLAG = re.compile(r"^--[a-z][a-z0-9-]*")


def spans(prefix: str) -> list[tuple[str, str]]:
    """(page: line, span) for every inline code span starting with ``prefix``."""
    found = []
    for page in PAGES:
        in_fence = False
        for number, line in enumerate(page.read_text().splitlines(), 1):
            if line.lstrip().startswith(("```", "~~~")):
                in_fence = not in_fence
            if not in_fence:
                found += [(f"{page.relative_to(ROOT)}:{number}", s) for s in SPAN.findall(line) if s.startswith(prefix)]
    return found


def subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return next((a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction)), {})


def flags(parser: argparse.ArgumentParser) -> set[str]:
    return {option for action in parser._actions for option in action.option_strings}


def check_command(words: list[str]) -> str | None:
    """What is wrong with a quoted ``plumetrace`` command line, or None."""
    parser = build_parser()
    rest = list(words)
    while rest and rest[0] in subparsers(parser):
        parser = subparsers(parser)[rest.pop(0)]
    if rest and subparsers(parser) and not rest[0].startswith("-"):
        return f"{rest[0]!r} is not a subcommand of {parser.prog!r}"
    unknown = [w for w in rest if FLAG.match(w) and FLAG.match(w).group() not in flags(parser)]
    return f"{parser.prog!r} has no {', '.join(unknown)}" if unknown else None


COMMANDS = [(where, s) for where, s in spans("plumetrace ") if not s.startswith("plumetrace reproduce table2/")]


def test_the_docs_quote_commands():
    assert len(COMMANDS) >= 20  # the reader would notice if the pages stopped naming them


@pytest.mark.parametrize(("where", "span"), COMMANDS, ids=[w for w, _ in COMMANDS])
def test_quoted_command_names_real_subcommands_and_flags(where, span):
    words = shlex.split(span.replace("[", " ").replace("]", " "))[1:]
    assert check_command(words) is None, f"{where}: `{span}`: {check_command(words)}"


def test_the_command_check_can_fail():
    assert check_command(["evaluate", "--suite", "s.json"]) is None
    assert "no --no-such-flag" in check_command(["evaluate", "--no-such-flag"])
    assert "not a subcommand" in check_command(["suite", "bake"])


def resolve(name: str) -> object:
    """Import the longest module prefix of a dotted name, then read the rest as attributes."""
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attribute in parts[cut:]:
            obj = getattr(obj, attribute)
        return obj
    raise ModuleNotFoundError(name)


API_NAMES = sorted({re.match(r"[\w.]+", s).group().rstrip(".") for _, s in spans("plumetrace.")})


@pytest.mark.parametrize("name", API_NAMES)
def test_quoted_api_name_exists(name):
    resolve(name)


def benchmark_quotes() -> dict[str, set[str]]:
    """Script -> the flags benchmarks/README.md quotes it with."""
    quoted: dict[str, set[str]] = {}
    for span in re.findall(r"`([^`]+)`", (ROOT / "benchmarks" / "README.md").read_text()):  # may wrap
        words = span.replace("[", " ").replace("]", " ").split()
        scripts = [w for w in words if re.fullmatch(r"(benchmarks/)?[a-z_0-9]+\.py", w)]
        if scripts and words[0] in (scripts[0], "python", ".venv/bin/python", "nice"):
            script = scripts[0].removeprefix("benchmarks/")
            quoted.setdefault(script, set()).update(FLAG.match(w).group() for w in words if FLAG.match(w))
    return quoted


BENCHMARKS = benchmark_quotes()


def test_benchmarks_page_quotes_its_scripts():
    assert {"env_throughput.py", "eval_speed.py", "sb3_learner.py"} <= set(BENCHMARKS)


@pytest.mark.parametrize("script", sorted(BENCHMARKS))
def test_quoted_benchmark_script_takes_its_flags(script):
    path = ROOT / "benchmarks" / script
    assert path.is_file(), f"benchmarks/README.md quotes {script}, which does not exist"
    proc = subprocess.run([sys.executable, str(path), "--help"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    missing = {f for f in BENCHMARKS[script] if f not in proc.stdout}
    assert not missing, f"benchmarks/README.md quotes {script} with {sorted(missing)}, which its --help lacks"
