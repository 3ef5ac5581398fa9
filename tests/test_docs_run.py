"""Docs that run: every shell and Python block of README.md and docs/*.md runs and exits 0.

Each document runs in a fresh temporary folder laid out like a clone (copies of ``examples/`` and
``benchmarks/results/``, a link to ``models/``), with this venv's ``bin`` first on PATH, so
``plumetrace`` and ``python`` are the venv's. Per document, in this order:

1. **File blocks.** A ```toml or ```python block whose first line is ``# NAME.toml`` / ``# NAME.py``
   is that file: it is written into the folder first (commands and code read it by name); a Python
   file block is not run itself. Other TOML blocks must parse.
2. **Shell blocks** (```bash), in document order, one command (``\\``-continued lines joined) per
   ``bash`` process, all in the one folder: a suite made in one line is evaluated in the next.
3. **Python blocks**, in document order, in one Python process: each block runs in the namespace
   the blocks before it left, as in a reader's session; a traceback names the document's line.

```text blocks are not run, and every fence names its language (tested), so no block is left out
by accident; an indented code block of commands is refused (fence it so it runs).

**Small size, one convention.** ``SMALL`` below sets flags of long commands to a small value: the
value a document gives is replaced, and the flag is added where a line leaves it to its default
(``suite make`` of 10,000 episodes -> 20, ``--preset fast`` -> ``tiny``, ``simulate --max-steps 10``,
``reproduce --seeds 2`` -> 1, ...). ``PY_SMALL`` does the same for Python text. Every rule must
be used by some document (tested).

**Skips.** ``<!-- docs-test: skip (reason) -->`` on the line before a fence leaves that block out;
the reason is required. Only blocks that cannot run here are skipped (``pip install`` into the
environment, ``make``, which builds ``.venv`` and runs the whole suite).

**Slow.** A ``plumetrace reproduce`` line (a Ray sweep) takes over a minute even at the small size,
so the default run leaves those lines out; ``test_doc_runs_whole`` (marked slow) runs such
documents whole.

``--help`` of every subcommand (the argparse tree walked from ``plumetrace.cli.build_parser``) and
``python -m plumetrace --help`` are tested in tests/cli/test_cli_help.py; here the installed
``plumetrace`` console script's ``--help``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
VENV_BIN = Path(sys.executable).parent

SHELL = {"bash", "sh", "shell"}
PYTHON = {"python", "py"}
LANGUAGES = SHELL | PYTHON | {"toml", "text"}

# command -> {flag: small value}: the doc's value is replaced, and the flag added when absent.
SMALL = {
    "suite make": {"--episodes": "20"},  # 10,000 episodes by default
    "train": {"--preset": "tiny"},  # fast trains for 10 minutes; tiny in seconds
    "simulate": {"--max-steps": "10"},  # a GIF frame per step (up to 120): seconds per frame
    "reproduce": {  # a Ray sweep of 5 learners x seeds x 10 minutes
        "--preset": "tiny",
        "--seeds": "1",
        "--budget-updates": "20",
        "--test-episodes": "20",
    },
}
# pattern -> replacement in Python blocks (same sizes as SMALL).
PY_SMALL = {
    r'run_config\(("\w+"), "fast"': r'run_config(\1, "tiny"',  # train() for 10 minutes -> seconds
}
SLOW_COMMANDS = ("plumetrace reproduce",)

FENCE = re.compile(r"^```(\S*)\s*$")
DIRECTIVE = re.compile(r"^<!--\s*docs-test:(.*?)-->\s*$")
SKIP = re.compile(r"^\s*skip\s*\((.+)\)\s*$")
FILE_HEADER = re.compile(r"^#\s*([\w.-]+\.(?:toml|py))\b")
INDENTED_COMMAND = re.compile(r"^(?: {4}|\t)\s*(?:\$ )?(?:plumetrace|python|pip|make)\s")


@dataclass(frozen=True)
class Block:
    doc: Path
    line: int  # 1-based line of the opening fence
    language: str
    text: str
    skip: str | None  # the reason, when skipped

    @property
    def where(self) -> str:
        return f"{self.doc.relative_to(ROOT)}:{self.line}"

    @property
    def file_name(self) -> str | None:
        """The file this block is, from a first line ``# NAME.toml`` / ``# NAME.py``."""
        if self.language not in PYTHON | {"toml"}:
            return None
        match = FILE_HEADER.match(self.text)
        return match.group(1) if match else None


