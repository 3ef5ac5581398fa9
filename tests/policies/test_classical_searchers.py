"""Classical searchers: registry, valid actions for any N/M/heading, success on easy maps."""

import numpy as np
import pytest

from plumetrace.envs.core import N_ACTIONS, EnvConfig, PlumeCore
from plumetrace.errors import PlumetraceError
from plumetrace.evaluation.runner import make_suite_policy, run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.physics import Source
from plumetrace.policies.base import Policy, TaskInfo
from plumetrace.policies.registry import POLICIES, make_policy
from plumetrace.scenarios import GeneratorConfig, GridConfig, from_sources, generate

SEARCHERS = ("random", "lawnmower", "greedy", "cast_surge", "spiral_surge")


def test_unknown_policy_names_the_allowed_ones():
    core = PlumeCore(generate(GeneratorConfig(grid=GridConfig(4, 4, 4), n_maps=1, n_train=0)))
    with pytest.raises(PlumetraceError, match="not one of .*greedy.*random"):
        make_policy("nope", TaskInfo.from_core(core), np.random.default_rng(0))


@pytest.mark.parametrize("name", SEARCHERS)
@pytest.mark.parametrize("n_agents,n_sources,wind", [(1, 1, 0.0), (3, 3, 90.0), (2, 2, 225.0)])
def test_actions_are_valid_for_any_swarm_and_heading(name, n_agents, n_sources, wind):
    dataset = generate(
        GeneratorConfig(grid=GridConfig(6, 5, 4), n_sources=n_sources, n_maps=3, n_train=0, wind_direction=wind)
    )
    core = PlumeCore(dataset, EnvConfig(n_agents=n_agents, max_steps=60))
    rng = np.random.default_rng(1)
    policy = make_policy(name, TaskInfo.from_core(core), rng)
    assert isinstance(policy, Policy)
    state = core.reset(7, rng)
    memory = policy.initial_state(7)
    start = np.ones(7, dtype=bool)
    for _ in range(60):
        actions, memory = policy.act(core.observation(state), memory, start, None)
        assert actions.shape == (7, n_agents) and actions.dtype == np.int64
        assert actions.min() >= 0 and actions.max() < N_ACTIONS
        _, terminated, truncated = core.step(state, actions, rng)
        start = terminated | truncated
        core.reset_where(state, start, rng)


def _easy(wind: float, n_sources: int = 1):
    """A small grid, sources in the interior with plumes across it."""
    cells = [(2, 4, 3), (3, 1, 1)][:n_sources]
    if wind == 180.0:
        cells = [(7 - x, y, z) for x, y, z in cells]
    sources = [Source(x=x, y=y, height=z, emission_rate=10.0, wind_speed=4.0, stability="D") for x, y, z in cells]
    return from_sources(sources, GridConfig(8, 6, 6), wind_direction=wind)


@pytest.mark.parametrize(
    "name,floor", [("lawnmower", 1.0), ("greedy", 0.95), ("cast_surge", 0.95), ("spiral_surge", 0.6), ("random", 0.3)]
)
@pytest.mark.parametrize("wind,n_sources", [(0.0, 1), (180.0, 2), (45.0, 1)])
def test_searchers_succeed_on_easy_maps(name, floor, wind, n_sources):
    dataset = _easy(wind, n_sources)
    suite = make_suite(dataset, n_episodes=60, n_agents=2, max_steps=250, split="all", seed=4)
    policy = make_suite_policy(name, suite, dataset)
    results = run_suite(policy, suite, dataset, progress=False)
    assert results.success.mean() >= floor
    assert (results.steps[results.success] >= results.oracle_steps[results.success]).all()


def test_informed_searchers_beat_the_random_walk_on_the_paper_maps():
    dataset = generate(GeneratorConfig(n_maps=4, n_train=0))
    suite = make_suite(dataset, n_episodes=40, split="all", max_steps=400)
    rates = {
        name: run_suite(make_suite_policy(name, suite, dataset), suite, dataset, progress=False).success.mean()
        for name in ("random", "greedy")
    }
    assert rates["greedy"] > rates["random"] + 0.2


def test_registry_has_every_searcher_and_the_oracle():
    assert set(SEARCHERS) | {"oracle"} <= set(POLICIES)


def test_large_grid_fallbacks_match_the_lookup_tables(monkeypatch):
    """Cones and spiral orders computed on the fly (big grids) act exactly as the tables."""
    from plumetrace.policies.classical import common, surge

    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=4, n_train=2))
    suite = make_suite(dataset, n_episodes=30, max_steps=300)
    runs = []
    for limit in (None, 10):
        if limit is not None:
            monkeypatch.setattr(surge, "SPIRAL_TABLE_CELLS", limit)
            monkeypatch.setattr(common, "CONE_TABLE_CELLS", limit)
        runs.append(
            [
                run_suite(make_suite_policy(n, suite, dataset), suite, dataset, progress=False).steps
                for n in ("spiral_surge", "greedy")
            ]
        )
    assert all(np.array_equal(a, b) for a, b in zip(*runs))
