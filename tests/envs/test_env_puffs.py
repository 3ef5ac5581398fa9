"""The moving plume (puffs) in the env: per-episode determinism in every batch layout and shell,
the anemometer, readings that are zero off a puff, suites that replay the same puffs."""

from __future__ import annotations

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.moving import episode_puff_rngs, moving_plume, spin_up_steps
from plumetrace.errors import PlumetraceError
from plumetrace.physics.puffs import PuffConfig, puff_step
from plumetrace.scenarios import default_dataset


@pytest.fixture(scope="module")
def maps():
    return default_dataset()


def _core(maps, meander=10.0, n_agents=2, **kw):
    return PlumeCore(maps, EnvConfig(n_agents=n_agents, puffs=moving_plume(maps, meander=meander), **kw))


def _run(core, map_index, starts, seeds, actions, rng_seed=0):
    """Readings (T + 1, E, N) of episodes run together from the given starts and puff seeds."""
    rng = np.random.default_rng(rng_seed)
    state = core.reset(
        len(map_index), rng, map_index=map_index, starts=starts, noise_k=np.zeros(len(map_index)),
        puff_rngs=episode_puff_rngs(seeds),
    )  # fmt: skip
    out = [core.concentration(state)]
    for a in actions:
        core.step(state, a, rng)
        out.append(core.concentration(state))
    return np.stack(out)


def test_an_episode_reads_the_same_alone_and_in_a_batch(maps):
    core = _core(maps)
    rng = np.random.default_rng(5)
    E, T = 4, 30
    map_index = rng.integers(len(core.map_ids), size=E)
    starts = rng.integers(0, 16, size=(E, 2, 3))
    seeds = rng.integers(2**62, size=E)
    actions = rng.integers(6, size=(T, E, 2))
    together = _run(core, map_index, starts, seeds, actions)
    for e in range(E):
        alone = _run(core, map_index[e : e + 1], starts[e : e + 1], seeds[e : e + 1], actions[:, e : e + 1])
        np.testing.assert_array_equal(alone[:, 0], together[:, e])
    assert (together > 0).any(), "some drone should meet a puff"


def test_an_episode_started_by_autoreset_matches_a_fresh_one(maps):
    """A row reset mid-batch sits elsewhere in its ring of puff slots than its neighbours: its
    puffs and readings must still be those of the same episode started alone."""
    core = _core(maps)
    rng = np.random.default_rng(0)
    state = core.reset(3, rng)
    for _ in range(7):
        core.step(state, np.zeros((3, 2), dtype=np.int64), rng)
    starts = np.array([[[2, 8, 3], [6, 8, 2]]])
    seeds = [12345]
    mask = np.array([False, True, False])
    core.reset_where(state, mask, rng, map_index=[3], starts=starts, puff_rngs=episode_puff_rngs(seeds))
    fresh = core.reset(1, np.random.default_rng(9), map_index=[3], starts=starts, puff_rngs=episode_puff_rngs(seeds))
    for _ in range(300):  # past one noise block of the wind: the redraws must follow the episode too
        np.testing.assert_array_equal(core.concentration(state)[1], core.concentration(fresh)[0])
        np.testing.assert_array_equal(state.puffs.direction[1], fresh.puffs.direction[0])
        core.step(state, np.zeros((3, 2), dtype=np.int64), rng)
        core.step(fresh, np.zeros((1, 2), dtype=np.int64), rng)


def test_the_anemometer_wanders_with_meander_and_not_without(maps):
    for meander, wanders in ((0.0, False), (15.0, True)):
        core = _core(maps, meander=meander)
        rng = np.random.default_rng(1)
        state = core.reset(8, rng)
        headings = [core.wind_heading(state)]
        for _ in range(40):
            core.step(state, rng.integers(6, size=(8, 2)), rng)
            headings.append(core.wind_heading(state))
        deviation = (np.stack(headings) - maps.config.wind_direction + 180.0) % 360.0 - 180.0
        assert bool(np.abs(deviation).max() > 1.0) is wanders


def test_readings_are_intermittent_on_the_mean_plume(maps):
    """On cells where the steady plume is well above the threshold, a drone parked there reads
    zero some of the time (between puffs) and positive some of the time."""
    core = _core(maps, meander=15.0, n_agents=1)
    m = 3
    field = core.fields[m]
    lit = np.flatnonzero(field > 0.05 * field.max())
    cells = np.stack(np.unravel_index(lit, tuple(core.grid_shape)), axis=-1)[:, None, :]
    rng = np.random.default_rng(2)
    state = core.reset(len(cells), rng, map_index=np.full(len(cells), m), starts=cells)
    hits = np.zeros(len(cells))
    T = 200
    for _ in range(T):  # the drones stay parked: only the puffs move
        hits += core.concentration(state)[:, 0] > 0
        puff_step(state.puffs, core.config.puffs)
    share = hits / T
    assert share.max() > 0.5
    assert share.min() < 1.0
    assert ((share > 0) & (share < 1)).mean() > 0.5


