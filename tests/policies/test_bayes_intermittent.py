"""The Bayesian planner's intermittent likelihood (policies/bayes/intermittent.py): its tables
against the steady plume and against puffs, its closed-form score against a brute-force
integral, and readings of a puff plume that the steady likelihood wrongly rules the source out
on while the intermittent one keeps it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.moving import moving_plume
from plumetrace.errors import PlumetraceError
from plumetrace.physics import Source
from plumetrace.physics.plume import single_plume
from plumetrace.physics.puff_field import puff_concentration
from plumetrace.physics.puffs import PuffConfig, puff_init, puff_step
from plumetrace.policies.base import TaskInfo
from plumetrace.policies.bayes import BayesConfig, BayesPolicy, evidence
from plumetrace.policies.bayes import belief as B
from plumetrace.policies.bayes.config import IntermittentConfig, with_overrides
from plumetrace.policies.bayes.intermittent import hit_tables, meander_variance_factor
from plumetrace.scenarios import from_sources

SHAPE = (16, 16, 16)
MEANDER, MEANDER_TIME, SHARE = 10.0, 5.0, 1e-3
PUFFS = PuffConfig(
    time_step=0.25, puffs_per_step=2, lifetime=12, cull_distance=25, meander=MEANDER, meander_time=MEANDER_TIME
)


def _config(likelihood="intermittent", **kw) -> BayesConfig:
    told = dict(meander=MEANDER, meander_time=MEANDER_TIME, relative_threshold=SHARE)
    return BayesConfig(likelihood=likelihood, intermittent=IntermittentConfig(**{**told, **kw}))


def _task(src):
    dataset = from_sources([src])
    return dataset, TaskInfo.from_core(PlumeCore(dataset, EnvConfig(n_agents=1, max_steps=200)))


def _puff_readings(src, dataset, path, seed):
    """Paper-sensor readings of a puff plume along ``path`` (one puff step per cell), zero below
    ``SHARE`` of the map's steady peak (as envs/moving.py thresholds them)."""
    x, y, z = dataset.grid.points()
    threshold = SHARE * single_plume(src, x, y, z).max()
    state = puff_init(PUFFS, [src], 0.0, 1, np.random.default_rng(seed))
    for _ in range(PUFFS.age_slots):  # a developed plume
        puff_step(state, PUFFS)
    noise = np.random.default_rng(seed + 1000)
    out = []
    for cell in path:
        puff_step(state, PUFFS)
        c = puff_concentration(state, np.array([[cell]], dtype=np.float64))[0, 0]
        out.append(0.0 if c < threshold else c * (1 + 0.05 * noise.standard_normal()))
    return out


def _posterior(task, config, path, readings):
    policy = BayesPolicy(task, config=config)
    state = policy.initial_state(1)
    for t, (cell, y) in enumerate(zip(path, readings)):
        obs = np.array([[y, *cell, 0.0]]) if task.observe_found_count else np.array([[y, *cell]])
        _, state = policy.act(obs, state, np.array([t == 0]))
    return policy.cell_posterior(state)[0]


def test_without_meander_the_mean_field_is_the_steady_plume_and_a_hit_its_footprint():
    log_mean, log_hit, log_miss = hit_tables(
        SHAPE, 1.0, "briggs_rural", 0.0, meander=0.0, meander_time=5.0, wind_speed=5.0,
        relative_threshold=SHARE, hit_max=0.9,
    )  # fmt: skip
    steady = B.unit_plume_table(SHAPE, 1.0, "briggs_rural", 0.0).astype(np.float64)
    finite = np.isfinite(steady)
    np.testing.assert_allclose(log_mean[finite], steady[finite], rtol=1e-5, atol=1e-4)
    assert np.array_equal(np.isfinite(log_mean), finite)
    # a hit exactly where the steady plume reads at least the share of its class's peak (per H)
    peak = np.where(finite, steady, -np.inf).max(axis=(1, 2, 3), keepdims=True)
    above = finite & (steady > peak + math.log(SHARE) + 1e-3)
    below = finite & (steady < peak + math.log(SHARE) - 1e-3)
    assert np.allclose(log_hit[above], math.log(0.9)) and np.isneginf(log_hit[below]).all()
    assert np.allclose(log_miss[above], math.log(0.1)) and (log_miss[below] == 0).all()


