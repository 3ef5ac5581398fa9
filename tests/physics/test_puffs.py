"""The puff model against the steady plume, the meandering-plume picture (Gifford 1959), mass
balance, intermittency and batch-layout independence. Tolerances are stated at each test with
the value measured when it was written."""

import math

import numpy as np
import pytest

from plumetrace.errors import PlumetraceError
from plumetrace.physics import Source, concentration, sigmas
from plumetrace.physics.puff_field import puff_concentration, puff_factors
from plumetrace.physics.puff_kernels import point_puff_sum
from plumetrace.physics.puffs import NOISE_BLOCK, PuffConfig, puff_init, puff_step

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")  # no nan/inf on the way
BACKENDS = ["numpy"] + (["numba"] if point_puff_sum() is not None else [])

H = 2.0
U = 2.0


def _source(stability: str, x: float = 0.0, y: float = 0.0, q: float = 1.0) -> Source:
    return Source(x=x, y=y, height=H, emission_rate=q, wind_speed=U, stability=stability)


def _run(state, config, steps: int):
    for _ in range(steps):
        puff_step(state, config)
    return state


def _line(x: float, ys, z: float, n_episodes: int) -> np.ndarray:
    ys = np.asarray(ys, dtype=np.float64)
    points = np.stack([np.full_like(ys, x), ys, np.full_like(ys, z)], axis=-1)
    return np.broadcast_to(points, (n_episodes, *points.shape))


def _gifford_sigma(x: float, stability: str, meander_deg: float, tau: float) -> float:
    """sqrt(sigma_y^2 + sigma_m^2): sigma_m^2 = u^2 Var(int_0^T phi dt) for an OU heading phi of
    std theta and correlation time tau, T = x / u the travel time: 2 theta^2 tau^2 (T/tau - 1 + e^(-T/tau))."""
    sigma_y, _ = sigmas(x, stability)
    T, theta = x / U, math.radians(meander_deg)
    sigma_m = U * theta * math.sqrt(2 * tau**2 * (T / tau - 1 + math.exp(-T / tau)))
    return math.sqrt(float(sigma_y) ** 2 + sigma_m**2)


@pytest.mark.parametrize("stability", ["D", "F"])
def test_no_meander_dense_release_is_the_steady_plume(stability):
    """Meander off, 8 puffs per 0.1 s (0.025 m apart at u = 2 m/s, against sigma_y = 0.32 m (D) and
    0.16 m (F) at x = 4 m): the sum over puffs is a Riemann sum of the steady plume's along-wind
    integral. It differs only by along-wind diffusion (sigma_x = sigma_y: puffs from nearby
    distances with other sigmas leak in), which is second order in sigma_y'(x) and vanishes on the
    centre line to first order. Measured: centre line |rel| <= 1.5e-7 (D), 1.2e-9 (F); at one
    sigma_y crosswind -0.63% (D), -0.16% (F). Tolerance: 1e-5 on the centre line, 1% crosswind
    (about 1.5x the measured along-wind-diffusion bias for D)."""
    config = PuffConfig(time_step=0.1, puffs_per_step=8, lifetime=7.0)
    src = _source(stability)
    state = _run(puff_init(config, [src], 0.0, 1, np.random.default_rng(0)), config, config.age_slots + 2)
    points = []
    for x in (4.0, 8.0):
        sigma_y, _ = sigmas(x, stability)
        points += [(x, 0.0, H), (x, float(sigma_y), H)]
    points = np.array(points)
    # time average over 8 steps (the field is stationary here: this checks that too)
    mean = np.mean([puff_concentration(_run(state, config, 1), points[None])[0] for _ in range(8)], axis=0)
    steady = concentration(src, points[:, 0], points[:, 1], points[:, 2])
    rel = mean / steady - 1
    assert np.abs(rel[0::2]).max() < 1e-5, rel
    assert np.abs(rel[1::2]).max() < 0.01, rel
    assert np.abs(rel[1::2]).max() > 0, "along-wind diffusion should show off the centre line"