def test_the_plume_is_developed_at_the_first_reading(maps):
    core = _core(maps)
    state = core.reset(2, np.random.default_rng(0))
    assert (state.puffs.steps == spin_up_steps(core.config.puffs)).all()
    p = state.puffs
    reach = np.where(p.alive, np.hypot(p.x - p.source_x[..., None], p.y - p.source_y[..., None]), 0.0)
    assert (reach.max(axis=-1) > 0.8 * core.config.puffs.cull_distance).all()  # every source's puffs have left the grid


def test_puffs_must_use_the_maps_scheme(maps):
    other = "pasquill_gifford" if maps.config.scheme != "pasquill_gifford" else "briggs_rural"
    with pytest.raises(PlumetraceError, match="scheme"):
        PlumeCore(maps, EnvConfig(puffs=moving_plume(maps, scheme=other)))


def test_bad_plume_arguments_are_one_line_errors(maps):
    from plumetrace.envs.gym_env import PlumeTraceEnv

    with pytest.raises(PlumetraceError, match="plume 'smoke' is not one of steady, puff"):
        PlumeTraceEnv(plume="smoke")
    with pytest.raises(PlumetraceError, match="relative_threshold"):
        PuffConfig(relative_threshold=1.5)


def test_gymnasium_and_pettingzoo_checks_pass_on_the_moving_plume():
    from gymnasium.utils.env_checker import check_env
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    from plumetrace.envs.gym_env import PlumeTraceEnv
    from plumetrace.envs.parallel_env import PlumeTraceParallelEnv

    env = PlumeTraceEnv(plume="puff", max_steps=50)
    check_env(env, skip_render_check=True)
    _, info = env.reset(seed=3)
    assert 0.0 <= info["wind_heading"] < 360.0
    parallel_api_test(PlumeTraceParallelEnv(plume="puff", max_steps=50), num_cycles=20)
    parallel_seed_test(lambda: PlumeTraceParallelEnv(plume="puff", max_steps=50))


def test_the_gymnasium_env_and_the_core_read_the_same_puffs():
    from plumetrace.envs.gym_env import PlumeTraceEnv

    a, b = PlumeTraceEnv(plume="puff"), PlumeTraceEnv(plume="puff")
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    np.testing.assert_array_equal(oa, ob)
    rng = np.random.default_rng(0)
    for _ in range(40):
        act = rng.integers(6, size=2)
        oa = a.step(act)[0]
        ob = b.step(act)[0]
        np.testing.assert_array_equal(oa, ob)


@pytest.mark.parametrize(
    ("sensor", "overrides", "wind"),
    [
        ("paper", {}, None),
        ("realistic", {}, None),
        ("ideal", {"speed_meander": 0.3, "puffs_per_step": 3, "threshold": 1e-4}, None),
        ("paper", {}, 200.0),
    ],
)
def test_the_gymnasium_env_steps_the_puffs_as_the_core(maps, sensor, overrides, wind):
    """The Gymnasium env reads the moving plume through its one-episode path (envs/moving.py
    OneEpisodePuffs); the core at E = 1 with the same seed and actions gives the same
    observations, rewards, flags, anemometer and puffs, bit for bit, over several episodes and
    past a redraw of an episode's wind noise (300 steps from a spin-up of 56); also on maps whose
    mean wind is turned (the anemometer's heading made in Python floats)."""
    from plumetrace.envs.build import EnvSettings, build_core
    from plumetrace.envs.gym_env import PlumeTraceEnv
    from plumetrace.scenarios import GeneratorConfig, GridConfig, generate

    if wind is not None:
        maps = generate(
            GeneratorConfig(grid=GridConfig(nx=10, ny=10, nz=5), n_maps=4, n_train=2, wind_direction=wind, seed=2)
        )
    kwargs = dict(dataset=maps, sensor=sensor, max_steps=300, plume=moving_plume(maps, meander=20.0, **overrides))
    env = PlumeTraceEnv(**kwargs)
    core = build_core(EnvSettings(**kwargs))
    assert env.episode.through_core is (env.episode._puffs is None)
    rng = np.random.default_rng(11)
    actions = np.random.default_rng(0)
    obs, info = env.reset(seed=11)
    state = core.reset(1, rng)
    ends, steps = 0, 0
    while ends < 3 or steps < 400:
        np.testing.assert_array_equal(obs, core.observation(state)[0])
        assert info["wind_heading"] == core.wind_heading(state)[0]
        action = actions.integers(6, size=2)
        obs, reward, terminated, truncated, info = env.step(action)
        ref = core.step(state, action[None], rng)
        assert (reward, terminated, truncated) == (ref[0][0], ref[1][0], ref[2][0])
        np.testing.assert_array_equal(env.state.readings, state.readings)
        steps += 1
        if terminated or truncated:
            for name in ("x", "y", "alive", "culled", "direction", "noise", "steps"):
                np.testing.assert_array_equal(getattr(env.state.puffs, name), getattr(state.puffs, name))
            ends += 1
            obs, info = env.reset()
            state = core.reset(1, rng)
    assert ends >= 1 and steps >= 400
