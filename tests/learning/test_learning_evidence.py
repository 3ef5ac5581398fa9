"""The evidence map (learning/evidence.py): its levels and likelihood table, that it points at the
sources, that the policy's incremental map equals one summed from each episode's whole history
(through restarts, dropped rows and the wind frame), and the feature columns it adds."""

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.features import FeatureSpec
from plumetrace.errors import PlumetraceError
from plumetrace.learning.evidence import N_LEVELS, NEG, EvidenceModel, likelihood_table, reading_level
from plumetrace.learning.networks import QNetwork
from plumetrace.learning.policy import QPolicy
from plumetrace.physics import Source
from plumetrace.policies.base import TaskInfo, split_observation
from plumetrace.scenarios import GridConfig
from plumetrace.scenarios.dataset import from_sources

GRID = (8, 8, 4)


def _map(wind: float = 0.0, cells=((1, 2, 1), (5, 6, 0))):
    sources = [
        Source(x=float(c[0]), y=float(c[1]), height=float(c[2]), emission_rate=10.0, wind_speed=4.0, stability=s)
        for c, s in zip(cells, "BD")
    ]
    return from_sources(sources, GridConfig(*GRID), wind_direction=wind)


def test_reading_levels_order_readings():
    levels = reading_level(np.array([0.0, -1.0, 1e-320, 1e-200, 1e-20, 1e-3, 1.0, 1e5]))
    assert levels[0] == 0 and levels[1] == N_LEVELS
    assert list(levels[2:]) == sorted(levels[2:]) and len(set(levels[2:])) == 6
    assert levels[2:].min() >= 1 and levels[2:].max() == N_LEVELS - 1


def test_table_is_a_distribution_over_levels_per_displacement():
    table = likelihood_table(GRID, 1.0, "briggs_rural", 0.0)
    assert table.shape == (N_LEVELS + 1, GRID[2], 2 * GRID[0] - 1, 2 * GRID[1] - 1, GRID[2])
    total = np.exp(table[:N_LEVELS].astype(np.float64)).sum(axis=0)
    assert np.allclose(total, 1.0, atol=1e-5)
    assert (table[N_LEVELS] == 0).all()  # no reading: no evidence
    nx, ny = GRID[0], GRID[1]
    upwind = table[0, 1, nx - 1 + 3, ny - 1, 1]  # the receptor 3 cells upwind of the source
    downwind = table[0, 1, nx - 1 - 3, ny - 1, 1]  # 3 cells downwind, on the plume's axis
    assert upwind > np.log(0.5) and downwind < np.log(1e-3)  # a zero there rules the source out


@pytest.mark.parametrize("wind", [0.0, 90.0])
def test_map_points_at_a_source_read_from_its_plume(wind):
    ds = _map(wind, cells=((1, 3, 1),))
    model = EvidenceModel(GRID, 1.0, "briggs_rural", wind, top=2)
    field = ds.fields[0].reshape(-1)
    coords = np.stack(np.unravel_index(np.arange(field.size), GRID), axis=-1)
    rng = np.random.default_rng(0)
    evidence = np.zeros((1, field.size), np.float32)
    for cell in rng.choice(field.size, size=40, replace=False):  # readings at random cells, noise free
        model.advance(
            evidence, reading_level(field[cell]).reshape(1, 1), coords[cell].reshape(1, 1, 3), np.zeros(1, bool)
        )
    source = ds.cells[0, 0] @ np.array([GRID[1] * GRID[2], GRID[2], 1])
    if evidence[0, source] > NEG:  # the source's cell itself read zero and was masked: rank it among the rest
        assert (evidence[0] > evidence[0, source]).sum() <= 2
    summary = model.summary(evidence, coords[[0]].reshape(1, 1, 3))
    best = np.rint(summary[0, :3] * (np.array(GRID) - 1)).astype(int) + coords[0]
    assert np.abs(best - ds.cells[0, 0]).max() <= 1


@pytest.mark.parametrize("wind", [90.0, 180.0])
def test_policy_map_in_the_wind_frame_points_at_the_source(wind):
    ds = _map(wind, cells=((4, 3, 1),))
    core = PlumeCore(ds, EnvConfig(n_agents=2, max_steps=100))
    spec = FeatureSpec(wind_frame=True, evidence_top=2)
    net = QNetwork(2, spec.size(2), hidden=8, embed=6, action_embed=4, recurrent=True, action_input=True, shared=True)
    policy = QPolicy(net, TaskInfo.from_core(core), spec, epsilon=1.0, rng=np.random.default_rng(3))
    rng = np.random.default_rng(1)
    state = core.reset(8, rng)
    memory, start = policy.initial_state(8), np.ones(8, dtype=bool)
    for _ in range(40):  # random walks
        obs = core.observation(state)
        features, _ = policy.inputs(obs, memory, start, state)
        actions, memory = policy.act(obs, memory, start, state)
        core.step(state, actions, rng)
        start[:] = False
    cells = split_observation(policy.frame.observation(obs, 2), 2)[1]
    best = np.rint(features[:, 12:15] * (np.array(policy.frame.grid_shape) - 1)).astype(int) + cells[:, 0]
    source = policy.frame.cells(ds.cells[0, 0])
    assert np.mean(np.abs(best - source).max(axis=1) <= 1) >= 0.5  # most walks have read the plume