def read_blocks(doc: Path) -> list[Block]:
    """The fenced blocks of ``doc``, with their language and skip reason."""
    lines = doc.read_text().splitlines()
    blocks, i, last_text = [], 0, ""
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match:
            if lines[i].strip():
                last_text = lines[i]
            i += 1
            continue
        end = next((j for j in range(i + 1, len(lines)) if lines[j].startswith("```")), None)
        assert end is not None, f"{doc.relative_to(ROOT)}:{i + 1}: the fence is never closed"
        skip = None
        directive = DIRECTIVE.match(last_text)
        if directive:
            reason = SKIP.match(directive.group(1))
            assert reason, f"{doc.relative_to(ROOT)}:{i}: unknown directive {last_text!r} (skip (reason))"
            skip = reason.group(1).strip()
        blocks.append(Block(doc, i + 1, match.group(1), "\n".join(lines[i + 1 : end]), skip))
        i, last_text = end + 1, ""
    return blocks


def commands(block: Block) -> list[tuple[int, str]]:
    """A shell block's commands with their doc line; ``\\``-continued lines are joined."""
    out, pending, start = [], "", 0
    for offset, raw in enumerate(block.text.splitlines(), start=block.line + 1):
        if not pending:
            start = offset
        if raw.rstrip().endswith("\\"):
            pending += raw.rstrip()[:-1] + " "
            continue
        line = (pending + raw).strip()
        pending = ""
        if line and not line.startswith("#"):
            out.append((start, line))
    return out


def small(command: str, used: set[str] | None = None) -> str:
    """``command`` at the small size of ``SMALL``."""
    for name, flags in SMALL.items():
        prefix = f"plumetrace {name}"
        if not re.match(rf"{re.escape(prefix)}(\s|$)", command):
            continue
        for flag, value in flags.items():
            command = re.sub(rf"{re.escape(flag)}[ =]\S+", f"{flag} {value}", command)
            if used is not None:
                used.add(f"{name} {flag}")
        added = " ".join(f"{flag} {value}" for flag, value in flags.items())
        command = command.replace(prefix, f"{prefix} {added}", 1)
    return command


def small_python(text: str, used: set[str] | None = None) -> str:
    for pattern, replacement in PY_SMALL.items():
        text, n = re.subn(pattern, replacement, text)
        if n and used is not None:
            used.add(pattern)
    return text


def is_slow(command: str) -> bool:
    return command.startswith(SLOW_COMMANDS)


def docs_with(predicate) -> list[Path]:
    return [doc for doc in DOCS if any(predicate(b) for b in read_blocks(doc))]


def has_slow_line(block: Block) -> bool:
    return block.language in SHELL and not block.skip and any(is_slow(c) for _, c in commands(block))


def make_workdir(tmp_path: Path) -> Path:
    """A folder laid out like a clone for the docs' relative paths (copies: the docs write there)."""
    work = tmp_path / "clone"
    work.mkdir()
    shutil.copytree(ROOT / "examples", work / "examples")
    shutil.copytree(ROOT / "benchmarks" / "results", work / "benchmarks" / "results")
    (work / "models").symlink_to(ROOT / "models", target_is_directory=True)
    return work


def run_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    env.pop("PYTHONPATH", None)
    return env


def tail(text: str, n: int = 4000) -> str:
    return text if len(text) <= n else "..." + text[-n:]


PY_DRIVER = """\
import json, sys, time
namespace = {"__name__": "__main__"}
for path, fence_line, source in json.load(open(sys.argv[1])):
    print(f"--- {path}:{fence_line}", flush=True)
    start = time.perf_counter()
    # pad to the fence so a traceback names the document's own line
    exec(compile("\\n" * fence_line + source, path, "exec"), namespace)
    print(f"--- block seconds {time.perf_counter() - start:.1f}", flush=True)
"""


