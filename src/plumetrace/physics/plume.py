"""The Gaussian plume model with ground reflection (paper Eq. gpm) and superposition of
several point sources (paper Eq. multiple-point-source).

Coordinates are metres. The wind blows towards ``wind_direction`` degrees from +x (0 is the
paper's case). Each source has its own wind speed and stability class, as in the paper's maps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

from plumetrace.errors import check
from plumetrace.physics.dispersion import check_scheme, check_stability, sigmas


@dataclass(frozen=True)
class Source:
    """A continuous point source and the weather it emits into."""

    x: float
    """Position along x, metres."""
    y: float
    """Position along y, metres."""
    height: float
    """Effective stack height H, metres above ground (>= 0)."""
    emission_rate: float
    """Emission rate Q, g/s (>= 0)."""
    wind_speed: float
    """Mean wind speed u at the source, m/s (> 0)."""
    stability: str
    """Pasquill-Gifford stability class, "A" (very unstable) to "F" (stable)."""

    def __post_init__(self) -> None:
        check_stability(self.stability)
        check(np.isfinite(self.wind_speed) and self.wind_speed > 0,
              f"wind speed {self.wind_speed!r} m/s must be > 0")
        check(np.isfinite(self.emission_rate) and self.emission_rate >= 0,
              f"emission rate {self.emission_rate!r} g/s must be >= 0")
        check(np.isfinite(self.height) and self.height >= 0,
              f"source height {self.height!r} m must be >= 0")
        check(np.isfinite(self.x) and np.isfinite(self.y),
              f"source position ({self.x!r}, {self.y!r}) must be finite")


def plume_frame(x, y, source_x: float, source_y: float, wind_direction: float):
    """Downwind and crosswind distances (m) of points (x, y) from a source."""
    theta = np.deg2rad(wind_direction)
    dx = np.asarray(x, dtype=np.float64) - source_x
    dy = np.asarray(y, dtype=np.float64) - source_y
    downwind = dx * np.cos(theta) + dy * np.sin(theta)
    crosswind = -dx * np.sin(theta) + dy * np.cos(theta)
    return downwind, crosswind


def single_plume(source: Source, x, y, z, scheme: str = "briggs_rural",
                 wind_direction: float = 0.0) -> np.ndarray:
    """Concentration (g/m^3) of one source at points (x, y, z); zero where downwind <= 0."""
    downwind, crosswind = plume_frame(x, y, source.x, source.y, wind_direction)
    z = np.asarray(z, dtype=np.float64)
    downwind, crosswind, z = np.broadcast_arrays(downwind, crosswind, z)
    inside = downwind > 0
    safe_x = np.where(inside, downwind, 1.0)
    sigma_y, sigma_z = sigmas(safe_x, source.stability, scheme)
    H = source.height
    lateral = np.exp(-crosswind**2 / (2 * sigma_y**2))
    vertical = np.exp(-(z - H) ** 2 / (2 * sigma_z**2)) + np.exp(-(z + H) ** 2 / (2 * sigma_z**2))
    c = source.emission_rate / (2 * np.pi * source.wind_speed * sigma_y * sigma_z) * lateral * vertical
    return np.where(inside, c, 0.0)


def concentration(sources: Source | Iterable[Source], x, y, z, scheme: str = "briggs_rural",
                  wind_direction: float = 0.0) -> np.ndarray:
    """Total concentration (g/m^3) of several sources at points (x, y, z), by superposition.

    x, y, z broadcast against each other. ``wind_direction`` is the heading the wind blows
    towards, degrees counter-clockwise from +x.
    """
    check_scheme(scheme)
    check(np.isfinite(wind_direction), f"wind direction {wind_direction!r} must be finite")
    if isinstance(sources, Source):
        sources = [sources]
    shape = np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z))
    total = np.zeros(shape, dtype=np.float64)
    for source in sources:
        total = total + single_plume(source, x, y, z, scheme, wind_direction)
    return total