def test_meander_spread_is_the_frozen_heading_limit_shrunk_by_taylors_factor():
    s = math.radians(10.0)
    frozen = 0.5 * (1 - math.exp(-2 * s * s))
    assert frozen == pytest.approx(math.sin(s) ** 2, rel=0.02)  # about (d sin(meander))^2
    d = np.array([1e-3, 5.0, 50.0])
    f = meander_variance_factor(d, 10.0, 5.0, 5.0)  # travel times 2e-4 s, 1 s, 10 s against 5 s
    x = d / 25.0
    assert f[0] == pytest.approx(frozen, rel=1e-4)
    np.testing.assert_allclose(f[1:], frozen * 2 * (x[1:] - 1 + np.exp(-x[1:])) / x[1:] ** 2, rtol=1e-12)
    assert meander_variance_factor(d, 10.0, math.inf, 5.0) == pytest.approx(frozen)


def test_hit_probability_and_mean_match_a_puff_plume():
    """The tables against a simulated puff plume (class D, 4 m/s, source 3 m up): the share of
    steps above the threshold and the time average at receptors 9 m downwind, on and off the
    centre line. Tolerance 0.06 absolute on the hit rate: the sampling error of 12,800 correlated
    steps (the heading's correlation time is 20 steps, so about 640 independent ones: sd up to
    0.02 near 0.5, three sd) and 15 % on the mean for the same reason."""
    src = Source(x=2.0, y=8.0, height=3.0, emission_rate=10.0, wind_speed=4.0, stability="D")
    cfg = PuffConfig(
        time_step=0.25, puffs_per_step=2, lifetime=8, cull_distance=20, meander=MEANDER, meander_time=MEANDER_TIME
    )
    E, T = 32, 400
    state = puff_init(cfg, [src], 0.0, E, np.random.default_rng(7))
    for _ in range(cfg.age_slots):
        puff_step(state, cfg)
    offsets = np.array([0, 1, 2, 3])
    points = np.zeros((E, len(offsets), 3))
    points[:, :, 0], points[:, :, 1], points[:, :, 2] = 11.0, 8.0 + offsets, 3.0
    conc = []
    for _ in range(T):
        puff_step(state, cfg)
        conc.append(puff_concentration(state, points))
    conc = np.concatenate(conc)  # (T E, 4)
    q = src.emission_rate / src.wind_speed
    steady = B.unit_plume_table(SHAPE, 1.0, "briggs_rural", 0.0)
    threshold = SHARE * q * np.exp(float(steady[3, :, :, :, 3].max()))
    log_mean, log_hit, _ = hit_tables(
        SHAPE, 1.0, "briggs_rural", 0.0, meander=MEANDER, meander_time=MEANDER_TIME, wind_speed=4.0,
        relative_threshold=SHARE, hit_max=1.0,
    )  # fmt: skip
    want_hit = np.exp(log_hit[3, 9 + 15, offsets + 15, 3, 3])
    want_mean = q * np.exp(log_mean[3, 9 + 15, offsets + 15, 3, 3])
    np.testing.assert_allclose((conc >= threshold).mean(axis=0), want_hit, atol=0.06)
    np.testing.assert_allclose(conc.mean(axis=0), want_mean, rtol=0.15)
    assert want_hit[0] > 0.6 and want_hit[3] < 0.3  # intermittent on the centre line, rarer off it


