"""Every dispersion coefficient pinned: Briggs (1973) rural and urban, ISC3 Pasquill-Gifford.

The expected formulas are written out here independently of the code (from the issue text and
EPA-454/B-95-003b Tables 1-1 and 1-2), so a typo in the code's tables fails a test.
"""

import math
import re

import numpy as np
import pytest

from plumetrace.errors import PlumetraceError
from plumetrace.physics import sigmas

XS = np.array([1.0, 10.0, 100.0, 500.0, 1000.0, 3000.0, 10000.0])

# sigma = a x (1 + b x)^c, x in metres: class -> ((a, b, c) for sigma_y, (a, b, c) for sigma_z)
RURAL = {
    "A": ((0.22, 0.0001, -0.5), (0.20, 0.0, 1.0)),
    "B": ((0.16, 0.0001, -0.5), (0.12, 0.0, 1.0)),
    "C": ((0.11, 0.0001, -0.5), (0.08, 0.0002, -0.5)),
    "D": ((0.08, 0.0001, -0.5), (0.06, 0.0015, -0.5)),
    "E": ((0.06, 0.0001, -0.5), (0.03, 0.0003, -1.0)),
    "F": ((0.04, 0.0001, -0.5), (0.016, 0.0003, -1.0)),
}
URBAN = {
    "A": ((0.32, 0.0004, -0.5), (0.24, 0.001, +0.5)),
    "B": ((0.32, 0.0004, -0.5), (0.24, 0.001, +0.5)),
    "C": ((0.22, 0.0004, -0.5), (0.20, 0.0, 1.0)),
    "D": ((0.16, 0.0004, -0.5), (0.14, 0.0003, -0.5)),
    "E": ((0.11, 0.0004, -0.5), (0.08, 0.0015, -0.5)),
    "F": ((0.11, 0.0004, -0.5), (0.08, 0.0015, -0.5)),
}


def briggs(x, a, b, c):
    return a * x * (1.0 + b * x) ** c


@pytest.mark.parametrize("scheme,table", [("briggs_rural", RURAL), ("briggs_urban", URBAN)])
@pytest.mark.parametrize("stability", list("ABCDEF"))
def test_briggs_coefficients(scheme, table, stability):
    sy, sz = sigmas(XS, stability, scheme)
    (ay, by, cy), (az, bz, cz) = table[stability]
    np.testing.assert_allclose(sy, briggs(XS, ay, by, cy), rtol=1e-13)
    np.testing.assert_allclose(sz, briggs(XS, az, bz, cz), rtol=1e-13)


def test_briggs_exponents_that_public_code_gets_wrong():
    # rural E-F sigma_z has exponent -1: at x = 1e4 m, 0.03 * 1e4 / (1 + 3) = 75 m
    assert sigmas(1e4, "E", "briggs_rural")[1] == pytest.approx(75.0, rel=1e-12)
    assert sigmas(1e4, "F", "briggs_rural")[1] == pytest.approx(40.0, rel=1e-12)
    # urban A-B sigma_z has exponent +1/2: at x = 3000 m, 0.24 * 3000 * sqrt(4) = 1440 m
    assert sigmas(3000.0, "A", "briggs_urban")[1] == pytest.approx(1440.0, rel=1e-12)
    assert sigmas(3000.0, "B", "briggs_urban")[1] == pytest.approx(1440.0, rel=1e-12)
    # urban C sigma_z is linear
    assert sigmas(1234.0, "C", "briggs_urban")[1] == pytest.approx(0.20 * 1234.0, rel=1e-12)


# ISC3 Table 1-1: sigma_y = 465.11628 x tan(0.017453293 (c - d ln x)), x in km.
ISC3_Y = {
    "A": (24.1670, 2.5334),
    "B": (18.3330, 1.8096),
    "C": (12.5000, 1.0857),
    "D": (8.3330, 0.72382),
    "E": (6.2500, 0.54287),
    "F": (4.1667, 0.36191),
}
# ISC3 Table 1-2: sigma_z = a x^b, x in km: (x_km inside the band, a, b); one point per band.
ISC3_Z = {
    "A": [
        (0.05, 122.800, 0.94470),
        (0.12, 158.080, 1.05420),
        (0.18, 170.220, 1.09320),
        (0.22, 179.520, 1.12620),
        (0.28, 217.410, 1.26440),
        (0.35, 258.890, 1.40940),
        (0.45, 346.750, 1.72830),
        (2.0, 453.850, 2.11660),
    ],
    "B": [(0.1, 90.673, 0.93198), (0.3, 98.483, 0.98332), (2.0, 109.300, 1.09710)],
    "C": [(0.05, 61.141, 0.91465), (5.0, 61.141, 0.91465), (50.0, 61.141, 0.91465)],
    "D": [
        (0.2, 34.459, 0.86974),
        (0.5, 32.093, 0.81066),
        (2.0, 32.093, 0.64403),
        (5.0, 33.504, 0.60486),
        (20.0, 36.650, 0.56589),
        (50.0, 44.053, 0.51179),
    ],
    "E": [
        (0.05, 24.260, 0.83660),
        (0.2, 23.331, 0.81956),
        (0.5, 21.628, 0.75660),
        (1.5, 21.628, 0.63077),
        (3.0, 22.534, 0.57154),
        (7.0, 24.703, 0.50527),
        (15.0, 26.970, 0.46713),
        (30.0, 35.420, 0.37615),
        (80.0, 47.618, 0.29592),
    ],
    "F": [
        (0.1, 15.209, 0.81558),
        (0.5, 14.457, 0.78407),
        (0.8, 13.953, 0.68465),
        (1.5, 13.953, 0.63227),
        (2.5, 14.823, 0.54503),
        (5.0, 16.187, 0.46490),
        (10.0, 17.836, 0.41507),
        (20.0, 22.651, 0.32681),
        (45.0, 27.074, 0.27436),
        (90.0, 34.219, 0.21716),
    ],
}