@pytest.mark.parametrize("stability", ["D", "F"])
def test_meander_widens_the_mean_plume_as_gifford(stability):
    """Meander 10 degrees, correlation time 1 s, u = 2 m/s, x = 8 m: the time-averaged crosswind
    spread (second moment of the mean profile at the source height over 21 points, 64 episodes x
    1200 steps of 0.1 s, about 7700 correlation times) against Gifford's sqrt(sigma_y^2 + sigma_m^2)
    = 1.070 m (D, steady sigma_y 0.640 m) and 0.915 m (F, 0.320 m). Measured ratio - 1 at
    seed 1: +0.19% (D), -0.48% (F). Tolerance 6%: over seeds 1-6 at 600 steps the ratio - 1 ran from -2.1% to
    +4.4% (std 1.9%, so about 1.35% at 1200 steps: 6% is over 4 std), from the sampling of a
    slowly wandering plume, with small biases from cos(phi) < 1 and puffs of other ages at x."""
    x, tau, meander = 8.0, 1.0, 10.0
    config = PuffConfig(time_step=0.1, puffs_per_step=2, lifetime=5.0, meander=meander, meander_time=tau)
    E = 64
    state = _run(puff_init(config, [_source(stability)], 0.0, E, np.random.default_rng(1)), config, config.age_slots)
    ys = np.linspace(-5.5, 5.5, 21)
    points = _line(x, ys, H, E)
    total = np.zeros_like(ys)
    for _ in range(1200):
        total += puff_concentration(_run(state, config, 1), points).sum(axis=0)
    spread = math.sqrt((total * ys**2).sum() / total.sum())
    steady_sigma = float(sigmas(x, stability)[0])
    expected = _gifford_sigma(x, stability, meander, tau)
    assert spread > 1.5 * steady_sigma
    assert abs(spread / expected - 1) < 0.06, f"spread {spread:.3f} m vs Gifford {expected:.3f} m"


def test_intermittency_falls_off_the_centre_line_and_with_distance():
    """Share of steps a point reads above a threshold (10% of the steady centre-line value at 8 m),
    meander 15 degrees: higher on the centre line than 1.5 m across, and at 4 m than at 12 m
    downwind; the threshold gives zero readings off a puff. Ordering only, no tolerance; measured
    shares at seed 2: 0.69 (4 m), 0.55 (12 m), 0.63 (8 m centre), 0.42 (8 m, 1.5 m across)."""
    tau = 2.0
    src = _source("D")
    level = 0.1 * float(concentration(src, 8.0, 0.0, H))
    config = PuffConfig(time_step=0.1, puffs_per_step=2, lifetime=8.0, meander=15.0, meander_time=tau, threshold=level)
    E = 32
    state = _run(puff_init(config, [src], 0.0, E, np.random.default_rng(2)), config, config.age_slots)
    points = np.broadcast_to(np.array([(4.0, 0.0, H), (12.0, 0.0, H), (8.0, 0.0, H), (8.0, 1.5, H)]), (E, 4, 3))
    hits = np.zeros(4)
    steps = 300
    for _ in range(steps):
        reading = puff_concentration(_run(state, config, 1), points, config.threshold)
        assert ((reading == 0) | (reading >= level)).all()
        hits += (reading > 0).sum(axis=0)
    share = hits / (steps * E)
    near, far, centre, off = share
    assert near > far, share
    assert centre > off, share
    assert 0 < off and far < 1, share  # intermittent: neither always on nor always off


