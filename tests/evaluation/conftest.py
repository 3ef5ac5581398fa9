"""Helpers for the tests of the benchmark scripts (benchmarks/ is not a package)."""

import importlib.util
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.fixture
def benchmark_script(monkeypatch):
    """Load benchmarks/<name>.py as a module (with benchmarks/ on sys.path, as when it runs as a
    script, so that it finds the shared helpers in benchmarks/common.py)."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
