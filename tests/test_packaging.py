"""Packaging: top-level exports, py.typed, declared dependencies and extras, the TOML writer."""

import os
import re
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

import plumetrace
from plumetrace.config import dumps_toml

ROOT = Path(__file__).resolve().parents[1]


def test_top_level_exports_resolve():
    for name in plumetrace.__all__:
        assert getattr(plumetrace, name) is not None, name
    from plumetrace.envs.gym_env import PlumeTraceEnv
    from plumetrace.evaluation.external import evaluate_policy

    assert plumetrace.PlumeTraceEnv is PlumeTraceEnv and plumetrace.evaluate_policy is evaluate_policy
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        plumetrace.nope  # noqa: B018


def test_package_is_typed_and_declares_what_it_uses():
    assert (Path(plumetrace.__file__).parent / "py.typed").is_file()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    deps = " ".join(project["project"]["dependencies"])
    assert "tomli-w" in deps
    assert "scipy" not in deps, "scipy is used by the tests only"
    assert "py.typed" in project["tool"]["setuptools"]["package-data"]["plumetrace"]
    assert any(d.startswith("stable-baselines3") for d in project["project"]["optional-dependencies"]["sb3"])
    runtime = [p for p in (ROOT / "src" / "plumetrace").rglob("*.py") if "scipy" in p.read_text()]
    assert not runtime, runtime


def test_wilson_interval_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    from plumetrace.evaluation.metrics import wilson_interval

    for k, n in ((0, 10), (3, 10), (658, 10000), (10000, 10000), (1, 1)):
        ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_toml_writer_quotes_any_key():
    data = {"a key": 1, "dotted.key": {"x y": [1.5, 2.0], "s": 'say "hi"', "none": None}, "inf": float("inf")}
    back = tomllib.loads(dumps_toml(data))
    assert back == {"a key": 1, "dotted.key": {"x y": [1.5, 2.0], "s": 'say "hi"'}, "inf": float("inf")}
    assert tomllib.loads(dumps_toml({"k": 1}, "outer.inner")) == {"outer": {"inner": {"k": 1}}}


def test_pretrained_model_is_package_data():
    from plumetrace.learning.pretrained import packaged_models, pretrained_model

    packaged = Path(plumetrace.__file__).parent / "models" / "addrqn-fast-n2" / "model.pt"
    assert pretrained_model() == packaged == packaged_models()["addrqn-fast-n2"]
    assert packaged.samefile(ROOT / "models" / "addrqn-fast-n2" / "model.pt")
    assert sorted(packaged_models()) == sorted(
        p.name for p in (ROOT / "models").iterdir() if (p / "model.pt").is_file()
    )
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "models/*/model.pt" in project["tool"]["setuptools"]["package-data"]["plumetrace"]
    with pytest.raises(plumetrace.PlumetraceError, match="'nope' is not installed .*addrqn-fast-n2"):
        pretrained_model("nope")


def _extra_requirements(project: dict, extra: str) -> list[Requirement]:
    """The requirements of ``extra``, with the extras of plumetrace it names (``plumetrace[learn]``) expanded."""
    found = []
    for text in project["optional-dependencies"][extra]:
        req = Requirement(text)
        if canonicalize_name(req.name) == "plumetrace":
            found += [r for e in sorted(req.extras) for r in _extra_requirements(project, e)]
        else:
            found.append(req)
    return found


def test_the_core_is_lean_and_the_extras_add_the_rest():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {canonicalize_name(Requirement(text).name) for text in project["dependencies"]}
    assert core == {"numpy", "matplotlib", "gymnasium", "pettingzoo", "tqdm", "tomli-w"}
    assert not core & {"torch", "tensorboard", "numba", "ray", "stable-baselines3", "scipy"}

    def names(extra):
        return {canonicalize_name(r.name) for r in _extra_requirements(project, extra)}

    assert names("learn") == {"torch", "tensorboard"} and names("bayes") == {"numba"}
    assert names("ray") == {"ray", "torch", "tensorboard"}
    assert any("tune" in r.extras for r in _extra_requirements(project, "ray") if r.name == "ray")
    assert names("all") == names("learn") | names("bayes") | names("ray") | names("sb3") | names("view")
    assert names("examples") >= names("all") | {"torchrl", "tensordict", "dm-tree"}
    assert "'.[all,examples,test]'" in (ROOT / "Makefile").read_text(), "make test installs every extra"


def test_every_extra_the_code_requires_is_declared():
    """Each ``require(MODULE, extra=EXTRA)`` in the package names an extra that installs MODULE."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    calls = [
        call
        for path in (ROOT / "src" / "plumetrace").rglob("*.py")
        for call in re.findall(r'require\(\s*"([\w.]+)",\s*extra="(\w+)"', path.read_text())
    ]
    assert {module for module, _ in calls} >= {"torch", "numba", "ray.tune"}, calls
    for module, extra in calls:
        top = canonicalize_name(module.split(".")[0])
        assert top in {canonicalize_name(r.name) for r in _extra_requirements(project, extra)}, (module, extra)


def test_gymnasium_is_the_version_asked_for():
    """`make test-gym12` runs the env tests against gymnasium 1.2 (PYTHONPATH=.gym12) and sets
    PLUMETRACE_GYMNASIUM; any run checks that the imported gymnasium meets pyproject's floor."""
    import gymnasium
    from packaging.version import Version

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    (spec,) = [Requirement(t).specifier for t in project["dependencies"] if Requirement(t).name == "gymnasium"]
    assert Version(gymnasium.__version__) in spec, (gymnasium.__version__, str(spec))
    asked = os.environ.get("PLUMETRACE_GYMNASIUM")
    if asked:
        assert gymnasium.__version__.startswith(f"{asked}."), (gymnasium.__version__, gymnasium.__file__)