def test_mass_is_conserved():
    """Live mass = released - culled, with culls by lifetime and by distance and a wandering speed.
    Tolerance 1e-12 relative: float64 sums of ~1e4 terms."""
    config = PuffConfig(
        time_step=0.2, puffs_per_step=3, lifetime=4.0, cull_distance=5.0, meander=20.0, speed_meander=0.5
    )
    sources = [[_source("C", q=1.5), _source("E", x=3.0, y=-2.0, q=0.5)], [_source("A"), _source("F", q=2.0)]]
    state = puff_init(config, sources, [0.0, 30.0], 2, np.random.default_rng(3))
    for step in range(1, 60):
        puff_step(state, config)
        live = np.where(state.alive, state.mass, 0.0).sum(axis=-1)
        np.testing.assert_allclose(live, state.released - state.culled, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(state.released, state.source_q * config.time_step * step, rtol=1e-12)
    assert (state.culled > 0).all()
    assert not state.alive.all()  # the distance cull ran before the lifetime one


def test_same_seed_same_field_in_any_batch_layout():
    """Episode 2 of a batch of 4 (own sources and heading) equals that episode run alone, bit for
    bit, over more than one noise block; and a plain Generator gives episode 0 the same wind for
    E = 1 and E = 4. Exact: each episode has its own Generator and every operation is per row."""
    config = PuffConfig(time_step=0.1, puffs_per_step=2, lifetime=3.0, meander=12.0, speed_meander=0.3)
    children = np.random.SeedSequence(7).spawn(4)
    sources = [[_source(c, x=i, y=-i)] for i, c in enumerate("ABDF")]
    headings = [0.0, 45.0, 90.0, 200.0]
    many = puff_init(config, sources, headings, 4, [np.random.default_rng(s) for s in children])
    one = puff_init(config, [sources[2]], [headings[2]], 1, [np.random.default_rng(children[2])])
    points = np.array([[(3.0, 1.0, H), (5.0, -2.0, 0.0)]])
    for _ in range(NOISE_BLOCK + 20):
        puff_step(many, config)
        puff_step(one, config)
    np.testing.assert_array_equal(many.direction[2:3], one.direction)
    np.testing.assert_array_equal(many.x[2:3], one.x)
    for backend in BACKENDS:
        np.testing.assert_array_equal(
            puff_concentration(many, np.repeat(points, 4, axis=0), backend=backend)[2:3],
            puff_concentration(one, points, backend=backend),
        )
    a = _run(puff_init(config, sources[0], 0.0, 1, np.random.default_rng(11)), config, 30)
    b = _run(puff_init(config, sources[0], 0.0, 4, np.random.default_rng(11)), config, 30)
    np.testing.assert_array_equal(a.direction, b.direction[:1])
    assert len(set(b.direction)) == 4  # episodes get different winds


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"time_step": 0.0}, "time_step 0.0"),
        ({"puffs_per_step": 0}, "puffs_per_step 0"),
        ({"puffs_per_step": 1.5}, "puffs_per_step 1.5"),
        ({"meander": 95.0}, "meander 95.0"),
        ({"meander_time": float("nan")}, "meander_time nan"),
        ({"cull_distance": -1.0}, "cull_distance -1.0"),
        ({"threshold": -0.1}, "threshold -0.1"),
        ({"scheme": "gaussian"}, "sigma scheme 'gaussian'"),
        ({"lifetime": 1e9}, "slots per source"),
    ],
)
def test_config_errors_are_one_line(kwargs, fragment):
    with pytest.raises(PlumetraceError) as info:
        PuffConfig(**kwargs)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_init_and_points_errors():
    config = PuffConfig()
    with pytest.raises(PlumetraceError, match="episodes' lists given for 3"):
        puff_init(config, [[_source("D")], [_source("D")]], 0.0, 3, np.random.default_rng(0))
    with pytest.raises(PlumetraceError, match="must be a numpy Generator"):
        puff_init(config, [_source("D")], 0.0, 1, 5)
    with pytest.raises(PlumetraceError, match="or 2 of them"):
        puff_init(config, [_source("D")], [0.0, 1.0, 2.0], 2, np.random.default_rng(0))
    with pytest.raises(PlumetraceError, match="finite heading"):
        puff_init(config, [_source("D")], "east", 2, np.random.default_rng(0))
    state = puff_init(config, [_source("D")], 0.0, 2, np.random.default_rng(0))
    with pytest.raises(PlumetraceError, match=r"must be \(E=2, N, 3\)"):
        puff_concentration(state, np.zeros((1, 4, 3)))
    with pytest.raises(PlumetraceError, match="threshold -1"):
        puff_concentration(state, np.zeros((2, 4, 3)), -1)
    with pytest.raises(PlumetraceError, match="puff backend 'cuda' must be"):
        puff_concentration(state, np.zeros((2, 4, 3)), backend="cuda")
    with pytest.raises(PlumetraceError, match="puff backend 'cuda' must be"):
        puff_step(state, config, backend="cuda")
    with pytest.raises(PlumetraceError, match="cutoff_sigmas 0 must be"):
        puff_concentration(state, np.zeros((2, 4, 3)), cutoff_sigmas=0)


