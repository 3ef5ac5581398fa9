"""Per-episode sensor noise that does not depend on how episodes are batched.

The core draws sensor noise from the Generator it is given, over the whole batch, so an
episode's noise would depend on which other episodes share its batch. For evaluation the runner
therefore recomputes every reading itself with ``episode_readings``: the same sensor model as
``SensorConfig.read`` (same order of operations: multiplicative noise k*C*z, additive background,
clip at 0, floor, missed readings), but with every draw a hash of (episode noise seed, step,
draw number, element) from ``EpisodeNoise``, a counter-based stream.

Invariant (tested): an episode's readings are a function of its own suite entry and its own
trajectory only. A deterministic policy therefore gives identical results for any batch size; a
stochastic policy's own draws come from its Generator and follow the batch layout.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_STEP = np.uint64(0xD1B54A32D192ED03)
_CALL = np.uint64(0x8CB92BA72F3D8DD7)
_LEVEL_STEP = 2**40  # a step index no episode reaches: used for the per-episode noise level k


def splitmix64(x: np.ndarray) -> np.ndarray:
    """The SplitMix64 finaliser, elementwise on uint64 (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def _uniform53(h: np.ndarray) -> np.ndarray:
    """uint64 hashes -> floats in [0, 1)."""
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 2**53)


class EpisodeNoise:
    """Draws keyed by episode seed, step and draw number; rows are episodes."""

    def __init__(self, seeds: np.ndarray):
        self.seeds = splitmix64(np.asarray(seeds).astype(np.uint64))
        self.step = 0

    def at(self, step: int) -> EpisodeNoise:
        """Key the following draws to ``step`` (0 = the readings at reset)."""
        self.step = int(step)
        return self

    def _hashes(self, shape, draw: int) -> np.ndarray:
        shape = tuple(shape)
        assert shape[0] == self.seeds.shape[0], "EpisodeNoise draws must have the episode rows first"
        with np.errstate(over="ignore"):
            key = splitmix64(self.seeds ^ (np.uint64(self.step) * _STEP + np.uint64(draw) * _CALL))
            width = int(np.prod(shape[1:], dtype=np.int64))
            counters = np.arange(width, dtype=np.uint64) * _GOLDEN
            return splitmix64(key[:, None] + counters[None, :])

    def random(self, shape, draw: int = 0) -> np.ndarray:
        """Uniform [0, 1) draws of ``shape``; ``draw`` names independent draws within a step."""
        return _uniform53(self._hashes(shape, draw)).reshape(shape)

    def standard_normal(self, shape, draw: int = 0) -> np.ndarray:
        """Standard normal draws of ``shape`` (Box-Muller on the two 32-bit halves of one hash)."""
        h = self._hashes(shape, draw)
        u1 = 1.0 - (h >> np.uint64(32)).astype(np.float64) * (1.0 / 2**32)  # (0, 1]
        u2 = (h & np.uint64(0xFFFFFFFF)).astype(np.float64) * (1.0 / 2**32)
        return (np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)).reshape(shape)


def noise_levels(seeds: np.ndarray, low: float, high: float) -> np.ndarray:
    """Per-episode relative noise level k ~ U(low, high), fixed by each episode's seed."""
    u = EpisodeNoise(seeds).at(_LEVEL_STEP).random((len(seeds), 1))[:, 0]
    return low + (high - low) * u


def episode_readings(
    sensor, concentration: np.ndarray, noise_k: np.ndarray, field_max: np.ndarray, noise: EpisodeNoise
) -> np.ndarray:
    """Readings (E, N) for true concentrations (E, N), as ``SensorConfig.read`` defines them,
    with ``noise`` (already keyed to the step) as the source of every draw."""
    shape = concentration.shape
    if sensor.noise_high > 0:
        reading = concentration * (1.0 + noise_k[:, None] * noise.standard_normal(shape, draw=0))
    else:
        reading = concentration.astype(np.float64)
    if sensor.background_std > 0:
        reading = reading + sensor.background_std * noise.standard_normal(shape, draw=1)
    np.maximum(reading, 0.0, out=reading)
    floor = np.maximum(sensor.detection_floor, sensor.relative_floor * field_max)  # (E,)
    if np.any(floor > 0):
        reading[reading < np.broadcast_to(floor, (shape[0],))[:, None]] = 0.0
    if sensor.miss_probability > 0:
        reading[noise.random(shape, draw=2) < sensor.miss_probability] = 0.0
    return reading


DROPOUT_DRAW = 3  # draw number of the radio dropouts (the sensor's are 0..2)


def episode_dropouts(noise: EpisodeNoise, shape, probability: float) -> np.ndarray:
    """(E, N) bool: which drones' messages are lost at the step ``noise`` is keyed to."""
    return noise.random(shape, draw=DROPOUT_DRAW) < probability


_POLICY_DRAW = 1 << 20  # draw numbers of a policy's own draws start here (the sensor's and dropouts' are 0..3)


class EpisodeRandom:
    """Generator-like draws for a policy, keyed like EpisodeNoise: row i's draws depend on its
    episode's noise seed, a salt (the policy's own seed), the step and the draw's number within
    the step, never on the other rows of the batch. It offers the Generator methods a policy uses
    with the episode rows first: ``random(size)`` and ``integers(low, high, size)``.

    The runner lends one to a policy that declares ``rows_first_rng = True`` (all its draws
    from ``self.rng`` have the episode rows first), for the length of a batch."""

    def __init__(self, seeds: np.ndarray, salt: int):
        self.seeds = np.asarray(seeds).astype(np.uint64) ^ np.uint64(salt)
        self._noise = EpisodeNoise(self.seeds)
        self.step = 0
        self._calls = 0

    def at(self, step: int) -> EpisodeRandom:
        """Key the following draws to ``step``."""
        self.step, self._calls = int(step), 0
        self._noise.at(step)
        return self

    def select(self, rows: np.ndarray) -> EpisodeRandom:
        """The same stream for a subset of the rows, in order."""
        out = EpisodeRandom.__new__(EpisodeRandom)
        out.seeds = self.seeds[rows]
        out._noise = EpisodeNoise.__new__(EpisodeNoise)
        out._noise.seeds, out._noise.step = self._noise.seeds[rows], self._noise.step
        out.step, out._calls = self.step, self._calls
        return out

    def random(self, size=None, dtype=np.float64) -> np.ndarray:
        size = (len(self.seeds),) if size is None else ((size,) if np.isscalar(size) else tuple(size))
        assert size[0] == len(self.seeds), "EpisodeRandom draws must have the episode rows first"
        draw = _POLICY_DRAW + self._calls
        self._calls += 1
        return self._noise.random(size, draw=draw).astype(dtype, copy=False)

    def integers(self, low, high=None, size=None, dtype=np.int64) -> np.ndarray:
        if high is None:
            low, high = 0, low
        u = self.random(size)
        return np.minimum(low + np.floor(u * (high - low)), high - 1).astype(dtype)
