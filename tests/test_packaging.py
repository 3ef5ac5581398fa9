"""Packaging: top-level exports, py.typed, declared dependencies, the TOML writer."""

import tomllib
from pathlib import Path

import pytest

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
