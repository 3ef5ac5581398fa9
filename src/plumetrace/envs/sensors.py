"""Sensor models: how a drone's reading relates to the true concentration C at its cell.

The paper's sensor: reading = C + e, e ~ N(0, (k C)^2), with k drawn once per episode from
U(noise_low, noise_high) = U(0.05, 0.10) and a fresh e at every reading; a reading never goes
negative. Beyond the paper, for realistic studies (all off by default):

- ``detection_floor``: readings below it (g/m^3) report 0;
- ``relative_floor``: the same, as a fraction of the map's largest concentration;
- ``background_std``: additive Gaussian noise (g/m^3) on every reading, before the floor;
- ``miss_probability``: chance that a reading is lost and reports 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plumetrace.errors import check

SENSOR_MODELS = ("paper", "ideal", "realistic")


@dataclass(frozen=True)
class SensorConfig:
    """A sensor model; see the module docstring for what each field does."""

    noise_low: float = 0.05
    """Lower end of the per-episode relative noise level k."""
    noise_high: float = 0.10
    """Upper end of the per-episode relative noise level k."""
    detection_floor: float = 0.0
    """Absolute floor, g/m^3: readings below it report 0."""
    relative_floor: float = 0.0
    """Floor as a fraction of the map's largest concentration."""
    background_std: float = 0.0
    """Standard deviation of additive background noise, g/m^3."""
    miss_probability: float = 0.0
    """Probability that a reading is missed (reports 0)."""

    def __post_init__(self) -> None:
        for name in ("noise_low", "noise_high", "detection_floor", "relative_floor", "background_std"):
            value = getattr(self, name)
            check(np.isfinite(value) and value >= 0, f"sensor {name}={value!r} must be >= 0")
        check(self.noise_low <= self.noise_high,
              f"sensor noise_low={self.noise_low!r} must not exceed noise_high={self.noise_high!r}")
        check(0 <= self.miss_probability < 1,
              f"sensor miss_probability={self.miss_probability!r} must be in [0, 1)")

    @classmethod
    def named(cls, model: str) -> "SensorConfig":
        """A named model: "paper" (default), "ideal" (exact readings) or "realistic"
        (paper noise, floor 1e-3 of the map maximum, 5% missed readings)."""
        check(model in SENSOR_MODELS, f"sensor model {model!r} is not one of {', '.join(SENSOR_MODELS)}")
        if model == "ideal":
            return cls(noise_low=0.0, noise_high=0.0)
        if model == "realistic":
            return cls(relative_floor=1e-3, miss_probability=0.05)
        return cls()

    def draw_noise_level(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Per-episode k, shape (n,)."""
        return rng.uniform(self.noise_low, self.noise_high, size=n)

    def read(self, concentration: np.ndarray, noise_k: np.ndarray, field_max: np.ndarray,
             rng: np.random.Generator) -> np.ndarray:
        """Readings for true concentrations (E, N), per-episode k (E,) and map maxima (E,)."""
        reading = concentration * (1.0 + noise_k[:, None] * rng.standard_normal(concentration.shape))
        if self.background_std > 0:
            reading = reading + self.background_std * rng.standard_normal(concentration.shape)
        np.maximum(reading, 0.0, out=reading)
        floor = np.maximum(self.detection_floor, self.relative_floor * field_max)
        if np.any(floor > 0):
            reading[reading < np.broadcast_to(floor, (reading.shape[0],))[:, None]] = 0.0
        if self.miss_probability > 0:
            reading[rng.random(concentration.shape) < self.miss_probability] = 0.0
        return reading
