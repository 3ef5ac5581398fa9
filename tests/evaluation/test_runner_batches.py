"""The runner: results independent of batch size, identical episodes for every policy, masking."""

import numpy as np
import pytest

from plumetrace.envs.sensors import SensorConfig
from plumetrace.evaluation.noise import EpisodeNoise, episode_readings, noise_levels
from plumetrace.evaluation.runner import make_suite_policy, run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate


@pytest.fixture(scope="module")
def setup():
    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))
    return dataset, make_suite(dataset, n_episodes=30, max_steps=150, seed=2)


@pytest.mark.parametrize("name", ["greedy", "cast_surge", "lawnmower", "oracle"])
def test_results_do_not_depend_on_batch_size(setup, name):
    dataset, suite = setup
    runs = [
        run_suite(make_suite_policy(name, suite, dataset), suite, dataset, batch_size=b, progress=False)
        for b in (30, 7, 1)
    ]
    for other in runs[1:]:
        for key in ("success", "steps", "reward", "found", "visited_share", "oracle_steps"):
            assert np.array_equal(getattr(runs[0], key), getattr(other, key)), key


@pytest.mark.parametrize("name", ["greedy", "bayes"])
def test_workers_give_the_same_results(setup, name):
    dataset, suite = setup
    one = run_suite(make_suite_policy(name, suite, dataset), suite, dataset, batch_size=8, progress=False)
    two = run_suite(make_suite_policy(name, suite, dataset), suite, dataset, batch_size=8, progress=False, workers=2)
    for key in ("success", "steps", "reward", "found", "visited_share"):
        assert np.array_equal(getattr(one, key), getattr(two, key)), key


def test_every_policy_sees_the_same_episodes(setup):
    dataset, suite = setup
    for name in ("random", "greedy"):
        res = run_suite(make_suite_policy(name, suite, dataset), suite, dataset, progress=False, record_paths=True)
        assert np.array_equal(np.stack([p[0] for p in res.paths]), suite.starts)
        assert all(len(p) == s + 1 for p, s in zip(res.paths, res.steps))
        assert np.array_equal(res.map_ids, suite.map_ids)


def test_finished_rows_are_masked(setup):
    dataset, suite = setup
    res = run_suite(make_suite_policy("oracle", suite, dataset), suite, dataset, progress=False)
    assert res.success.all() and np.array_equal(res.steps, res.oracle_steps)
    # return = +10 per source and -1 per step without a find; a finished row earns nothing more
    n_find_steps = res.reward - (-(res.steps.astype(float)))
    assert (res.reward <= 10 * dataset.n_sources).all() and (n_find_steps > 0).all()
    assert (res.found == dataset.n_sources).all()


def test_episode_noise_is_keyed_by_seed_and_step_not_by_batch():
    seeds = np.array([11, 22, 33, 44], dtype=np.int64)
    full = EpisodeNoise(seeds).at(5).standard_normal((4, 3))
    part = EpisodeNoise(seeds[2:]).at(5).standard_normal((2, 3))
    assert np.array_equal(full[2:], part)
    assert not np.array_equal(EpisodeNoise(seeds).at(6).standard_normal((4, 3)), full)
    z = EpisodeNoise(np.arange(20000)).at(1).standard_normal((20000, 2))
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1) < 0.03
    k = noise_levels(np.arange(5000), 0.05, 0.10)
    assert k.min() >= 0.05 and k.max() < 0.10 and abs(k.mean() - 0.075) < 0.002