def run_doc(doc: Path, tmp_path: Path, with_slow: bool) -> list[tuple[str, float]]:
    """Run ``doc``'s blocks (see the module docstring); returns (what, seconds) per step."""
    work, env, timings = make_workdir(tmp_path), run_env(), []
    blocks = [b for b in read_blocks(doc) if not b.skip]
    for block in blocks:
        if block.language == "toml":
            tomllib.loads(block.text)  # raises with the line on a bad example
        if block.file_name:
            (work / block.file_name).write_text(block.text + "\n")
    for block in blocks:
        if block.language not in SHELL:
            continue
        for line, command in commands(block):
            if is_slow(command) and not with_slow:
                continue
            run = small(command)
            start = time.perf_counter()
            proc = subprocess.run(
                ["bash", "-o", "pipefail", "-c", run], cwd=work, env=env, capture_output=True, text=True
            )
            timings.append((f"{doc.name}:{line} {run}", time.perf_counter() - start))
            assert proc.returncode == 0, (
                f"{doc.relative_to(ROOT)}:{line}: `{run}` exited {proc.returncode}\n"
                f"stdout:\n{tail(proc.stdout)}\nstderr:\n{tail(proc.stderr)}"
            )
    python = [(str(b.doc), b.line, small_python(b.text)) for b in blocks if b.language in PYTHON and not b.file_name]
    if python:
        (tmp_path / "blocks.json").write_text(json.dumps(python))
        (tmp_path / "driver.py").write_text(PY_DRIVER)
        start = time.perf_counter()
        proc = subprocess.run(
            [str(VENV_BIN / "python"), str(tmp_path / "driver.py"), str(tmp_path / "blocks.json")],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
        )
        timings.append((f"{doc.name}: {len(python)} python blocks, one process", time.perf_counter() - start))
        blocks_run = re.findall(r"^--- \S+?:(\d+)\n(?:.*\n)*?--- block seconds (\S+)$", proc.stdout, re.M)
        timings += [(f"{doc.name}:{line} python", float(seconds)) for line, seconds in blocks_run]
        assert proc.returncode == 0, (
            f"{doc.relative_to(ROOT)}: a python block failed\nstdout:\n{tail(proc.stdout)}\n"
            f"stderr:\n{tail(proc.stderr)}"
        )
    for what, seconds in timings:
        print(f"{seconds:7.1f} s  {what}")
    return timings


@pytest.mark.parametrize("doc", DOCS, ids=lambda d: str(d.relative_to(ROOT)))
def test_doc_runs(doc, tmp_path):
    run_doc(doc, tmp_path, with_slow=False)


@pytest.mark.slow
@pytest.mark.parametrize("doc", docs_with(has_slow_line), ids=lambda d: str(d.relative_to(ROOT)))
def test_doc_runs_whole(doc, tmp_path):
    run_doc(doc, tmp_path, with_slow=True)


def test_every_block_names_a_runnable_language_and_skips_say_why():
    for doc in DOCS:
        for block in read_blocks(doc):
            assert block.language in LANGUAGES, f"{block.where}: fence language {block.language!r} not in {LANGUAGES}"
            assert block.skip is None or len(block.skip) > 3, f"{block.where}: a skip needs a reason"


def test_no_indented_command_blocks_or_fences():
    for doc in DOCS:
        in_fence = False
        for number, line in enumerate(doc.read_text().splitlines(), start=1):
            if line.startswith("```"):
                in_fence = not in_fence
            elif not in_fence and INDENTED_COMMAND.match(line):
                raise AssertionError(f"{doc.relative_to(ROOT)}:{number}: indented commands; fence them (```bash)")
            elif not in_fence and re.match(r"^\s+```|^~~~", line):
                raise AssertionError(f"{doc.relative_to(ROOT)}:{number}: fence not read; put ``` at column 0")


def test_skips_are_few_and_every_small_rule_is_used():
    blocks = [b for doc in DOCS for b in read_blocks(doc)]
    runnable = [b for b in blocks if b.language in SHELL | PYTHON]
    skipped = [b for b in runnable if b.skip]
    assert len(skipped) <= len(runnable) // 5, [f"{b.where}: {b.skip}" for b in skipped]
    used: set[str] = set()
    for block in runnable:
        if block.language in SHELL:
            for _, command in commands(block):
                small(command, used)
        else:
            small_python(block.text, used)
    expected = {f"{name} {flag}" for name, flags in SMALL.items() for flag in flags} | set(PY_SMALL)
    assert used == expected, f"rules no document uses: {sorted(expected - used)}"


def test_small_replaces_or_adds_a_flag():
    assert small("plumetrace suite make --out s.json") == "plumetrace suite make --episodes 20 --out s.json"
    assert small("plumetrace suite make --episodes 500 --out s.json") == (
        "plumetrace suite make --episodes 20 --episodes 20 --out s.json"
    )
    assert small("plumetrace suite makes") == "plumetrace suite makes"
    assert small("plumetrace evaluate --episodes 5") == "plumetrace evaluate --episodes 5"


def test_console_script_help():
    script = shutil.which("plumetrace", path=str(VENV_BIN))
    assert script, f"no plumetrace console script in {VENV_BIN}"
    proc = subprocess.run([script, "--help"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: plumetrace")