def test_score_is_the_closed_form_of_the_hurdle_likelihood():
    """One hypothesis's score after zeros and positives (``score_kernel``) against the hurdle
    model summed and integrated over log q by brute force."""
    src = Source(x=3, y=8, height=3, emission_rate=10, wind_speed=4, stability="D")
    _, task = _task(src)
    policy = BayesPolicy(task, config=_config())
    m = policy.model
    cells = [(7, 8, 3), (7, 9, 3), (9, 8, 3), (9, 7, 3), (11, 8, 4), (12, 8, 3)]
    ys = [0.9, 0.0, 0.0, 0.12, 0.3, 0.0]
    state = policy.initial_state(1)
    for t, (cell, y) in enumerate(zip(cells, ys)):
        _, state = policy.act(np.array([[y, *cell, 0.0]]), state, np.array([t == 0]))
    score = evidence.score(m, state.belief, state.history, np.array([0]), mask_visited=False)[0]
    hm, L = m.hit, m.lattice
    q_lo, q_hi = m.config.belief.log_q_range
    s, le = hm.spread, m.config.belief.log_else_one  # one source: a reading it misses costs log_else_one
    mu = np.linspace(q_lo, q_hi, 200_001)
    for h in (3 * L.n_cells + L.flat(np.array([3, 8, 3])), 2 * L.n_cells + L.flat(np.array([4, 8, 2]))):
        k = L.base(np.array(cells)) + L.offsets[h]
        z, dev, n_else = 0.0, [], 0
        for y, lh, lm, lc in zip(ys, hm.log_hit[k], hm.log_miss[k], hm.log_cond[k]):
            if y == 0:
                z += float(lm)
            elif lh >= le + math.log(s * math.sqrt(2 * math.pi)):
                z += float(lh)
                dev.append(math.log(y) - float(lc))
            else:
                n_else += 1
        assert dev  # the hypothesis explains some positive reading
        dens = np.sum([-0.5 * ((d - mu) / s) ** 2 - math.log(s * math.sqrt(2 * math.pi)) for d in dev], axis=0)
        top = dens.max()
        integral = top + math.log(np.trapezoid(np.exp(dens - top), mu) / (q_hi - q_lo))
        assert score[0, h] == pytest.approx(z + integral + n_else * le, abs=2e-3)


@pytest.mark.parametrize("seed", [3, 4])
def test_zeros_inside_the_mean_plume_rule_the_source_out_under_the_steady_likelihood_only(seed):
    """Puff readings (zeros and all) on two crosswind sweeps and a walk up the centre line:
    the steady likelihood takes a zero where a hypothesis predicts a clear value as ruling it
    out and puts next to no mass on the true source's cell; the intermittent one keeps it among
    the most likely cells."""
    src = Source(x=3, y=8, height=3, emission_rate=10, wind_speed=4, stability="D")
    dataset, task = _task(src)
    path = (
        [(7, y, 3) for y in range(3, 14)]
        + [(10, y, 3) for y in range(13, 2, -1)]
        + [(x, 8, 3) for x in range(10, 4, -1)]
    )
    readings = _puff_readings(src, dataset, path, seed)
    n_zero, n_pos = sum(r == 0 for r in readings), sum(r > 0 for r in readings)
    assert n_zero >= 5 and n_pos >= 5  # an intermittent record: both kinds
    true = int(np.ravel_multi_index((3, 8, 3), SHAPE))
    steady = _posterior(task, _config("steady"), path, readings)
    intermittent = _posterior(task, _config(), path, readings)
    assert steady[true] < 1e-6
    assert intermittent[true] > 1e-3 and int((intermittent > intermittent[true]).sum()) < 20
    # the true source's neighbourhood holds the intermittent belief's mass
    near = np.zeros(SHAPE, bool)
    near[1:6, 6:11, 1:6] = True
    assert intermittent[near.ravel()].sum() > 0.5


def test_default_follows_the_plume_and_settings_are_checked():
    src = Source(x=3, y=8, height=3, emission_rate=10, wind_speed=4, stability="D")
    dataset, task = _task(src)
    assert BayesConfig().likelihood == "auto" and BayesPolicy(task).model.hit is None
    moving = TaskInfo.from_core(PlumeCore(dataset, EnvConfig(n_agents=1, max_steps=200, puffs=moving_plume(dataset))))
    assert BayesPolicy(moving).model.hit is not None  # auto: intermittent on a moving plume
    assert BayesPolicy(moving, config=BayesConfig(likelihood="steady")).model.hit is None
    config = with_overrides(BayesConfig(), ['likelihood="intermittent"', "intermittent.spread=1.2"])
    assert config.likelihood == "intermittent" and config.intermittent.spread == 1.2
    for bad in (dict(likelihood="puffs"),):
        with pytest.raises(PlumetraceError):
            BayesConfig(**bad)
    for bad in (dict(hit_max=1.0), dict(spread=0.0), dict(meander=95.0), dict(relative_threshold=1.5)):
        with pytest.raises(PlumetraceError):
            IntermittentConfig(**bad)
    with pytest.raises(PlumetraceError, match="relative detection threshold"):  # a steady task tells none
        BayesPolicy(task, config=BayesConfig(likelihood="intermittent"))


