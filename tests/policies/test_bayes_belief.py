"""The Bayesian planner's belief and memory: the plume table, the posterior concentrating on the
truth, zeros removing upwind hypotheses, the score of misses, footprints, the row tables and the
config overrides."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.physics import Source, sigmas
from plumetrace.policies.base import TaskInfo
from plumetrace.policies.bayes import BayesConfig, BayesPolicy
from plumetrace.policies.bayes import belief as B
from plumetrace.policies.bayes.config import NEG, BeliefConfig, with_overrides
from plumetrace.policies.bayes.state import Stats
from plumetrace.scenarios import from_sources

SHAPE = (16, 16, 16)


def _flat(cell) -> int:
    return int(np.ravel_multi_index(tuple(cell), SHAPE))


def _core(sources, n_agents=1, max_steps=200):
    dataset = from_sources(sources)
    return dataset, PlumeCore(dataset, EnvConfig(n_agents=n_agents, max_steps=max_steps))


def _feed(policy, cells, readings):
    """Feed a sequence of single-agent (cell, reading) observations; returns the memory."""
    state = policy.initial_state(1)
    for t, (cell, y) in enumerate(zip(cells, readings)):
        obs = np.array([[y, *cell]], dtype=np.float64)
        _, state = policy.act(obs, state, np.array([t == 0]))
    return state


def test_unit_plume_table_matches_physics():
    table = B.unit_plume_table(SHAPE, 1.0, "briggs_rural", 0.0)
    # class D (index 3), offset (+4, -1) cells, receptor z=2, stack H=3
    got = table[3, 4 + 15, -1 + 15, 2, 3]
    sy, sz = sigmas(4.0, "D")
    want = (
        np.log(1 / (2 * np.pi * sy * sz))
        - 1 / (2 * sy**2)
        + np.logaddexp(-((2 - 3) ** 2) / (2 * sz**2), -((2 + 3) ** 2) / (2 * sz**2))
    )
    assert got == pytest.approx(want, rel=1e-5)
    assert np.isneginf(table[3, 15, 15, 2, 3])  # the source's own plane: not downwind


def test_posterior_concentrates_on_the_source_from_axis_readings():
    src = Source(x=3, y=8, height=2, emission_rate=10, wind_speed=4, stability="D")
    dataset, core = _core([src])
    policy = BayesPolicy(TaskInfo.from_core(core))
    cells = [(x, 8, 2) for x in (6, 7, 8, 9, 10, 11)] + [(11, 9, 2), (11, 8, 3)]
    rng = np.random.default_rng(0)
    field = dataset.fields[0]
    readings = [field[c] * (1 + 0.07 * rng.standard_normal()) for c in cells]
    state = _feed(policy, cells, readings)
    post = policy.cell_posterior(state)[0]
    assert int(post.argmax()) == _flat((3, 8, 2))
    assert post[_flat((3, 8, 2))] > 0.9


def test_zero_readings_remove_upwind_hypotheses():
    dataset, core = _core([Source(x=0, y=0, height=0, emission_rate=1, wind_speed=5, stability="F")])
    policy = BayesPolicy(TaskInfo.from_core(core))
    state = _feed(policy, [(8, 8, 4)], [0.0])
    post = policy.cell_posterior(state)[0]
    upwind = post[_flat((5, 8, 4))]  # every class's plume reaches (8, 8, 4) from here
    downwind = post[_flat((12, 8, 4))]  # cannot reach it: untouched
    assert upwind < 1e-3 * downwind


def test_a_zero_that_a_miss_explains_costs_a_hypothesis_the_miss_probability():
    """Soft zeros with misses (``belief.scores(miss=...)``): a hypothesis that explains no reading
    and would read far above a zero keeps the miss probability of its q range (two tracked
    bounds), not 1e-3 of the range; without misses it keeps the 1e-3."""
    cfg = BeliefConfig()
    q_lo, q_hi = cfg.log_q_range
    inside = q_lo + 2.0  # a bound on log q inside the prior's range
    st = Stats.empty(1, n_hyp=4)
    st.zb1[0] = [NEG, -inside, 100.0, 100.0]  # no bound; one inside; one far below the prior; two far below
    st.zb2[0] = [NEG, NEG, NEG, 90.0]
    args = (st, np.array([0]), np.zeros(1), np.zeros(1), cfg, np.log(0.05))
    with_miss, _ = B.scores(*args, miss=0.05)
    without, _ = B.scores(*args)
    width = q_hi - q_lo
    assert with_miss[0, 0] == pytest.approx(np.log(width)) and without[0, 0] == pytest.approx(np.log(width))
    assert without[0, 1] == pytest.approx(np.log(inside - q_lo))
    assert with_miss[0, 1] == pytest.approx(np.log(inside - q_lo + 0.05 * (q_hi - inside)), rel=1e-5)
    assert with_miss[0, 2] == pytest.approx(np.log(0.05 * width), rel=1e-5)
    assert with_miss[0, 3] == pytest.approx(np.log(0.05**2 * width), rel=1e-5)
    assert without[0, 2] == pytest.approx(np.log(1e-3)) and without[0, 3] == pytest.approx(np.log(1e-3))


def test_peak_is_each_hypothesis_largest_log_g_over_the_grid():
    """``PlumeLattice.peak``: the largest log g of every hypothesis over the grid's cells (a
    small grid, brute force), -inf where its plume never enters the grid (the last downwind
    plane)."""
    shape = (6, 5, 4)
    lattice = B.PlumeLattice(shape, 1.0, "briggs_rural", 0.0)
    every = lattice.table.take(lattice.base(lattice.coords)[:, None] + lattice.offsets[None, :])  # (cells, hyp)
    assert np.array_equal(lattice.peak(), every.max(axis=0))
    last_plane = lattice.coords[np.arange(lattice.n_hyp) % lattice.n_cells][:, 0] == shape[0] - 1
    assert np.isneginf(lattice.peak()[last_plane]).all() and np.isfinite(lattice.peak()[~last_plane]).all()


def test_a_positive_reading_outside_a_hypothesis_own_footprint_is_not_explained_by_it():
    """``fold_positive(reach=...)``: a reading where a hypothesis's log g lies further below its
    own peak than the reach counts as not reaching it (no residual cluster); inside the reach it
    folds as without one."""
    lattice = B.PlumeLattice(SHAPE, 1.0, "briggs_rural", 0.0)
    h = 3 * lattice.n_cells + _flat((2, 8, 1))  # class D, near the upwind edge, 1 m up
    near, far = np.array([[3, 8, 1]]), np.array([[15, 8, 1]])
    drop = lattice.peak()[h] - lattice.log_g_at(far[0], np.array(h))
    assert drop > 2.0 and lattice.peak()[h] - lattice.log_g_at(near[0], np.array(h)) < 1.0
    reach = -np.array([float(drop) - 1.0], np.float32)  # excludes the far cell, keeps the near one
    for cell, explained in ((near, True), (far, False)):
        gated, plain = Stats.empty(1, n_hyp=lattice.n_hyp), Stats.empty(1, n_hyp=lattice.n_hyp)
        B.fold_positive(lattice, gated, np.array([0]), cell, np.array([0.0], np.float32), reach=reach)
        B.fold_positive(lattice, plain, np.array([0]), cell, np.array([0.0], np.float32))
        assert np.isfinite(plain.lo[0, h])
        assert np.isfinite(gated.lo[0, h]) == explained
        if explained:
            assert gated.lo[0, h] == plain.lo[0, h] and gated.n[0, h] == plain.n[0, h] == 1


def _arrays(table, prefix=""):
    """Every per-row array of a row table and its nested tables, by dotted name."""
    out = {}
    for f in dataclasses.fields(table):
        value = getattr(table, f.name)
        if isinstance(value, np.ndarray):
            out[prefix + f.name] = value
        elif value is not None:
            out.update(_arrays(value, prefix + f.name + "."))
    return out


def test_row_tables_reset_and_select_every_field():
    """``RowTable``: reset_rows restores every array of every nested table to its start value in
    the given rows only, and subset takes the given rows of every array (the next-source
    belief too), so no field can be left out of either."""
    srcs = [
        Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C"),
        Source(x=6, y=11, height=5, emission_rate=5, wind_speed=2, stability="B"),
    ]
    _, core = _core(srcs, n_agents=2)
    policy = BayesPolicy(TaskInfo.from_core(core))
    fresh = _arrays(policy.initial_state(3))
    state = policy.initial_state(3)
    assert state.shadow is not None and "shadow.stats.lo" in fresh
    for arr in _arrays(state).values():  # every entry changed
        arr[...] = 7 if arr.dtype != bool else ~arr
    sub = state.subset(np.array([2, 0]))
    for name, arr in _arrays(sub).items():
        np.testing.assert_array_equal(arr, _arrays(state)[name][[2, 0]], err_msg=name)
    state.reset_rows(np.array([1]))
    for name, arr in _arrays(state).items():
        np.testing.assert_array_equal(arr[1], fresh[name][1], err_msg=name)
        assert not np.array_equal(arr[0], fresh[name][0]), name


def test_config_overrides_set_planner_and_belief_fields_and_refuse_unknown_ones():
    from plumetrace.errors import PlumetraceError

    config = with_overrides(BayesConfig(), ["probe_samples=2048", "belief.log_q_range=[-6.9, 6.9]"])
    assert config.probe_samples == 2048 and config.belief.log_q_range == (-6.9, 6.9)
    assert with_overrides(BayesConfig(), []) == BayesConfig()
    for bad in ("route_len=4", "belief.free_violations=true", "probe_samples"):
        with pytest.raises(PlumetraceError):
            with_overrides(BayesConfig(), [bad])
