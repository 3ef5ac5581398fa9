"""``--help`` everywhere, ``python -m plumetrace`` and a start-up that loads no heavy module."""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from plumetrace.cli import build_parser, main

HEAVY = ("torch", "ray", "matplotlib", "numba", "tensorboard")


def command_lines(parser: argparse.ArgumentParser, prefix=()):
    """Every subcommand and sub-subcommand of ``parser`` as an argv prefix."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*prefix, name)
                yield from command_lines(sub, (*prefix, name))


COMMAND_LINES = list(command_lines(build_parser()))


def test_every_command_is_listed():
    assert {line[0] for line in COMMAND_LINES} == {
        "maps",
        "suite",
        "evaluate",
        "compare",
        "simulate",
        "view",
        "train",
        "reproduce",
        "demo",
        "models",
    }
    assert ("maps", "generate") in COMMAND_LINES and ("models", "list") in COMMAND_LINES


@pytest.mark.parametrize(
    "argv", [["--help"], ["-h"], *[[*line, "--help"] for line in COMMAND_LINES]], ids=lambda argv: " ".join(argv)
)
def test_help_prints_and_exits_0(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: plumetrace") and "Traceback" not in out


def test_python_dash_m_plumetrace_prints_help():
    proc = subprocess.run([sys.executable, "-m", "plumetrace", "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: plumetrace") and "reproduce" in proc.stdout and "95% intervals" in proc.stdout


@pytest.mark.parametrize(
    "command",
    [[], ["evaluate"], ["simulate"], ["train"], ["reproduce"]],
    ids=["top", "evaluate", "simulate", "train", "reproduce"],
)
def test_help_imports_no_heavy_module(command):
    code = (
        "import contextlib, io, sys\n"
        "from plumetrace.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        f"        main({command + ['--help']!r})\n"
        "    except SystemExit as exc:\n"
        "        assert exc.code == 0\n"
        f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "", f"--help loaded {proc.stdout.strip()}"


def test_a_bad_choice_is_one_line_naming_the_allowed_values(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--policy", "nope", "--suite", "s.json"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid choice: 'nope'" in err and "'greedy'" in err


def test_the_startup_benchmark_times_every_help(tmp_path):
    out = tmp_path / "startup.json"
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "cli_startup.py"
    subprocess.run([sys.executable, str(script), "--repeats", "1", "--json", str(out)], check=True, timeout=300)
    record = json.loads(out.read_text())
    assert "plumetrace --help" in record["median_s"] and "plumetrace train --help" in record["median_s"]
    assert all(seconds > 0 for seconds in record["median_s"].values())
