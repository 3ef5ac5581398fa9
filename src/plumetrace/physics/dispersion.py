"""Dispersion coefficients sigma_y(x), sigma_z(x) for Pasquill-Gifford stability classes A-F.

Three schemes, x = downwind distance in metres:

- ``briggs_rural`` (default): Briggs (1973) open-country fits, sigma = a x (1 + b x)^c.
- ``briggs_urban``: Briggs (1973) urban fits (McElroy-Pooler data); A-B and E-F share curves.
- ``pasquill_gifford``: the Turner-curve fits used by ISC3 (EPA-454/B-95-003b, Tables 1-1 and
  1-2): sigma_y = 465.11628 x tan(0.017453293 (c - d ln x)), sigma_z = a x^b in piecewise bands,
  x in km inside the formulas, sigma_z capped at 5000 m.

Below 100 m: all three were fitted to field data from about 100 m to 10 km (Briggs) or 100 m
to 100 km (Turner). plumetrace's default grid is 16 m across, so its plumes live entirely in
that extrapolated range. The Briggs fits become linear in x as x -> 0 (sigma ~ a x), which is
physically sensible (a plume grows from a point) and smooth; the ISC3 curves are power laws
extrapolated from their first band. Treat near-field values as a well-behaved model, not as
measured dispersion. For x <= 0 the functions return the formulas' values at |x| (the
concentration is zero there anyway).
"""

from __future__ import annotations

import numpy as np

from plumetrace.errors import check

STABILITY_CLASSES = ("A", "B", "C", "D", "E", "F")
SCHEMES = ("briggs_rural", "briggs_urban", "pasquill_gifford")

# Briggs fits: class -> ((a_y, b_y, c_y), (a_z, b_z, c_z)) for sigma = a x (1 + b x)^c.
BRIGGS_RURAL = {
    "A": ((0.22, 0.0001, -0.5), (0.20, 0.0, 0.0)),
    "B": ((0.16, 0.0001, -0.5), (0.12, 0.0, 0.0)),
    "C": ((0.11, 0.0001, -0.5), (0.08, 0.0002, -0.5)),
    "D": ((0.08, 0.0001, -0.5), (0.06, 0.0015, -0.5)),
    "E": ((0.06, 0.0001, -0.5), (0.03, 0.0003, -1.0)),
    "F": ((0.04, 0.0001, -0.5), (0.016, 0.0003, -1.0)),
}
_URBAN_AB = ((0.32, 0.0004, -0.5), (0.24, 0.001, 0.5))
_URBAN_EF = ((0.11, 0.0004, -0.5), (0.08, 0.0015, -0.5))
BRIGGS_URBAN = {
    "A": _URBAN_AB,
    "B": _URBAN_AB,
    "C": ((0.22, 0.0004, -0.5), (0.20, 0.0, 0.0)),
    "D": ((0.16, 0.0004, -0.5), (0.14, 0.0003, -0.5)),
    "E": _URBAN_EF,
    "F": _URBAN_EF,
}

# ISC3 Table 1-1: sigma_y angle coefficients (c, d), x in km.
PG_SIGMA_Y = {
    "A": (24.1670, 2.5334),
    "B": (18.3330, 1.8096),
    "C": (12.5000, 1.0857),
    "D": (8.3330, 0.72382),
    "E": (6.2500, 0.54287),
    "F": (4.1667, 0.36191),
}
# ISC3 Table 1-2: sigma_z = a x^b; bands given by their upper x (km), last band open-ended.
PG_SIGMA_Z = {
    "A": (
        (0.10, 122.800, 0.94470),
        (0.15, 158.080, 1.05420),
        (0.20, 170.220, 1.09320),
        (0.25, 179.520, 1.12620),
        (0.30, 217.410, 1.26440),
        (0.40, 258.890, 1.40940),
        (0.50, 346.750, 1.72830),
        (3.11, 453.850, 2.11660),
        (np.inf, np.nan, np.nan),
    ),
    "B": ((0.20, 90.673, 0.93198), (0.40, 98.483, 0.98332), (np.inf, 109.300, 1.09710)),
    "C": ((np.inf, 61.141, 0.91465),),
    "D": (
        (0.30, 34.459, 0.86974),
        (1.00, 32.093, 0.81066),
        (3.00, 32.093, 0.64403),
        (10.00, 33.504, 0.60486),
        (30.00, 36.650, 0.56589),
        (np.inf, 44.053, 0.51179),
    ),
    "E": (
        (0.10, 24.260, 0.83660),
        (0.30, 23.331, 0.81956),
        (1.00, 21.628, 0.75660),
        (2.00, 21.628, 0.63077),
        (4.00, 22.534, 0.57154),
        (10.00, 24.703, 0.50527),
        (20.00, 26.970, 0.46713),
        (40.00, 35.420, 0.37615),
        (np.inf, 47.618, 0.29592),
    ),
    "F": (
        (0.20, 15.209, 0.81558),
        (0.70, 14.457, 0.78407),
        (1.00, 13.953, 0.68465),
        (2.00, 13.953, 0.63227),
        (3.00, 14.823, 0.54503),
        (7.00, 16.187, 0.46490),
        (15.00, 17.836, 0.41507),
        (30.00, 22.651, 0.32681),
        (60.00, 27.074, 0.27436),
        (np.inf, 34.219, 0.21716),
    ),
}
PG_SIGMA_Z_MAX = 5000.0


def check_stability(stability: str) -> None:
    check(stability in STABILITY_CLASSES, f"stability class {stability!r} is not one of {', '.join(STABILITY_CLASSES)}")


def check_scheme(scheme: str) -> None:
    check(scheme in SCHEMES, f"sigma scheme {scheme!r} is not one of {', '.join(SCHEMES)}")


def _briggs(x: np.ndarray, coeffs: tuple[float, float, float]) -> np.ndarray:
    a, b, c = coeffs
    return a * x * (1.0 + b * x) ** c


def _pasquill_gifford(x_m: np.ndarray, stability: str) -> tuple[np.ndarray, np.ndarray]:
    x_km = x_m / 1000.0
    c, d = PG_SIGMA_Y[stability]
    with np.errstate(divide="ignore"):
        theta = 0.017453293 * (c - d * np.log(x_km))
    sigma_y = 465.11628 * x_km * np.tan(theta)
    sigma_z = np.full_like(x_km, PG_SIGMA_Z_MAX)
    lower = 0.0
    for upper, a, b in PG_SIGMA_Z[stability]:
        band = (x_km > lower) & (x_km <= upper) if lower > 0 else x_km <= upper
        if not np.isnan(a):
            sigma_z = np.where(band, np.minimum(a * x_km**b, PG_SIGMA_Z_MAX), sigma_z)
        lower = upper
    return sigma_y, sigma_z


def sigmas(x, stability: str, scheme: str = "briggs_rural") -> tuple[np.ndarray, np.ndarray]:
    """Lateral and vertical spreads (sigma_y, sigma_z) in metres at downwind distance x (m)."""
    check_stability(stability)
    check_scheme(scheme)
    x = np.abs(np.asarray(x, dtype=np.float64))
    if scheme == "pasquill_gifford":
        return _pasquill_gifford(x, stability)
    table = BRIGGS_RURAL if scheme == "briggs_rural" else BRIGGS_URBAN
    coeffs_y, coeffs_z = table[stability]
    return _briggs(x, coeffs_y), _briggs(x, coeffs_z)