def _two_source_task():
    strong = Source(x=3, y=8, height=3, emission_rate=20, wind_speed=4, stability="F")
    weak = Source(x=2, y=3, height=10, emission_rate=5, wind_speed=6, stability="A")
    return TaskInfo.from_core(PlumeCore(from_sources([strong, weak]), EnvConfig(n_agents=1, max_steps=200)))


def test_a_higher_threshold_level_narrows_the_footprint_and_one_source_keeps_one_level():
    """The second threshold level (``peak_ratio`` times the share: the map's peak is another
    source's) has a smaller hit probability everywhere, strictly smaller somewhere, and weights
    1 / M and 1 - 1 / M; with one source, or peak_ratio = 1, there is one level."""
    m = BayesPolicy(_two_source_task(), config=_config(peak_ratio=10.0)).model
    hm = m.hit
    assert hm.two_levels
    finite = np.isfinite(hm.log_hit)
    assert (hm.log_hit_high <= hm.log_hit + 1e-6).all()
    assert (hm.log_hit_high[finite] < hm.log_hit[finite] - 0.1).mean() > 0.05
    assert np.exp(hm.log_weights) == pytest.approx([0.5, 0.5])
    single = BayesPolicy(_two_source_task(), config=_config()).model.hit  # the default: one level
    assert single.log_weights == (0.0, -math.inf) and not single.two_levels
    src = Source(x=3, y=8, height=3, emission_rate=10, wind_speed=4, stability="D")
    one = BayesPolicy(_task(src)[1], config=_config(peak_ratio=10.0))
    assert one.model.hit.log_weights == (0.0, -math.inf)
    with pytest.raises(PlumetraceError, match="peak_ratio"):
        IntermittentConfig(peak_ratio=0.5)


def test_zeros_are_scored_at_either_threshold_level_for_the_whole_episode():
    """Zeros only: a hypothesis's score is log(w1 prod(1 - p1) + w2 prod(1 - p2)) over the
    readings (the level fixed over the episode, not drawn per reading), so zeros inside the
    own-threshold footprint but outside the higher level's cost a weak source at most log 2."""
    task = _two_source_task()
    policy = BayesPolicy(task, config=_config(peak_ratio=10.0))
    m = policy.model
    cells = [(5, 3, 10), (6, 3, 10), (6, 4, 10), (7, 3, 9), (8, 2, 10), (9, 3, 11), (10, 3, 10)]
    state = policy.initial_state(1)
    for t, cell in enumerate(cells):
        _, state = policy.act(np.array([[0.0, *cell, 0.0]]), state, np.array([t == 0]))
    score = evidence.score(m, state.belief, state.history, np.array([0]), mask_visited=False)[0]
    hm, L = m.hit, m.lattice
    k = L.base(np.array(cells))
    w1, w2 = np.exp(hm.log_weights)
    weak = 0 * L.n_cells + L.flat(np.array([2, 3, 10]))  # class A at the weak source's cell
    for h in (weak, 3 * L.n_cells + L.flat(np.array([3, 3, 10]))):
        z1 = float(np.sum(hm.log_miss[k + L.offsets[h]], dtype=np.float64))
        z2 = float(np.sum(hm.log_miss_high[k + L.offsets[h]], dtype=np.float64))
        assert score[0, h] == pytest.approx(math.log(w1 * math.exp(z1) + w2 * math.exp(z2)), abs=1e-4)
    z1 = float(np.sum(hm.log_miss[k + L.offsets[weak]], dtype=np.float64))
    assert z1 < -5 and score[0, weak] > z1 + 3  # the own level alone would all but rule it out