def _reference_map(model: EvidenceModel, history) -> np.ndarray:
    """One row's map summed reading by reading from its whole history [(levels (N,), cells (N, 3))]."""
    nx, ny, nz = model.grid_shape
    out = np.zeros((nx, ny, nz), np.float32)
    for levels, cells in history:
        for level, (x, y, z) in zip(levels, cells):
            out += model.table[level, z, nx - 1 - x : 2 * nx - 1 - x, ny - 1 - y : 2 * ny - 1 - y, :]
    out = out.reshape(-1)
    for _, cells in history:
        out[cells @ model.strides] = NEG
    return out


@pytest.mark.parametrize("wind", [0.0, 90.0])
def test_policy_map_equals_the_sum_over_each_episode(wind):
    ds = _map(wind)
    core = PlumeCore(ds, EnvConfig(n_agents=2, max_steps=6, observe_found_count=True))
    task = TaskInfo.from_core(core)
    spec = FeatureSpec(found_count=True, wind_frame=True, evidence_top=3)
    net = QNetwork(2, spec.size(2), hidden=8, embed=6, action_embed=4, recurrent=True, action_input=True, shared=True)
    policy = QPolicy(net, task, spec, mask_invalid=True, epsilon=0.5, rng=np.random.default_rng(2))
    rng = np.random.default_rng(0)
    state = core.reset(5, rng)
    memory, start = policy.initial_state(5), np.ones(5, dtype=bool)
    histories = [[] for _ in range(5)]
    rows = np.arange(5)  # the env rows the policy still plays
    for t in range(14):
        obs = core.observation(state)[rows]
        readings, cells = split_observation(policy.frame.observation(obs, 2), 2)
        for r, row in enumerate(rows):
            histories[row] = [] if start[row] else histories[row]
            histories[row].append((reading_level(readings[r]), cells[r]))
        features, _ = policy.inputs(obs, memory, start[rows], state)
        played, memory = policy.act(obs, memory, start[rows], state)
        for r, row in enumerate(rows):
            assert np.array_equal(memory.evidence[r], _reference_map(policy.evidence, histories[row]))
        summary = policy.evidence.summary(memory.evidence.copy(), cells)
        assert np.array_equal(features[:, -len(summary[0]) - 1 : -1], summary)
        actions = np.zeros((5, 2), dtype=np.int64)
        actions[rows] = played
        terminated, truncated = core.step(state, actions, rng)[1:]
        start = terminated | truncated
        core.reset_where(state, start, rng)
        if t == 8:  # drop two rows, as the evaluation runner does with finished episodes
            keep = np.array([0, 2, 3])
            memory, rows = policy.select_rows(memory, keep), rows[keep]
    assert memory.evidence.shape == (3, int(np.prod(GRID)))


def test_feature_columns_and_bounds():
    spec = FeatureSpec(found_count=True, evidence_top=2)
    names = spec.names(2)
    assert names[-1] == "found" and names[-3:-1] == ["ev1_gap", "ev_share"]
    assert "a1.ev1_dz" in names and spec.size(2) == 12 + 2 * 2 * 3 + 2 + 1
    low, high = spec.bounds(2)
    at = names.index("a0.ev0_dx")
    assert (low[at], high[at]) == (-1.0, 1.0) and (low[names.index("ev_share")], high[-1]) == (0.0, 1.0)
    assert FeatureSpec.from_dict(FeatureSpec().to_dict()).evidence_top == 0  # older model files: off
    obs = np.zeros((1, 9))
    with pytest.raises(PlumetraceError, match="evidence must be given"):
        spec.scale(obs, 2, GRID, 2, found=np.zeros(1))
    with pytest.raises(PlumetraceError, match="evidence_top"):
        FeatureSpec(evidence_top=-1)


def test_preset_is_fast_with_evidence():
    from plumetrace.training.config import run_config

    fast, evidence = run_config("addrqn", "fast"), run_config("addrqn", "evidence")
    assert evidence.train == fast.train and fast.learner.evidence_top == 0
    assert evidence.learner == type(fast.learner)(**{**fast.learner.__dict__, "evidence_top": 4})
