"""The Gaussian plume model with ground reflection (paper Eq. gpm) and superposition of
several point sources (paper Eq. multiple-point-source).

Coordinates are metres. The wind blows towards ``wind_direction`` degrees from +x (0 is the
paper's case). Each source has its own wind speed and stability class, as in the paper's maps.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from plumetrace.errors import PlumetraceError, check
from plumetrace.physics.dispersion import check_scheme, check_stability, sigmas

MIN_DOWNWIND = 1e-6
"""Downwind distance (m) below which a point reads 0, as if upwind (see single_plume)."""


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
        check(_finite(self.wind_speed) and self.wind_speed > 0, f"wind speed {self.wind_speed!r} m/s must be > 0")
        check(
            _finite(self.emission_rate) and self.emission_rate >= 0,
            f"emission rate {self.emission_rate!r} g/s must be >= 0",
        )
        check(_finite(self.height) and self.height >= 0, f"source height {self.height!r} m must be >= 0")
        check(_finite(self.x) and _finite(self.y), f"source position ({self.x!r}, {self.y!r}) must be finite")


def _finite(value) -> bool:
    """A real, finite number (not a bool, not a string)."""
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
        and bool(np.isfinite(value))
    )


def wind_axes(wind_direction: float) -> tuple[float, float]:
    """(cos, sin) of the wind heading in degrees; exact for multiples of 90 degrees.

    np.cos(np.pi / 2) is 6e-17, not 0: with it, cells straight crosswind of a source would sit
    a hair downwind. Exact values keep a 90-degree wind an exact rotation of the grid field.
    """
    quarter, rest = divmod(float(wind_direction), 90.0)
    if rest == 0.0:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[int(quarter) % 4]
    theta = np.deg2rad(wind_direction)
    return float(np.cos(theta)), float(np.sin(theta))


def plume_frame(x, y, source_x: float, source_y: float, wind_direction: float):
    """Downwind and crosswind distances (m) of points (x, y) from a source."""
    cos, sin = wind_axes(wind_direction)
    dx = np.asarray(x, dtype=np.float64) - source_x
    dy = np.asarray(y, dtype=np.float64) - source_y
    downwind = dx * cos + dy * sin
    crosswind = -dx * sin + dy * cos
    return downwind, crosswind


def single_plume(source: Source, x, y, z, scheme: str = "briggs_rural", wind_direction: float = 0.0) -> np.ndarray:
    """Concentration (g/m^3) of one source at points (x, y, z); zero where downwind <= 0.

    Points less than MIN_DOWNWIND (a micrometre) downwind also read 0: there the plume is
    narrower than a micrometre, sigma^2 underflows (0 * inf = nan) and the ISC3 sigma_y fit
    turns negative; such x' arise only from rounding (e.g. a 45-degree heading) or contrived input.
    """
    downwind, crosswind = plume_frame(x, y, source.x, source.y, wind_direction)
    z = np.asarray(z, dtype=np.float64)
    downwind, crosswind, z = np.broadcast_arrays(downwind, crosswind, z)
    inside = downwind > MIN_DOWNWIND
    safe_x = np.where(inside, downwind, 1.0)
    sigma_y, sigma_z = sigmas(safe_x, source.stability, scheme)
    H = source.height
    lateral = np.exp(-(crosswind**2) / (2 * sigma_y**2))
    vertical = np.exp(-((z - H) ** 2) / (2 * sigma_z**2)) + np.exp(-((z + H) ** 2) / (2 * sigma_z**2))
    c = source.emission_rate / (2 * np.pi * source.wind_speed * sigma_y * sigma_z) * lateral * vertical
    return np.where(inside, c, 0.0)


def concentration(
    sources: Source | Iterable[Source], x, y, z, scheme: str = "briggs_rural", wind_direction: float = 0.0
) -> np.ndarray:
    """Total concentration (g/m^3) of several sources at points (x, y, z), by superposition.

    x, y, z broadcast against each other. ``wind_direction`` is the heading the wind blows
    towards, degrees counter-clockwise from +x.
    """
    check_scheme(scheme)
    check(np.isfinite(wind_direction), f"wind direction {wind_direction!r} must be finite")
    if isinstance(sources, Source):
        sources = [sources]
    sources = list(sources)
    for source in sources:
        check(isinstance(source, Source), f"source {source!r} is not a plumetrace.physics.Source")
    for name, value in (("x", x), ("y", y), ("z", z)):
        arr = np.asarray(value)
        check(arr.dtype.kind in "iuf", f"concentration {name}={value!r} must be numbers")
        bad = ~np.isfinite(arr)
        if bad.any():
            raise PlumetraceError(
                f"concentration {name}={float(arr[bad].reshape(-1)[0])!r} must be finite "
                f"({int(bad.sum())} of {arr.size} points are not)"
            )
    try:
        shape = np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(z))
    except ValueError:
        raise PlumetraceError(
            f"concentration points of shapes {np.shape(x)}, {np.shape(y)}, {np.shape(z)} do not broadcast together"
        ) from None
    total = np.zeros(shape, dtype=np.float64)
    for source in sources:
        total = total + single_plume(source, x, y, z, scheme, wind_direction)
    return total