@pytest.mark.parametrize("stability", list("ABCDEF"))
def test_isc3_sigma_y(stability):
    c, d = ISC3_Y[stability]
    for x_km in (0.05, 0.3, 1.0, 7.0, 50.0):
        expected = 465.11628 * x_km * math.tan(0.017453293 * (c - d * math.log(x_km)))
        assert sigmas(x_km * 1000, stability, "pasquill_gifford")[0] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("stability", list("ABCDEF"))
def test_isc3_sigma_z_every_band(stability):
    for x_km, a, b in ISC3_Z[stability]:
        expected = min(a * x_km**b, 5000.0)
        assert sigmas(x_km * 1000, stability, "pasquill_gifford")[1] == pytest.approx(expected, rel=1e-12), x_km


def test_isc3_sigma_z_cap_and_class_a_beyond_3_11_km():
    assert sigmas(3200.0, "A", "pasquill_gifford")[1] == 5000.0
    assert sigmas(50_000.0, "A", "pasquill_gifford")[1] == 5000.0
    assert sigmas(100_000.0, "B", "pasquill_gifford")[1] == 5000.0  # 109.3 * 100^1.0971 > 5000


def test_isc3_against_turner_workbook_values():
    # Turner's curves read at 1 km (the textbook numbers): D ~ 68 m / 32 m, F ~ 34 m / 14 m
    sy, sz = sigmas(1000.0, "D", "pasquill_gifford")
    assert sy == pytest.approx(68.1, abs=0.1) and sz == pytest.approx(32.09, abs=0.01)
    sy, sz = sigmas(1000.0, "F", "pasquill_gifford")
    assert sy == pytest.approx(33.9, abs=0.1) and sz == pytest.approx(13.95, abs=0.01)


@pytest.mark.parametrize("stability", list("ABDEF"))
def test_isc3_sigma_z_bands_meet(stability):
    """The band fits join (within 1.5 %) at every band edge: a typo in a or b would not."""
    edges = [
        0.10,
        0.15,
        0.20,
        0.25,
        0.30,
        0.40,
        0.50,
        0.70,
        1.0,
        2.0,
        3.0,
        4.0,
        7.0,
        10.0,
        15.0,
        20.0,
        30.0,
        40.0,
        60.0,
    ]
    for edge in edges:
        below, above = sigmas(np.array([edge * 0.99999, edge * 1.00001]) * 1000, stability, "pasquill_gifford")[1]
        assert above == pytest.approx(below, rel=0.015), (stability, edge)


@pytest.mark.parametrize("scheme", ["briggs_rural", "briggs_urban", "pasquill_gifford"])
@pytest.mark.parametrize("stability", list("ABCDEF"))
def test_sigmas_grow_with_distance_and_shape(scheme, stability):
    x = np.geomspace(1.0, 50_000.0, 200)
    sy, sz = sigmas(x, stability, scheme)
    assert sy.shape == sz.shape == x.shape and sy.dtype == np.float64
    assert np.all(np.diff(sy) > 0) and np.all(np.diff(sz) >= 0)
    assert np.all(sy > 0) and np.all(sz > 0)


@pytest.mark.parametrize("scheme", ["briggs_rural", "briggs_urban", "pasquill_gifford"])
def test_stability_orders_spread(scheme):
    """More unstable classes spread more (at 1 km): A > B > ... > F for both sigmas."""
    sy, sz = zip(*(sigmas(1000.0, s, scheme) for s in "ABCDEF"))
    assert all(a >= b for a, b in zip(sy, sy[1:])) and all(a >= b for a, b in zip(sz, sz[1:]))
    assert sy[0] > sy[-1] and sz[0] > sz[-1]


def test_briggs_is_linear_near_the_source():
    """Below 100 m (outside the fits) Briggs tends to sigma = a x."""
    sy, sz = sigmas(0.5, "D", "briggs_rural")
    assert sy == pytest.approx(0.08 * 0.5, rel=1e-4) and sz == pytest.approx(0.06 * 0.5, rel=1e-3)


@pytest.mark.parametrize("bad", ["G", "a", "", None, 3])
def test_bad_stability(bad):
    with pytest.raises(PlumetraceError, match=re.escape(repr(bad))):
        sigmas(100.0, bad)


def test_bad_scheme():
    with pytest.raises(PlumetraceError, match="'turner'.*briggs_rural"):
        sigmas(100.0, "D", "turner")
