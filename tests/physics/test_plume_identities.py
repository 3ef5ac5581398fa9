"""The Gaussian plume against a published worked example and its analytic identities."""

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plumetrace.errors import PlumetraceError
from plumetrace.physics import Source, concentration, sigmas, single_plume

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")  # no nan/inf on the way

SCHEMES = ["briggs_rural", "briggs_urban", "pasquill_gifford"]
# PLUMETRACE_HYPOTHESIS_EXAMPLES=2000 for a long hunt; 40 keeps the suite fast
FAST = settings(max_examples=int(os.environ.get("PLUMETRACE_HYPOTHESIS_EXAMPLES", 40)), deadline=None)

schemes = st.sampled_from(SCHEMES)
classes = st.sampled_from(list("ABCDEF"))
heights = st.floats(0.0, 60.0)
rates = st.floats(0.1, 50.0)
speeds = st.floats(0.5, 20.0)
coords = st.floats(-30.0, 30.0)


@st.composite
def sources(draw):
    return Source(
        x=draw(coords),
        y=draw(coords),
        height=draw(heights),
        emission_rate=draw(rates),
        wind_speed=draw(speeds),
        stability=draw(classes),
    )


# ----------------------------------------------------------------------------- published example


def test_de_visscher_example_2_1():
    """De Visscher, Air Dispersion Modeling, Ex. 2.1: class D rural, Q = 100 g/s, u = 7 m/s,
    H = 90 m, x = 1500 m, ground level: 160.3 ug/m^3 on the centreline, 107.5 at y = 100 m."""
    src = Source(x=0.0, y=0.0, height=90.0, emission_rate=100.0, wind_speed=7.0, stability="D")
    c = concentration(src, 1500.0, np.array([0.0, 100.0]), 0.0) * 1e6  # ug/m^3
    assert c[0] == pytest.approx(160.3, abs=0.05)
    assert c[1] == pytest.approx(107.5, abs=0.05)


def test_closed_form_at_one_point():
    """C = Q / (2 pi u sy sz) exp(-y^2 / 2 sy^2) [exp(-(z-H)^2 / 2 sz^2) + exp(-(z+H)^2 / 2 sz^2)]."""
    src = Source(x=0.0, y=0.0, height=5.0, emission_rate=12.0, wind_speed=3.0, stability="B")
    sy, sz = sigmas(40.0, "B")
    expected = (
        12.0
        / (2 * np.pi * 3.0 * sy * sz)
        * np.exp(-(2.0**2) / (2 * sy**2))
        * (np.exp(-((3.0 - 5.0) ** 2) / (2 * sz**2)) + np.exp(-((3.0 + 5.0) ** 2) / (2 * sz**2)))
    )
    assert concentration(src, 40.0, 2.0, 3.0) == pytest.approx(expected, rel=1e-14)


# ----------------------------------------------------------------------------- identities


@FAST
@given(scheme=schemes, stability=classes, x=st.floats(1.0, 5000.0), H=st.floats(0.0, 80.0), Q=rates, u=speeds)
def test_mass_flux_equals_emission_rate(scheme, stability, x, H, Q, u):
    """u * integral of C over y in R and z >= 0 equals Q at any downwind distance (reflection
    keeps all mass above ground). Dense trapezoid quadrature, spectrally accurate for Gaussians."""
    src = Source(x=0.0, y=0.0, height=H, emission_rate=Q, wind_speed=u, stability=stability)
    sy, sz = (float(v) for v in sigmas(x, stability, scheme))
    y = np.linspace(-12 * sy, 12 * sy, 481)
    z = np.linspace(max(0.0, H - 12 * sz), H + 12 * sz, 961)  # below H - 12 sz: < exp(-72)
    c = concentration(src, x, y[:, None], z[None, :], scheme=scheme)
    flux = u * np.trapezoid(np.trapezoid(c, z, axis=1), y)
    assert flux == pytest.approx(Q, rel=1e-6)


@FAST
@given(src=sources(), scheme=schemes, dx=st.floats(0.01, 200.0), dy=st.floats(0.0, 50.0), z=st.floats(0.0, 80.0))
def test_symmetric_in_y(src, scheme, dx, dy, z):
    left = concentration(src, src.x + dx, src.y + dy, z, scheme=scheme)
    right = concentration(src, src.x + dx, src.y - dy, z, scheme=scheme)
    assert left == pytest.approx(right, rel=1e-12, abs=1e-300)


