"""Sensor models: how a drone's reading relates to the true concentration C at its cell.

The paper's sensor: reading = C + e, e ~ N(0, (k C)^2), with k drawn once per episode from
U(noise_low, noise_high) = U(0.05, 0.10) and a fresh e at every reading; a reading never goes
negative. Beyond the paper, for realistic studies (all off by default):

- ``detection_floor``: readings below it (g/m^3) report 0;
- ``relative_floor``: the same, as a fraction of the map's largest concentration;
- ``background_std``: additive Gaussian noise (g/m^3) on every reading, before the floor;
- ``miss_probability``: chance that a reading is lost and reports 0.

Order of operations per reading: multiplicative noise, additive background, clip at 0, floor,
miss. The standard normals come from :func:`standard_normal`: NumPy's float32 ziggurat for small
draws (one episode's readings, where the transform's setup would dominate), a float32 Box-Muller
transform of the Generator's uniforms for large batches, where it is the faster of the two (exact
in law up to float32 resolution, so |z| is capped near 5.8, i.e. 0.58 C at k = 0.10). Readings
themselves are float64.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Real

import numpy as np

from plumetrace.errors import check

SENSOR_MODELS = ("paper", "ideal", "realistic")
_TWO_PI = np.float32(2 * np.pi)


Z_BOUND = np.float32(6.0)
"""No draw exceeds this in magnitude (the Box-Muller draws stay below 5.8)."""
SMALL_DRAW = 256
"""Draws of fewer elements use NumPy's ziggurat, larger ones the Box-Muller transform."""
_Z_LIMIT = float(Z_BOUND)


def standard_normal(rng: np.random.Generator, shape) -> np.ndarray:
    """Standard normal float32 draws of the given shape: ``rng.standard_normal`` (float32) below
    SMALL_DRAW elements, Box-Muller over rng's uniforms from there on."""
    shape = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
    n = int(np.prod(shape, dtype=np.int64))
    if n < SMALL_DRAW:  # clipped to the bound the observation space relies on (|z| > 6: p = 2e-9)
        return np.clip(rng.standard_normal(shape, dtype=np.float32), -Z_BOUND, Z_BOUND)
    half = (n + 1) // 2
    u = rng.random((2, half), dtype=np.float32)
    radius = np.log1p(-u[0])  # 1 - u lies in (0, 1], so the log is finite
    radius *= -2.0
    np.sqrt(radius, out=radius)
    angle = u[1]
    angle *= _TWO_PI
    z = np.empty((2, half), dtype=np.float32)
    np.cos(angle, out=z[0])
    np.sin(angle, out=z[1])
    z *= radius
    return z.reshape(-1)[:n].reshape(shape)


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
        for name in (
            "noise_low",
            "noise_high",
            "detection_floor",
            "relative_floor",
            "background_std",
            "miss_probability",
        ):
            value = getattr(self, name)
            check(
                isinstance(value, Real) and not isinstance(value, bool) and bool(np.isfinite(value)),
                f"sensor {name}={value!r} must be a finite number",
            )
            check(value >= 0, f"sensor {name}={value!r} must be >= 0")
        check(
            self.noise_low <= self.noise_high,
            f"sensor noise_low={self.noise_low!r} must not exceed noise_high={self.noise_high!r}",
        )
        check(self.miss_probability < 1, f"sensor miss_probability={self.miss_probability!r} must be in [0, 1)")

    @classmethod
    def named(cls, model: str) -> SensorConfig:
        """A named model: "paper" (default), "ideal" (exact readings) or "realistic"
        (paper noise, floor 1e-3 of the map maximum, 5% missed readings)."""
        check(model in SENSOR_MODELS, f"sensor model {model!r} is not one of {', '.join(SENSOR_MODELS)}")
        if model == "ideal":
            return cls(noise_low=0.0, noise_high=0.0)
        if model == "realistic":
            return cls(relative_floor=1e-3, miss_probability=0.05)
        return cls()

    @property
    def noisy(self) -> bool:
        """Whether the multiplicative (paper) noise is on."""
        return self.noise_high > 0

    @property
    def plain(self) -> bool:
        """Whether the multiplicative noise is all there is (no floors, background or misses)."""
        return (
            self.background_std == 0
            and self.detection_floor == 0
            and self.relative_floor == 0
            and self.miss_probability == 0
        )

    def draw_noise_level(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Per-episode k, shape (n,)."""
        return rng.uniform(self.noise_low, self.noise_high, size=n)

    def read(
        self, concentration: np.ndarray, noise_k: np.ndarray, field_max: np.ndarray | None, rng: np.random.Generator
    ) -> np.ndarray:
        """Readings (E, N) float64 for true concentrations (E, N), per-episode k (E,) and map
        maxima (E,) (only used by ``relative_floor``; may be None when that is 0)."""
        if self.noisy:
            reading = standard_normal(rng, concentration.shape) * noise_k[:, None]
            reading += 1.0
            reading *= concentration
        else:
            reading = np.array(concentration, dtype=np.float64)
        if self.background_std > 0:
            reading += self.background_std * standard_normal(rng, concentration.shape)
        np.maximum(reading, 0.0, out=reading)
        if self.detection_floor > 0 or self.relative_floor > 0:
            floor = self.detection_floor
            if self.relative_floor > 0:
                check(field_max is not None, "the relative_floor sensor needs each map's maximum")
                floor = np.maximum(floor, self.relative_floor * np.asarray(field_max))
            reading[reading < np.broadcast_to(floor, (reading.shape[0],))[:, None]] = 0.0
        if self.miss_probability > 0:
            reading[rng.random(concentration.shape) < self.miss_probability] = 0.0
        return reading

    def reads_plain(self, n_agents: int) -> bool:
        """Whether ``read_plain`` gives ``read``'s readings, draw for draw, for one episode of
        ``n_agents`` drones (a ``plain`` sensor and fewer than SMALL_DRAW drones)."""
        return self.plain and n_agents < SMALL_DRAW

    def read_plain(self, concentration: list[float], noise_k: float, rng: np.random.Generator) -> list[float]:
        """One episode's readings, where ``reads_plain`` holds (a ``plain`` sensor and fewer than
        SMALL_DRAW drones), in plain Python: the same arithmetic and draws as ``read`` (float32
        normals from ``rng``, clipped to Z_BOUND; reading = max((z * k + 1) * C, 0)), without
        NumPy's per-call overhead."""
        if not self.noisy:
            return [c if c > 0.0 else 0.0 for c in concentration]
        z = rng.standard_normal(len(concentration), dtype=np.float32).tolist()
        out = []
        for zi, c in zip(z, concentration):
            zi = _Z_LIMIT if zi > _Z_LIMIT else (-_Z_LIMIT if zi < -_Z_LIMIT else zi)
            r = (zi * noise_k + 1.0) * c
            out.append(r if r > 0.0 else 0.0)
        return out