def test_episode_readings_follow_the_sensor_model():
    conc = np.full((20000, 1), 2.0)
    k = np.full(20000, 0.1)
    r = episode_readings(SensorConfig(), conc, k, np.ones(20000), EpisodeNoise(np.arange(20000)).at(0))
    assert abs(r.mean() - 2.0) < 0.01 and abs(r.std() - 0.2) < 0.01
    ideal = episode_readings(SensorConfig.named("ideal"), conc, k, np.ones(20000), EpisodeNoise(np.arange(20000)))
    assert np.array_equal(ideal, conc)
    lossy = SensorConfig(miss_probability=0.25, detection_floor=1.0)
    r = episode_readings(lossy, np.tile([[0.5, 2.0]], (20000, 1)), k, np.ones(20000), EpisodeNoise(np.arange(20000)))
    assert (r[:, 0] == 0).all() and abs((r[:, 1] == 0).mean() - 0.25) < 0.02


def test_dropping_finished_rows_changes_nothing(setup):
    dataset, suite = setup
    for name in ("greedy", "spiral_surge"):
        policy = make_suite_policy(name, suite, dataset)
        a = run_suite(policy, suite, dataset, progress=False)
        b = run_suite(policy, suite, dataset, progress=False, record_paths=True)  # keeps every row, masked
        for key in ("success", "steps", "reward", "found", "visited_share"):
            assert np.array_equal(getattr(a, key), getattr(b, key)), (name, key)


@pytest.mark.parametrize("kwargs", [{}, {"valid_only": True}])
def test_random_walk_does_not_depend_on_the_batch_layout(setup, kwargs):
    """The random policy's results are the same in any batch layout (its draws are keyed per episode)."""
    dataset, suite = setup
    runs = [
        run_suite(
            make_suite_policy("random", suite, dataset, seed=3, **kwargs),
            suite,
            dataset,
            batch_size=b,
            progress=False,
            workers=w,
        )
        for b, w in ((30, 1), (7, 1), (1, 1), (8, 2))
    ]
    assert runs[0].layout == {"batch_size": 30, "workers": 1, "keyed_policy_draws": True}
    for other in runs[1:]:
        for key in ("success", "steps", "reward", "found", "visited_share"):
            assert np.array_equal(getattr(runs[0], key), getattr(other, key)), key
    other_seed = run_suite(
        make_suite_policy("random", suite, dataset, seed=4, **kwargs), suite, dataset, progress=False
    )
    assert not np.array_equal(other_seed.visited_share, runs[0].visited_share), "the policy seed still matters"


def test_episode_random_rows_are_independent():
    from plumetrace.evaluation.noise import EpisodeRandom

    seeds = np.array([5, 6, 7, 8], dtype=np.int64)
    full = EpisodeRandom(seeds, salt=9).at(3)
    a, b = full.integers(6, size=(4, 2)), full.random((4, 2, 6))
    part = EpisodeRandom(seeds, salt=9).at(3).select(np.array([1, 3]))
    np.testing.assert_array_equal(part.integers(6, size=(2, 2)), a[[1, 3]])
    np.testing.assert_array_equal(part.random((2, 2, 6)), b[[1, 3]])
    many = EpisodeRandom(np.arange(20000), salt=1).at(0).integers(6, size=(20000, 2))
    assert many.min() == 0 and many.max() == 5 and abs(np.bincount(many.ravel()) / 40000 - 1 / 6).max() < 0.01
    assert not np.array_equal(
        EpisodeRandom(seeds, salt=10).at(3).random((4, 2)), EpisodeRandom(seeds, salt=9).at(3).random((4, 2))
    )


def test_a_policy_without_select_rows_is_refused_in_one_line(setup):
    """select_rows is part of the policy protocol: the runner refuses a policy without it before
    running anything, with a PlumetraceError that names the policy's class."""
    from plumetrace.errors import PlumetraceError

    dataset, suite = setup

    class NoSelect:
        def initial_state(self, n_envs):
            return None

        def act(self, observation, state, episode_start, env_state=None):
            return np.zeros((observation.shape[0], suite.n_agents), dtype=np.int64), state

    with pytest.raises(PlumetraceError, match="policy NoSelect has no select_rows"):
        run_suite(NoSelect(), suite, dataset, progress=False)
