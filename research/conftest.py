"""Research scripts' tests (``pytest research``; ``make test`` does not collect them)."""

import importlib.util
from pathlib import Path

import pytest

RESEARCH = Path(__file__).resolve().parent


@pytest.fixture
def research_script():
    """Load research/<name>.py as a module."""

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, RESEARCH / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
