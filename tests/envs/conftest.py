"""Shared fixtures: a small, quickly generated dataset for the env tests."""

import numpy as np
import pytest

from plumetrace.scenarios import GeneratorConfig, GridConfig, generate


@pytest.fixture(scope="session")
def small_dataset():
    """6 maps (3 train, 3 test) on an 8 x 7 x 6 grid, 2 sources each."""
    return generate(GeneratorConfig(grid=GridConfig(nx=8, ny=7, nz=6), n_maps=6, n_train=3, seed=3))


@pytest.fixture(scope="session")
def tiny_dataset():
    """4 maps on a 3 x 3 x 2 grid with 2 sources: random agents find sources quickly, so
    episodes terminate often."""
    return generate(GeneratorConfig(grid=GridConfig(nx=3, ny=3, nz=2), n_maps=4, n_train=2, seed=5))


def random_actions(rng: np.random.Generator, n_envs: int, n_agents: int) -> np.ndarray:
    return rng.integers(6, size=(n_envs, n_agents))