@FAST
@given(src=sources(), scheme=schemes, dx=st.floats(0.5, 500.0), dy=st.floats(-20.0, 20.0))
def test_zero_vertical_flux_at_the_ground(src, scheme, dx, dy):
    """dC/dz = 0 at z = 0 (reflection): a one-sided difference over h is O(h), far below the
    plume's gradient scale C_peak / sigma_z, while at z = H/2 it is not."""
    sz = float(sigmas(dx, src.stability, scheme)[1])
    h = 1e-6 * sz
    x, y = src.x + dx, src.y + dy
    c0, ch = concentration(src, x, y, np.array([0.0, h]), scheme=scheme)
    scale = float(concentration(src, x, y, np.linspace(0, src.height + 3 * sz, 400), scheme=scheme).max())
    if scale == 0.0:  # far off the plume axis the whole column underflows
        return
    assert abs(ch - c0) / h * sz / scale < 1e-4


def test_vertical_gradient_is_not_zero_elsewhere():
    """The ground check above can fail: at z = H/2 the gradient is of order C/sigma_z."""
    src = Source(x=0.0, y=0.0, height=10.0, emission_rate=10.0, wind_speed=2.0, stability="D")
    sz = float(sigmas(50.0, "D")[1])
    h = 1e-6 * sz
    c0, ch = concentration(src, 50.0, 0.0, np.array([5.0, 5.0 + h]))
    assert abs(ch - c0) / h * sz / c0 > 0.1


@FAST
@given(
    scheme=schemes,
    stability=classes,
    x=st.floats(0.1, 2000.0),
    y=st.floats(-50.0, 50.0),
    z=st.floats(0.0, 60.0),
    H=st.floats(0.0, 60.0),
)
def test_reciprocity_in_z_and_H(scheme, stability, x, y, z, H):
    """C(x, y, z; H) = C(x, y, H; z): swapping source height and receptor height."""
    a = Source(x=0.0, y=0.0, height=H, emission_rate=7.0, wind_speed=3.0, stability=stability)
    b = Source(x=0.0, y=0.0, height=z, emission_rate=7.0, wind_speed=3.0, stability=stability)
    assert concentration(a, x, y, z, scheme=scheme) == pytest.approx(
        concentration(b, x, y, H, scheme=scheme), rel=1e-13, abs=0.0
    )


@FAST
@given(src=sources(), scheme=schemes, k=st.floats(0.01, 100.0))
def test_linear_in_Q_and_inverse_in_u(src, scheme, k):
    pts = (np.linspace(src.x - 5, src.x + 40, 12)[:, None], src.y + np.linspace(-4, 4, 5)[None, :], 2.0)
    base = concentration(src, *pts, scheme=scheme)
    more_q = Source(src.x, src.y, src.height, src.emission_rate * k, src.wind_speed, src.stability)
    more_u = Source(src.x, src.y, src.height, src.emission_rate, src.wind_speed * k, src.stability)
    tiny = 1e-300  # subnormal tails (below 2.2e-308) carry only a few bits
    np.testing.assert_allclose(concentration(more_q, *pts, scheme=scheme), k * base, rtol=1e-12, atol=tiny)
    np.testing.assert_allclose(concentration(more_u, *pts, scheme=scheme), base / k, rtol=1e-12, atol=tiny)


@FAST
@given(a=sources(), b=sources(), c=sources(), scheme=schemes, wind=st.floats(0.0, 360.0))
def test_superposition(a, b, c, scheme, wind):
    x, y, z = np.meshgrid(np.linspace(-30, 60, 10), np.linspace(-30, 30, 9), np.linspace(0, 40, 5), indexing="ij")
    total = concentration([a, b, c], x, y, z, scheme=scheme, wind_direction=wind)
    parts = sum(single_plume(s, x, y, z, scheme=scheme, wind_direction=wind) for s in (a, b, c))
    np.testing.assert_allclose(total, parts, rtol=1e-14, atol=0)
    assert concentration([], x, y, z).shape == x.shape and not concentration([], x, y, z).any()


@FAST
@given(
    src=sources(),
    scheme=schemes,
    wind=st.floats(-720.0, 720.0),
    back=st.floats(0.0, 100.0),
    side=st.floats(-100.0, 100.0),
    z=st.floats(0.0, 60.0),
)
def test_zero_upwind(src, scheme, wind, back, side, z):
    """C = 0 wherever the downwind distance x' <= 0, for any wind heading."""
    t = np.deg2rad(wind)
    x = src.x - back * np.cos(t) - side * np.sin(t)
    y = src.y - back * np.sin(t) + side * np.cos(t)
    from plumetrace.physics.plume import plume_frame

    downwind, _ = plume_frame(x, y, src.x, src.y, wind)
    if downwind <= 0:
        assert concentration(src, x, y, z, scheme=scheme, wind_direction=wind) == 0.0


def test_source_point_and_its_column_read_zero():
    src = Source(x=3.0, y=4.0, height=5.0, emission_rate=10.0, wind_speed=2.0, stability="A")
    assert not concentration(src, 3.0, 4.0, np.arange(0.0, 10.0)).any()
    assert concentration(src, 4.0, 4.0, 5.0) > 0


