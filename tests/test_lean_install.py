"""The lean core install (``pip install plumetrace``, no extras), simulated in a subprocess.

The subprocess puts a finder first on ``sys.meta_path`` that answers ModuleNotFoundError for
every module that only the extras (or the tests) bring: torch, tensorboard, numba, ray and all
they pull in, i.e. every installed distribution outside the core dependencies' closure. In it
every core module imports, the envs step, every ``--help`` prints, the core commands run end to
end at a tiny size, and each command that needs an extra ends in one line naming it (exit 2).
"""

from __future__ import annotations

import importlib.metadata as md
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from plumetrace.errors import PlumetraceError
from plumetrace.extras import require

ROOT = Path(__file__).resolve().parents[1]
EXTRA_ONLY = ("torch", "tensorboard", "numba", "ray")
ALWAYS_THERE = {"pip", "setuptools", "wheel"}  # in every virtual environment, not ours to declare

DRIVER = r"""
import contextlib, io, json, sys

BLOCKED = frozenset(json.loads(sys.argv[1]))


class Absent:
    '''Every module of BLOCKED reads as not installed.'''

    @staticmethod
    def find_spec(name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, Absent)
loaded = sorted(m for m in sys.modules if m.partition(".")[0] in BLOCKED)
assert not loaded, f"loaded before the finder: {loaded}"
try:
    import torch  # noqa: F401
except ModuleNotFoundError:
    pass
else:
    raise AssertionError("torch imported past the finder")

if sys.argv[2] == "python":
    exec(sys.argv[3])
    print(json.dumps("ok"))
else:
    from plumetrace.cli import main

    answers = []
    for argv in json.loads(sys.argv[3]):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(argv)
            except SystemExit as exc:  # --help
                rc = exc.code
        answers.append({"argv": argv, "rc": rc, "out": out.getvalue(), "err": err.getvalue()})
    print(json.dumps(answers))
"""


def _core_distributions() -> set[str]:
    """plumetrace and every distribution its core dependencies (pyproject.toml's, not the
    installed metadata, which may predate an edit) pull in; extras a requirement names, as in
    ``x[y]``, are followed."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    seen: set[tuple[str, str]] = set()
    todo = [(canonicalize_name(Requirement(text).name), "") for text in project["dependencies"]]
    while todo:
        name, extra = todo.pop()
        if (name, extra) in seen:
            continue
        seen.add((name, extra))
        try:
            requires = md.distribution(name).requires or []
        except md.PackageNotFoundError:  # a dependency for another platform or Python
            continue
        for text in requires:
            req = Requirement(text)
            if req.marker is None or req.marker.evaluate({"extra": extra}):
                todo += [(canonicalize_name(req.name), e) for e in ("", *sorted(req.extras))]
    return {"plumetrace"} | {name for name, _ in seen}


def _lean_blocked() -> list[str]:
    """The top-level modules of installed distributions a core install would not have."""
    keep = _core_distributions() | ALWAYS_THERE
    return sorted(
        module
        for module, dists in md.packages_distributions().items()
        if not {canonicalize_name(d) for d in dists} & keep
    )


BLOCKED = sorted({*_lean_blocked(), *EXTRA_ONLY})  # the extras' own names even where they are not installed


def _lean(mode: str, payload: str, cwd) -> object:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("PYTHONPATH", None)
    proc = subprocess.run(
        [sys.executable, "-c", DRIVER, json.dumps(BLOCKED), mode, payload],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.splitlines()[-1])


def lean_python(code: str, cwd) -> None:
    """Run ``code`` in a lean interpreter; it fails the test by raising."""
    assert _lean("python", code, cwd) == "ok"


def lean_cli(cwd, *commands: list[str]) -> list[dict]:
    """Run each CLI argv in one lean interpreter: rc, stdout and stderr of each."""
    return _lean("cli", json.dumps([list(map(str, c)) for c in commands]), cwd)


def test_the_lean_set_is_the_extras_and_what_they_pull_in():
    core = _core_distributions()
    assert {"numpy", "matplotlib", "gymnasium", "pettingzoo", "tqdm", "tomli-w"} <= core
    assert not {"torch", "tensorboard", "numba", "ray", "scipy", "pytest"} & core
    assert {"torch", "numba", "ray", "llvmlite", "sympy"} & set(_lean_blocked()) == {
        m for m in ("torch", "numba", "ray", "llvmlite", "sympy") if m in md.packages_distributions()
    }, "an installed extra (or what it pulls in) is missing from the lean set"
    assert not {"numpy", "matplotlib", "gymnasium", "pettingzoo", "tqdm", "plumetrace"} & set(BLOCKED)


CORE_MODULES = r"""
import importlib
from pathlib import Path
import gymnasium as gym
import numpy as np
import plumetrace

HEAVY_PACKAGES = ("plumetrace.learning", "plumetrace.training", "plumetrace.experiments", "plumetrace.policies.bayes")
top = Path(plumetrace.__file__).parent
names = [".".join(p.relative_to(top.parent).with_suffix("").parts).removesuffix(".__init__") for p in top.rglob("*.py")]
core = [n for n in names if not n.startswith(HEAVY_PACKAGES) and n != "plumetrace.__main__"]  # it runs the CLI
assert len(core) > 40 and "plumetrace.cli.train" in core and "plumetrace.reports.maps" in core, core
for name in core:
    importlib.import_module(name)
for name in plumetrace.__all__:
    getattr(plumetrace, name)