def _developed_batch():
    """Four episodes, two sources of different classes each, meander and speed meander on, every
    slot in use; points near and far from the plume, on the ground and aloft."""
    config = PuffConfig(time_step=0.25, puffs_per_step=2, lifetime=6.0, meander=15.0, speed_meander=0.3)
    sources = [
        [_source(a, x=i, y=-i), _source(b, x=-2.0, y=3.0 + i, q=0.5)]
        for i, (a, b) in enumerate(["AD", "BE", "CF", "DA"])
    ]
    state = _run(puff_init(config, sources, [0.0, 30.0, 100.0, 250.0], 4, np.random.default_rng(3)), config, 30)
    points = np.random.default_rng(4).uniform((-20.0, -20.0, 0.0), (20.0, 20.0, 6.0), size=(4, 64, 3))
    return state, points


@pytest.mark.skipif(point_puff_sum() is None, reason="numba (the [bayes] extra) is not installed")
def test_numba_and_numpy_sums_agree():
    """The compiled loop and the NumPy path give the same readings to rtol 1e-12 (measured 1.3e-15:
    summation order and the scalar vs SIMD exp), and "auto" is the compiled loop."""
    state, points = _developed_batch()
    fast = puff_concentration(state, points, backend="numba")
    slow = puff_concentration(state, points, backend="numpy")
    assert (slow > 0).mean() > 0.5  # most points read something: the comparison has content
    np.testing.assert_allclose(fast, slow, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(puff_concentration(state, points), fast)
    np.testing.assert_array_equal(puff_concentration(state, points, 1e-3, "numba"), np.where(fast >= 1e-3, fast, 0.0))


@pytest.mark.skipif(point_puff_sum() is None, reason="numba (the [bayes] extra) is not installed")
@pytest.mark.parametrize(
    ("cull_distance", "puffs_per_step", "speed_meander"),
    [(6.0, 2, 0.0), (math.inf, 2, 0.0), (6.0, 9, 0.4), (4.0, 2, 0.4)],
)
def test_numba_and_numpy_steps_agree_bit_for_bit(cull_distance, puffs_per_step, speed_meander):
    """puff_step's compiled pass does the NumPy path's operations in its order: after 300 steps
    (culling by distance and by age, two classes per episode, past a redraw of the wind noise;
    216 slots with 9 puffs per step, so the culled grams' pairwise sum splits its halves; a
    wandering speed, so the factors are per slot) every array is equal, not close."""
    config = PuffConfig(
        time_step=0.25, puffs_per_step=puffs_per_step, lifetime=6.0, meander=15.0, cull_distance=cull_distance,
        speed_meander=speed_meander, speed_time=2.0,
    )  # fmt: skip
    sources = [[_source(a, x=i), _source(b, y=2.0, q=0.5)] for i, (a, b) in enumerate(["AD", "CF", "EB"])]
    states = {b: puff_init(config, sources, [0.0, 30.0, 200.0], 3, np.random.default_rng(5)) for b in BACKENDS}
    for _ in range(300):
        for backend, state in states.items():
            puff_step(state, config, backend=backend)
    fast, slow = states["numba"], states["numpy"]
    assert slow.culled.sum() > 0  # culling happened (by age, and by distance when finite)
    assert slow.alive.all() == math.isinf(cull_distance)
    names = ("x", "y", "age", "travel", "alive", "mass", "released", "culled", "direction", "log_speed", "steps")
    names += ("noise",) + (("sigma_y", "sigma_z", "amplitude", "inv_y", "inv_z") if speed_meander else ())
    for name in names:
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
    for a, b in zip(puff_factors(fast).__dict__.items(), puff_factors(slow).__dict__.items()):
        if isinstance(a[1], np.ndarray):
            np.testing.assert_array_equal(a[1], b[1], err_msg=a[0])


@pytest.mark.skipif(point_puff_sum() is None, reason="numba (the [bayes] extra) is not installed")
def test_the_compiled_pairwise_sum_is_numpys():
    """The culled grams are summed in the compiled step as NumPy sums a row: float for float, at
    lengths below 8, within a block of 128, and split in halves above (sums of mixed magnitudes,
    where another order would round differently)."""
    import numba

    from plumetrace.physics.puff_kernels import fused_step_kernel

    fused_step_kernel()  # binds the compiled helpers
    from plumetrace.physics import puff_kernels

    pairwise = puff_kernels._pairwise_sum
    assert isinstance(pairwise, numba.core.registry.CPUDispatcher)
    rng = np.random.default_rng(0)
    differ = 0
    for n in (1, 7, 8, 13, 112, 128, 129, 216, 1000, 4099):
        rows = rng.standard_normal((20, n)) * 10.0 ** rng.integers(-8, 8, size=(20, n))
        want = rows.sum(axis=-1)
        got = np.array([pairwise(np.ascontiguousarray(r), n) for r in rows])
        np.testing.assert_array_equal(got, want, err_msg=f"n={n}")
        differ += int((np.cumsum(rows, axis=-1)[:, -1] != want).sum())
    assert differ > 0  # a plain running sum would not have passed


@pytest.mark.skipif(point_puff_sum() is None, reason="numba (the [bayes] extra) is not installed")
@pytest.mark.parametrize("k", [2.0, 4.0, 8.0])
def test_sigma_cutoff_error_is_within_its_bound(k):
    """Skipping puffs more than k sigmas from a point lowers its reading, by at most
    2 exp(-k^2/2) x the episode's sum of live puff amplitudes (the docstring's bound)."""
    state, points = _developed_batch()
    exact = puff_concentration(state, points, backend="numpy")
    cut = puff_concentration(state, points, cutoff_sigmas=k)
    bound = 2 * math.exp(-0.5 * k * k) * state.amplitude.reshape(4, -1).sum(axis=1)[:, None]
    error = exact - cut
    assert (error >= -1e-12 * exact).all()  # only terms dropped (up to summation rounding)
    assert (error <= bound).all()
    assert (error > 1e-12 * exact).any()  # the cutoff did drop something


def test_benchmark_script_runs_once():
    """benchmarks/puff_speed.py at a tiny size: it runs and prints every row (no timing asserted)."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "benchmarks" / "puff_speed.py"
    args = ["--seconds", "0.01", "--episodes", "4"]
    proc = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for row in (
        "core steady E=4",
        "core puffs E=4",
        "physics puffs E=4 numpy",
        "single env steady",
        "single env puffs",
    ):
        assert row in proc.stdout


@pytest.mark.parametrize("heading", [30.0, 90.0, 225.0])
def test_a_wind_heading_rotates_the_puff_field(heading):
    """Meander off: the field under heading h at points rotated by h about the source equals the
    field under heading 0 (rtol 1e-9: rounding of cos/sin in the advection; measured 3e-15 to 1.4e-14),
    and matches the steady plume on the centre line as at heading 0 (1e-5, as above)."""
    config = PuffConfig(time_step=0.1, puffs_per_step=8, lifetime=5.0)
    src = Source(x=1.0, y=-2.0, height=H, emission_rate=1.0, wind_speed=3.0, stability="C")
    local = np.array([(6.0, 0.0, H), (6.0, 0.3, 1.0), (3.0, -0.5, 0.5)])
    t = math.radians(heading)
    rotated = local.copy()
    rotated[:, 0] = src.x + local[:, 0] * math.cos(t) - local[:, 1] * math.sin(t)
    rotated[:, 1] = src.y + local[:, 0] * math.sin(t) + local[:, 1] * math.cos(t)
    base = local + (src.x, src.y, 0.0)
    fields = []
    for h, points in ((0.0, base), (heading, rotated)):
        state = _run(puff_init(config, [src], h, 1, np.random.default_rng(0)), config, config.age_slots + 2)
        fields.append(puff_concentration(state, points[None])[0])
    np.testing.assert_allclose(fields[1], fields[0], rtol=1e-9)
    steady = concentration(src, rotated[0, 0], rotated[0, 1], rotated[0, 2], wind_direction=heading)
    assert abs(fields[1][0] / steady - 1) < 1e-5


@pytest.mark.parametrize("backend", BACKENDS)
def test_age_tables_give_the_per_step_sigmas(backend):
    """With a steady wind speed a puff's sigmas are looked up by its age (u * age is its travel):
    the field must be the one of the per-step formula (a meandering speed, tiny, keeps that path),
    to float rounding (travel summed step by step against u * age: relative 1e-9 measured 1e-13)."""
    sources = [[_source("D", q=1.0), _source("B", x=3.0, y=2.0, q=2.0)]] * 3
    tabled = PuffConfig(time_step=0.2, puffs_per_step=3, lifetime=4.0, meander=12.0, meander_time=2.0)
    plain = PuffConfig(
        time_step=0.2, puffs_per_step=3, lifetime=4.0, meander=12.0, meander_time=2.0, speed_meander=1e-300
    )
    a = puff_init(tabled, sources, 30.0, 3, np.random.default_rng(4))
    b = puff_init(plain, sources, 30.0, 3, np.random.default_rng(4))
    assert a.aged is not None and b.aged is None
    points = np.random.default_rng(0).uniform([0, -4, 0], [10, 6, 4], size=(3, 50, 3))
    for _ in range(45):  # past the ring's length: slots are reused
        puff_step(a, tabled, backend)
        puff_step(b, plain, backend)
        got = puff_concentration(a, points, backend=backend)
        want = puff_concentration(b, points, backend=backend)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-300)
    assert (got > 0).mean() > 0.2


@pytest.mark.skipif(point_puff_sum() is None, reason="numba (the [bayes] extra) is not installed")
@pytest.mark.parametrize("cutoff_sigmas", [None, 3.0])
def test_the_compiled_aged_sum_adds_each_points_terms_in_slot_order(cutoff_sigmas):
    """The compiled sum with age tables loads each puff once for all of an episode's points; each
    point's sum must still be the one of a plain loop over points, then sources, ring blocks and
    puffs (slot order), term for term: bit for bit against that loop in Python (math.exp is libm's
    exp, as numba's)."""
    config = PuffConfig(time_step=0.25, puffs_per_step=2, lifetime=5.0, meander=15.0)
    sources = [[_source(a, x=i, y=-i), _source(b, x=-2.0, y=1.0 + i, q=0.5)] for i, (a, b) in enumerate(["AD", "CF"])]
    state = _run(puff_init(config, sources, [0.0, 100.0], 2, np.random.default_rng(3)), config, 37)
    points = np.random.default_rng(4).uniform((-3.0, -6.0, 0.0), (9.0, 6.0, 5.0), size=(2, 5, 3))
    got = puff_concentration(state, points, backend="numba", cutoff_sigmas=cutoff_sigmas)
    cutoff = 745.2 if cutoff_sigmas is None else min(745.2, 0.5 * cutoff_sigmas**2)
    _, _, amp, inv_y, inv_z = state.aged
    k, n_ages = config.puffs_per_step, config.age_slots
    want = np.zeros((2, 5))
    for e in range(2):
        r = int(state.steps[e] - 1) % n_ages
        for n, (px, py, pz) in enumerate(points[e]):
            total = 0.0
            for s in range(2):
                below2, above2 = (pz - state.source_h[e, s]) ** 2, (pz + state.source_h[e, s]) ** 2
                for p in range(config.slots):
                    if not state.alive[e, s, p]:
                        continue
                    q = ((r - p // k) % n_ages) * k + p % k
                    dx, dy = px - state.x[e, s, p], py - state.y[e, s, p]
                    lateral = (dx * dx + dy * dy) * inv_y[e, s, q]
                    low, high = below2 * inv_z[e, s, q] + lateral, above2 * inv_z[e, s, q] + lateral
                    if lateral <= cutoff and low <= cutoff:
                        total += amp[e, s, q] * (math.exp(-low) + (math.exp(-high) if high <= cutoff else 0.0))
            want[e, n] = total
    assert (want > 0).mean() > 0.15  # measured 0.2 at 3 sigmas, 0.5 without a cutoff
    np.testing.assert_array_equal(got, want)
