"""Sensor models: the paper's multiplicative noise, and the realistic options."""

import numpy as np
import pytest
from scipy import stats

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.sensors import SensorConfig, standard_normal


def test_standard_normal_is_standard_normal():
    z = standard_normal(np.random.default_rng(0), (300, 333)).astype(np.float64)
    assert z.shape == (300, 333)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1) < 0.01
    assert stats.kstest(z.ravel(), "norm").pvalue > 1e-3
    assert np.abs(z).max() < 6  # the bound the observation space relies on
    assert standard_normal(np.random.default_rng(0), 7).shape == (7,)


def test_paper_noise_is_relative_with_per_episode_level():
    sensor = SensorConfig.named("paper")
    rng = np.random.default_rng(1)
    k = sensor.draw_noise_level(1000, rng)
    assert k.min() >= 0.05 and k.max() <= 0.10 and k.std() > 0.01
    conc = np.full((4, 20000), 3.0)
    noise_k = np.array([0.05, 0.07, 0.09, 0.10])
    reading = sensor.read(conc, noise_k, None, rng)
    rel = reading / conc - 1
    np.testing.assert_allclose(rel.std(axis=1), noise_k, rtol=0.03)
    np.testing.assert_allclose(rel.mean(axis=1), 0, atol=0.003)
    assert (sensor.read(np.zeros((2, 5)), noise_k[:2], None, rng) == 0).all()


def test_readings_are_fresh_each_step_and_never_negative(small_dataset):
    core = PlumeCore(small_dataset, EnvConfig(n_agents=1, sensor=SensorConfig(noise_low=3.0, noise_high=3.0)))
    rng = np.random.default_rng(2)
    field = core.fields[0]
    cell = np.unravel_index(field.argmax(), small_dataset.grid.shape)
    state = core.reset(1, rng, map_index=[0], starts=[[[cell[0], cell[1], cell[2]]]])
    readings = []
    for _ in range(200):  # x+ then x- back and forth: same two cells
        core.step(state, np.array([[1 if len(readings) % 2 == 0 else 0]]), rng)
        readings.append(state.readings[0, 0])
    readings = np.array(readings)
    assert (readings >= 0).all()
    assert (readings == 0).any(), "k = 3 noise pushes some readings below 0, which clip to 0"
    assert len(np.unique(readings[readings > 0])) > 90, "a fresh error at every reading"


def test_detection_floor_background_and_misses():
    rng = np.random.default_rng(3)
    conc = np.concatenate([np.full((1, 50000), 1e-4), np.full((1, 50000), 10.0)])
    k = np.zeros(2)
    floored = SensorConfig(noise_low=0, noise_high=0, detection_floor=1e-3).read(conc, k, None, rng)
    assert (floored[0] == 0).all() and (floored[1] == 10).all()
    relative = SensorConfig(noise_low=0, noise_high=0, relative_floor=0.5).read(conc, k, np.array([1.0, 30.0]), rng)
    assert (relative[0] == 0).all() and (relative[1] == 0).all()
    background_only = SensorConfig(noise_low=0, noise_high=0, background_std=0.5)
    background = background_only.read(np.zeros((1, 50000)), k[:1], None, rng)
    assert (background >= 0).all() and 0.4 < (background > 0).mean() < 0.6
    assert abs(background[background > 0].mean() - 0.5 * np.sqrt(2 / np.pi)) < 0.01  # half-normal
    missed = SensorConfig(miss_probability=0.2).read(conc[1:], np.array([0.05]), None, rng)
    assert abs((missed == 0).mean() - 0.2) < 0.01


def test_named_models():
    assert SensorConfig.named("paper") == SensorConfig()
    ideal = SensorConfig.named("ideal")
    conc = np.array([[0.0, 1.5, 7.0]])
    np.testing.assert_array_equal(
        ideal.read(conc, ideal.draw_noise_level(1, np.random.default_rng(0)), None, np.random.default_rng(0)), conc
    )
    realistic = SensorConfig.named("realistic")
    assert realistic.relative_floor > 0 and realistic.miss_probability > 0


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"noise_low": -0.1}, "noise_low=-0.1"),
        ({"noise_high": float("nan")}, "noise_high=nan"),
        ({"noise_low": 0.2, "noise_high": 0.1}, "noise_low=0.2"),
        ({"background_std": -1.0}, "background_std=-1.0"),
        ({"miss_probability": 1.0}, "miss_probability=1.0"),
        ({"detection_floor": "a"}, "detection_floor='a'"),
    ],
)
def test_bad_sensor_values_are_named(kwargs, word):
    from plumetrace.errors import PlumetraceError

    with pytest.raises(PlumetraceError, match=word.replace("[", r"\[")):
        SensorConfig(**kwargs)


@pytest.mark.parametrize("model", ["paper", "ideal"])
def test_plain_python_readings_equal_the_batched_sensor(model):
    """The one-episode path's readings (SensorConfig.read_plain) are the batched read's, draw for draw."""
    sensor = SensorConfig.named(model)
    assert sensor.plain and not SensorConfig.named("realistic").plain
    conc = np.random.default_rng(0).random((200, 3)) * np.array([0.0, 1e-6, 2.0])
    k = np.full(1, 0.08)
    fast, batched = np.random.default_rng(4), np.random.default_rng(4)
    for row in conc:
        expected = sensor.read(row[None], k, None, batched)[0]
        assert sensor.read_plain(row.tolist(), 0.08, fast) == expected.tolist()