env = gym.make(plumetrace.ENV_ID)
env.reset(seed=0)
env.step(env.action_space.sample())
par = plumetrace.PlumeTraceParallelEnv()
par.reset(seed=0)
par.step({a: par.action_space(a).sample() for a in par.agents})

from plumetrace.policies.registry import make_policy
try:
    make_policy("bayes", None, np.random.default_rng(0))
except plumetrace.PlumetraceError as exc:
    assert "pip install 'plumetrace[bayes]'" in str(exc), exc
else:
    raise AssertionError("the planner built without numba")
"""


def test_every_core_module_imports_and_the_envs_step(tmp_path):
    lean_python(CORE_MODULES, tmp_path)


@pytest.fixture(scope="module")
def lean_run(tmp_path_factory):
    """The core commands end to end at a tiny size, then each command that needs an extra."""
    root = tmp_path_factory.mktemp("lean")
    core = [
        ["maps", "generate", "--out", "m.npz", "--n-maps", "2", "--n-train", "1", "--grid", "8", "8", "8", "--quiet"],
        ["suite", "make", "--dataset", "m.npz", "--episodes", "4", "--max-steps", "40", "--out", "s.json"],
        ["evaluate", "--policy", "greedy", "--suite", "s.json", "--out", "e", "--quiet"],
        ["evaluate", "--policy", "oracle", "--suite", "s.json", "--out", "e", "--quiet"],
        ["compare", "e/greedy.json", "e/oracle.json", "--out", "table.md"],
        ["simulate", "--policy", "greedy", "--scenario", "m.npz", "--max-steps", "20", "--out", "sim"],
        ["maps", "show", "--dataset", "m.npz", "--map", "0", "--out", "map0.png"],
        ["models", "list"],
    ]
    extras = [
        ["train", "--preset", "tiny", "--out", "t"],
        ["evaluate", "--checkpoint", "addrqn-fast-n2", "--suite", "s.json", "--out", "e", "--quiet"],
        ["simulate", "--checkpoint", "addrqn-fast-n2", "--scenario", "m.npz", "--out", "sim2"],
        ["evaluate", "--policy", "bayes", "--suite", "s.json", "--out", "e", "--quiet"],
        ["simulate", "--policy", "bayes", "--scenario", "m.npz", "--out", "sim3"],
        ["reproduce", "table2", "--out", "r"],
        ["demo", "--pretrained", "--out", "d"],
    ]
    answers = lean_cli(root, *core, *extras)
    return root, answers[: len(core)], answers[len(core) :]


def test_core_commands_run_end_to_end(lean_run):
    root, core, _ = lean_run
    for answer in core:
        assert answer["rc"] == 0, answer
        assert "Traceback" not in answer["err"], answer
    assert json.loads((root / "e" / "oracle.json").read_text())["metrics"]["eval/success_rate"] == 1.0
    assert "| Metric | greedy | oracle |" in (root / "table.md").read_text()
    for figure in ("sim/trajectory.png", "sim/trajectory.gif", "map0.png"):
        assert (root / figure).stat().st_size > 0, figure
    assert "addrqn-fast-n2" in core[-1]["out"]


@pytest.mark.parametrize(
    "index,message",
    [
        (0, "train needs torch, which is not installed: pip install 'plumetrace[learn]'"),
        (1, "--checkpoint needs torch, which is not installed: pip install 'plumetrace[learn]'"),
        (2, "--checkpoint needs torch, which is not installed: pip install 'plumetrace[learn]'"),
        (3, "(--policy bayes) needs numba, which is not installed: pip install 'plumetrace[bayes]'"),
        (4, "(--policy bayes) needs numba, which is not installed: pip install 'plumetrace[bayes]'"),
        (5, "reproduce needs ray[tune], which is not installed: pip install 'plumetrace[ray]'"),
        (6, "demo (its ADDRQN step) needs torch, which is not installed: pip install 'plumetrace[learn]'"),
    ],
)
def test_a_command_that_needs_an_extra_ends_in_one_line(lean_run, index, message):
    root, _, extras = lean_run
    answer = extras[index]
    assert answer["rc"] == 2, answer
    lines = answer["err"].splitlines()
    assert len(lines) == 1 and lines[0].startswith("plumetrace: error: ") and lines[0].endswith(message), answer
    assert answer["out"] == "", answer
    assert not any((root / folder).exists() for folder in ("t", "sim2", "sim3", "r", "d")), "work began"


def test_every_help_prints_in_the_lean_install(tmp_path):
    import argparse

    from plumetrace.cli import build_parser

    def lines(parser, prefix=()):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield (*prefix, name)
                    yield from lines(sub, (*prefix, name))

    commands = [["--help"], *[[*line, "--help"] for line in lines(build_parser())]]
    assert len(commands) > 12 and ["models", "list", "--help"] in commands
    for answer in lean_cli(tmp_path, *commands):
        assert answer["rc"] == 0 and answer["out"].startswith("usage: plumetrace"), answer


def test_require_names_the_package_and_the_extra(tmp_path, monkeypatch):
    with pytest.raises(
        PlumetraceError, match=r"^x needs nopkg, which is not installed: pip install 'plumetrace\[k\]'$"
    ):
        require("nopkg_plumetrace_test.sub", extra="k", needed_by="x", package="nopkg")
    (tmp_path / "brokenpkg_plumetrace_test.py").write_text("import nodep_plumetrace_test\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(PlumetraceError, match=r"which cannot be imported \(No module named 'nodep_plumetrace_test'\)"):
        require("brokenpkg_plumetrace_test", extra="k", needed_by="x")
    assert require("json", extra="k", needed_by="x") is json