@FAST
@given(
    src=sources(),
    scheme=schemes,
    wind=st.floats(0.0, 360.0),
    along=st.floats(0.2, 200.0),
    across=st.floats(-40.0, 40.0),
    z=st.floats(0.0, 60.0),
)
def test_wind_direction_is_a_rigid_rotation(src, scheme, wind, along, across, z):
    """C with heading theta at source + R(theta) p equals C with heading 0 at source + p."""
    t = np.deg2rad(wind)
    rx = src.x + along * np.cos(t) - across * np.sin(t)
    ry = src.y + along * np.sin(t) + across * np.cos(t)
    rotated = concentration(src, rx, ry, z, scheme=scheme, wind_direction=wind)
    reference = concentration(src, src.x + along, src.y + across, z, scheme=scheme)
    assert rotated == pytest.approx(reference, rel=1e-8, abs=1e-300)


@pytest.mark.parametrize("wind,turn", [(90.0, 1), (180.0, 2), (270.0, 3), (-90.0, 3), (450.0, 1)])
def test_quarter_turns_rotate_the_grid_field_exactly(wind, turn):
    """On a square grid centred on the source, a 90-degree heading is np.rot90 of the field."""
    src = Source(x=0.0, y=0.0, height=3.0, emission_rate=10.0, wind_speed=4.0, stability="C")
    ax = np.arange(-8.0, 9.0)
    x, y, z = np.meshgrid(ax, ax, np.arange(0.0, 6.0), indexing="ij")
    base = concentration(src, x, y, z)
    turned = concentration(src, x, y, z, wind_direction=wind)
    np.testing.assert_array_equal(turned, np.rot90(base, k=turn, axes=(0, 1)))


@settings(max_examples=4 * FAST.max_examples, deadline=None)
@given(
    src=sources(),
    scheme=schemes,
    wind=st.floats(-400.0, 400.0),
    x=st.floats(-1e3, 1e3) | st.floats(-1e-200, 1e-200),
    y=st.floats(-1e3, 1e3),
    z=st.floats(0.0, 1e3),
)
def test_finite_and_non_negative_everywhere(src, scheme, wind, x, y, z):
    """Even a hair downwind (x' below a micrometre: sigma^2 underflows, ISC3's sigma_y fit turns
    negative) the field is finite and >= 0."""
    for px in (x, src.x + x):
        c = concentration(src, px, y, z, scheme=scheme, wind_direction=wind)
        assert np.isfinite(c) and c >= 0.0


def test_a_hair_downwind_reads_zero():
    src = Source(x=1e-300, y=0.0, height=1.0, emission_rate=1.0, wind_speed=1.0, stability="A")
    for scheme in SCHEMES:
        assert concentration(src, 2e-300, 0.0, 1.0, scheme=scheme) == 0.0
        assert concentration(src, 1e-7, 0.0, 1.0, scheme=scheme) == 0.0


def test_float64_keeps_deep_tails():
    src = Source(x=0.0, y=0.0, height=2.0, emission_rate=5.0, wind_speed=10.0, stability="D")
    c = concentration(src, 1.0, 0.0, 0.0)  # 2 m below a plume 6 cm thick: exp(-555)
    assert c.dtype == np.float64 and 1e-250 < c < 1e-200


def test_broadcasting():
    src = Source(x=0.0, y=0.0, height=2.0, emission_rate=1.0, wind_speed=1.0, stability="D")
    out = concentration(src, np.ones((3, 1, 1)), np.zeros((1, 4, 1)), np.zeros((1, 1, 5)))
    assert out.shape == (3, 4, 5)
    assert np.ndim(concentration(src, 1.0, 0.0, 0.0)) == 0


@pytest.mark.parametrize(
    "kwargs,named",
    [
        (dict(stability="G"), "'G'"),
        (dict(wind_speed=0.0), "0.0"),
        (dict(wind_speed=-2.0), "-2.0"),
        (dict(emission_rate=-1.0), "-1.0"),
        (dict(height=-3.0), "-3.0"),
        (dict(wind_speed=float("nan")), "nan"),
        (dict(wind_speed="fast"), "'fast'"),
    ],
)
def test_bad_sources(kwargs, named):
    params = dict(x=0.0, y=0.0, height=1.0, emission_rate=1.0, wind_speed=1.0, stability="D") | kwargs
    with pytest.raises(PlumetraceError, match=named):
        Source(**params)


def test_bad_scheme_and_heading_and_source_type():
    src = Source(x=0.0, y=0.0, height=1.0, emission_rate=1.0, wind_speed=1.0, stability="D")
    with pytest.raises(PlumetraceError, match="'isc'"):
        concentration(src, 1.0, 0.0, 0.0, scheme="isc")
    with pytest.raises(PlumetraceError, match="inf"):
        concentration(src, 1.0, 0.0, 0.0, wind_direction=float("inf"))
    with pytest.raises(PlumetraceError, match="not a plumetrace.physics.Source"):
        concentration([src, (0, 0, 1)], 1.0, 0.0, 0.0)
