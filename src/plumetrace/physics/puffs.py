"""Puffs: a moving, meandering, intermittent plume (the physics; envs/moving.py runs it in the core).

Each source releases ``puffs_per_step`` puffs per time step, each carrying ``emission_rate *
time_step / puffs_per_step`` grams. A puff is advected by the episode's wind: the mean heading
plus a direction deviation that wanders as an Ornstein-Uhlenbeck process (stationary std
``meander`` degrees, correlation time ``meander_time``), times an optional lognormal speed
factor (its log an OU process, mean factor 1). A puff is a 3-D Gaussian with sigma_x = sigma_y
= sigma_y(d) and sigma_z(d) of the steady model's dispersion scheme, d its travel distance (path
length), reflected at the ground as in the steady model; it is culled past ``lifetime`` seconds
or ``cull_distance`` metres from its source. With meander off and dense release the sum over
puffs is the steady plume (paper Eq. gpm) up to along-wind diffusion (tests/physics/test_puffs.py).

Batch: E episodes x S sources x P slots, NumPy arrays; P = puffs_per_step * ceil(lifetime /
time_step) slots form a ring buffer, so the slots a step writes hold puffs exactly past their
lifetime and there is no Python loop over puffs.

Randomness: one Generator per episode (children of the injected Generator's SeedSequence, via
``SeedSequence.spawn``, or handed in one per episode), drawn in blocks of ``NOISE_BLOCK`` steps,
so an episode's wind is the same whichever batch it sits in. (The keyed counter-based noise of
evaluation/noise.py sits in a higher layer, which physics may not import.)

This module holds the config, the state, puff_init, puff_select/puff_put and puff_step; the
per-puff factors and the concentration sum over puffs (puff_concentration) are in
physics/puff_field.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plumetrace.errors import PlumetraceError, check
from plumetrace.physics.dispersion import check_scheme
from plumetrace.physics.plume import Source, _finite, wind_axes
from plumetrace.physics.puff_field import _SQRT_2PI_CUBED, _age_tables, _update_factors, _update_sigmas
from plumetrace.physics.puff_kernels import factor_kernel, fused_step_kernel

NOISE_BLOCK = 256
"""Steps of wind noise an episode's Generator draws at a time (fixed: it sets the draw order)."""


@dataclass(frozen=True)
class PuffConfig:
    """How sources release puffs and how the wind moves them (inert: validated, never acts)."""

    time_step: float = 0.1
    """Seconds of simulated time per puff_step (> 0)."""
    puffs_per_step: int = 1
    """Puffs each source releases per step, spread evenly in the step (>= 1)."""
    meander: float = 0.0
    """Stationary std of the wind heading's deviation from its mean, degrees (0 = no meander; < 90)."""
    meander_time: float = 10.0
    """Correlation time of the heading's OU process, seconds (> 0)."""
    speed_meander: float = 0.0
    """Stationary std of the log wind-speed factor's OU process (0 = steady speed; < 2)."""
    speed_time: float = 10.0
    """Correlation time of the speed factor's OU process, seconds (> 0)."""
    lifetime: float = 30.0
    """Seconds after which a puff is culled (> 0); sets the slot count with time_step."""
    cull_distance: float = 100.0
    """Metres from its source beyond which a puff is culled (> 0; inf keeps it to lifetime)."""
    threshold: float = 0.0
    """Detection threshold, g/m^3 (>= 0): readings below it are 0; pass it to puff_concentration."""
    relative_threshold: float = 0.0
    """Detection threshold as a fraction of the map's steady peak concentration (>= 0, < 1; applied by the env)."""
    scheme: str = "briggs_rural"
    """Sigma scheme of the puffs' growth, as for the steady plume."""

    def __post_init__(self) -> None:
        def positive(name: str) -> None:
            value = getattr(self, name)
            check(_finite(value) and value > 0, f"puff {name} {value!r} must be a finite number > 0")

        for name in ("time_step", "meander_time", "speed_time", "lifetime"):
            positive(name)
        check(
            isinstance(self.puffs_per_step, (int, np.integer))
            and not isinstance(self.puffs_per_step, bool)
            and self.puffs_per_step >= 1,
            f"puff puffs_per_step {self.puffs_per_step!r} must be an integer >= 1",
        )
        check(
            _finite(self.meander) and 0 <= self.meander < 90,
            f"puff meander {self.meander!r} degrees must be >= 0 and < 90",
        )
        check(
            _finite(self.speed_meander) and 0 <= self.speed_meander < 2,
            f"puff speed_meander {self.speed_meander!r} must be >= 0 and < 2",
        )
        check(
            isinstance(self.cull_distance, (int, float, np.integer, np.floating))
            and not isinstance(self.cull_distance, bool)
            and self.cull_distance > 0,
            f"puff cull_distance {self.cull_distance!r} m must be > 0 (inf allowed)",
        )
        check(
            _finite(self.threshold) and self.threshold >= 0,
            f"puff threshold {self.threshold!r} g/m^3 must be a finite number >= 0",
        )
        check(
            _finite(self.relative_threshold) and 0 <= self.relative_threshold < 1,
            f"puff relative_threshold {self.relative_threshold!r} must be a number >= 0 and < 1",
        )
        check_scheme(self.scheme)
        n_age = math.ceil(self.lifetime / self.time_step)
        check(
            n_age * self.puffs_per_step <= 1_000_000,
            f"puff lifetime {self.lifetime!r} s / time_step {self.time_step!r} s x puffs_per_step "
            f"{self.puffs_per_step!r} gives {n_age * self.puffs_per_step} slots per source; at most 1,000,000",
        )

    @property
    def age_slots(self) -> int:
        """Steps a puff can live: the ring buffer's length in steps."""
        return math.ceil(self.lifetime / self.time_step)

    @property
    def slots(self) -> int:
        """P, puff slots per source and episode."""
        return self.age_slots * self.puffs_per_step

    @property
    def release_rate(self) -> float:
        """Puffs per second and source."""
        return self.puffs_per_step / self.time_step


@dataclass
class PuffState:
    """The puffs of E episodes x S sources x P slots, and each episode's wind. Arrays are (E, S, P)
    unless noted; dead slots keep stale values and weigh nothing."""

    x: np.ndarray
    y: np.ndarray
    age: np.ndarray
    """Seconds since release."""
    travel: np.ndarray
    """Path length since release, metres: the d of sigma(d)."""
    mass: np.ndarray
    """Grams carried."""
    alive: np.ndarray
    sigma_y: np.ndarray
    sigma_z: np.ndarray
    source_x: np.ndarray
    """(E, S) source positions, heights, emission rates (g/s) and mean wind speeds (m/s)."""
    source_y: np.ndarray
    source_h: np.ndarray
    source_q: np.ndarray
    source_u: np.ndarray
    stability: np.ndarray
    """(E, S) Pasquill-Gifford classes ('<U1')."""
    heading_cos: np.ndarray
    """(E,) cos and sin of the mean wind heading (exact at multiples of 90 degrees, as the steady model)."""
    heading_sin: np.ndarray
    direction: np.ndarray
    """(E,) current heading deviation from the mean, radians."""
    log_speed: np.ndarray
    """(E,) current OU value of the log speed factor."""
    released: np.ndarray
    """(E, S) grams released so far."""
    culled: np.ndarray
    """(E, S) grams culled so far."""
    rngs: list
    """One Generator per episode."""
    noise: np.ndarray
    """(E, NOISE_BLOCK, 2) pre-drawn standard normals (heading, speed) for the next steps."""
    amplitude: np.ndarray | None = None
    """Per-puff factors for puff_concentration, made by puff_step (amplitude 0 when dead)."""
    inv_y: np.ndarray | None = None
    inv_z: np.ndarray | None = None
    steps: np.ndarray | None = None
    """(E,) int64 steps each episode has taken: its place in the ring of slots and in its noise block."""
    aged: tuple | None = None
    """With a steady wind speed: (E, S, P) tables, in age order, of sigma_y, sigma_z, amplitude
    (when alive), 1/(2 sy^2) and 1/(2 sz^2); a puff's factors are then a lookup by its age, made
    where the concentration is summed, not a sigma formula per puff and step (the per-slot arrays
    sigma_y ... inv_z are then filled only by puff_factors). None when the speed meanders (travel
    is then path-dependent)."""
    puffs_per_step: int = 1
    """k of the config: slot p of the ring is the (p mod k)-th puff of its release step."""
    scheme: str = "briggs_rural"

    @property
    def n_episodes(self) -> int:
        return self.x.shape[0]

    @property
    def height(self) -> np.ndarray:
        """(E, S, P) view of source_h: every puff of a source travels at its height."""
        return np.broadcast_to(self.source_h[..., None], self.x.shape)

    def wind_velocity(self, speed_meander: float) -> tuple[np.ndarray, np.ndarray]:
        """(E, S) velocity components (m/s) of the current wind at each source."""
        c, s = np.cos(self.direction), np.sin(self.direction)
        cos = self.heading_cos * c - self.heading_sin * s
        sin = self.heading_sin * c + self.heading_cos * s
        # exp(X - v/2) with X ~ N(0, v): the speed factor has mean 1, whatever its spread
        factor = np.exp(self.log_speed - 0.5 * speed_meander**2)
        speed = self.source_u * factor[:, None]
        return speed * cos[:, None], speed * sin[:, None]


def _episode_sources(sources, n_episodes: int) -> list[list[Source]]:
    check(
        isinstance(n_episodes, (int, np.integer)) and not isinstance(n_episodes, bool) and n_episodes >= 1,
        f"puff episode count {n_episodes!r} must be an integer >= 1",
    )
    if isinstance(sources, Source):
        sources = [sources]
    sources = list(sources)
    check(len(sources) > 0, "puff sources: give at least one Source")
    if all(isinstance(s, Source) for s in sources):
        return [sources] * n_episodes
    rows = [[s] if isinstance(s, Source) else list(s) for s in sources]
    check(
        len(rows) == n_episodes,
        f"puff sources: {len(rows)} episodes' lists given for {n_episodes} episodes (give one, or one per episode)",
    )
    widths = {len(r) for r in rows}
    check(len(widths) == 1, f"puff sources: every episode needs the same source count, got {sorted(widths)}")
    for row in rows:
        for s in row:
            check(isinstance(s, Source), f"puff source {s!r} is not a plumetrace.physics.Source")
    return rows


def _episode_rngs(rng, n_episodes: int) -> list[np.random.Generator]:
    if isinstance(rng, np.random.Generator):
        seed_seq = rng.bit_generator.seed_seq
        if not isinstance(seed_seq, np.random.SeedSequence):  # a Generator built without one
            seed_seq = np.random.SeedSequence(rng.integers(2**63, size=4))
        # child i of a SeedSequence does not depend on how many are spawned: episode i is the
        # same for E = 1 and E = 4 from the same Generator
        return [np.random.default_rng(s) for s in seed_seq.spawn(n_episodes)]
    if isinstance(rng, np.random.SeedSequence):
        return [np.random.default_rng(s) for s in rng.spawn(n_episodes)]
    if isinstance(rng, (list, tuple)):
        check(len(rng) == n_episodes, f"puff rngs: {len(rng)} given for {n_episodes} episodes")
        out = []
        for r in rng:
            check(
                isinstance(r, (np.random.Generator, np.random.SeedSequence)),
                f"puff rng {r!r} is not a numpy Generator or SeedSequence",
            )
            out.append(r if isinstance(r, np.random.Generator) else np.random.default_rng(r))
        return out
    raise PlumetraceError(f"puff rng {rng!r} must be a numpy Generator, a SeedSequence, or a list of one per episode")


def _draw_block(rngs: list[np.random.Generator]) -> np.ndarray:
    return np.stack([r.standard_normal((NOISE_BLOCK, 2)) for r in rngs])


def puff_init(config: PuffConfig, sources, wind, n_episodes: int, rng) -> PuffState:
    """Empty puff state for ``n_episodes`` episodes, wind stationary from the start.

    ``sources``: one list of Sources for every episode, or one list per episode (same length).
    ``wind``: mean heading in degrees from +x (as the steady model's wind_direction), a number or
    one per episode. ``rng``: a Generator or SeedSequence (episode i gets its i-th spawned child)
    or a list of one Generator per episode.
    """
    check(isinstance(config, PuffConfig), f"puff config {config!r} is not a PuffConfig")
    rows = _episode_sources(sources, n_episodes)
    E, S, P = int(n_episodes), len(rows[0]), config.slots
    headings = np.asarray(wind, dtype=np.float64) if np.asarray(wind).dtype.kind in "iuf" else None
    check(
        headings is not None and headings.shape in ((), (E,)) and np.isfinite(headings).all(),
        f"puff wind {wind!r} must be a finite heading in degrees, or {E} of them (one per episode)",
    )
    headings = np.broadcast_to(headings, (E,))
    axes = np.array([wind_axes(h) for h in headings], dtype=np.float64).reshape(E, 2)
    rngs = _episode_rngs(rng, E)

    def per_source(attr, dtype=np.float64):
        return np.array([[getattr(s, attr) for s in row] for row in rows], dtype=dtype)

    noise = _draw_block(rngs)
    state = PuffState(
        x=np.zeros((E, S, P)),
        y=np.zeros((E, S, P)),
        age=np.zeros((E, S, P)),
        travel=np.ones((E, S, P)),  # never-used slots: a safe sigma, and alive is False
        mass=np.zeros((E, S, P)),
        alive=np.zeros((E, S, P), dtype=bool),
        sigma_y=np.ones((E, S, P)),
        sigma_z=np.ones((E, S, P)),
        source_x=per_source("x"),
        source_y=per_source("y"),
        source_h=per_source("height"),
        source_q=per_source("emission_rate"),
        source_u=per_source("wind_speed"),
        stability=per_source("stability", "<U1"),
        heading_cos=axes[:, 0].copy(),
        heading_sin=axes[:, 1].copy(),
        # the stationary distribution: no spin-up of the wind itself
        direction=np.deg2rad(config.meander) * noise[:, 0, 0],
        log_speed=config.speed_meander * noise[:, 0, 1],
        released=np.zeros((E, S)),
        culled=np.zeros((E, S)),
        rngs=rngs,
        noise=noise,
        steps=np.zeros(E, dtype=np.int64),
        puffs_per_step=config.puffs_per_step,
        scheme=config.scheme,
    )
    if config.speed_meander == 0:
        state.aged = _age_tables(state, config)
    _update_factors(state)
    return state


_ROW_ARRAYS = (
    "x", "y", "age", "travel", "mass", "alive", "sigma_y", "sigma_z", "source_x", "source_y", "source_h",
    "source_q", "source_u", "stability", "heading_cos", "heading_sin", "direction", "log_speed", "released",
    "culled", "noise", "amplitude", "inv_y", "inv_z", "steps",
)  # fmt: skip
"""PuffState's arrays with a leading episode axis."""


def puff_select(state: PuffState, rows) -> PuffState:
    """A new state of the episodes ``rows`` (indices, in order), copied; their Generators are shared."""
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    values = {name: getattr(state, name)[rows] for name in _ROW_ARRAYS}
    aged = None if state.aged is None else tuple(t[rows] for t in state.aged)
    out = PuffState(
        **values,
        rngs=[state.rngs[i] for i in rows],
        aged=aged,
        puffs_per_step=state.puffs_per_step,
        scheme=state.scheme,
    )
    return out


def puff_put(state: PuffState, rows, other: PuffState) -> None:
    """Write ``other``'s episodes into ``state``'s rows (indices, one per episode of ``other``)."""
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    check(
        len(rows) == other.n_episodes and other.x.shape[1:] == state.x.shape[1:],
        f"puff_put: {other.n_episodes} episodes of shape {other.x.shape[1:]} for {len(rows)} rows of "
        f"shape {state.x.shape[1:]}",
    )
    check((state.aged is None) == (other.aged is None), "puff_put: both states need the same wind-speed model")
    for name in _ROW_ARRAYS:
        getattr(state, name)[rows] = getattr(other, name)
    for table, new in zip(state.aged or (), other.aged or ()):
        table[rows] = new
    for i, r in zip(rows.tolist(), other.rngs):
        state.rngs[i] = r


def puff_step(state: PuffState, config: PuffConfig, backend: str = "auto") -> PuffState:
    """Advance every episode by one time step: advect and age the puffs, cull, release, move the wind.

    The randomness is the state's own per-episode Generators (set at puff_init), so no Generator is
    passed here: one drawn over the batch would tie an episode's wind to its batch. ``backend``: as
    puff_concentration's; the compiled passes do the NumPy path's operations in its order, so the
    state is the same bit for bit (tests/physics/test_puffs.py).
    """
    if backend != "numpy":
        check(backend in ("auto", "numba"), f"puff backend {backend!r} must be 'auto', 'numba' or 'numpy'")
        fused = fused_step_kernel()
        if fused is not None:
            _fused_step(state, config, fused)
            return state
    if backend == "numba":
        raise PlumetraceError(
            "puff backend 'numba' needs numba, which is not installed: pip install 'plumetrace[bayes]'"
        )
    dt = config.time_step
    vx, vy = state.wind_velocity(config.speed_meander)
    speed = np.hypot(vx, vy)
    _advect_numpy(state, vx, vy, speed, dt, config)
    _release_and_wind(state, config, vx, vy, speed)
    return state


def _redraw_noise(state: PuffState) -> None:
    """Refill the noise block of each episode about to read past its end, from its own Generator."""
    steps = state.steps
    if len(steps) == 1:  # one episode (the Gymnasium env): no array pass
        if int(steps[0]) % NOISE_BLOCK == NOISE_BLOCK - 1:
            state.noise[0] = state.rngs[0].standard_normal((NOISE_BLOCK, 2))
        return
    for e in np.flatnonzero(steps % NOISE_BLOCK == NOISE_BLOCK - 1):
        state.noise[e] = state.rngs[e].standard_normal((NOISE_BLOCK, 2))


_CONSTANTS: dict[int, tuple] = {}
"""id(config) -> (config, its _step_constants): a dict lookup per step, not a dataclass hash."""


def _step_constants(config: PuffConfig) -> tuple:
    """The compiled step's per-config constants: dt, lifetime, squared cull distance, age slots,
    release ages and grams per unit rate, and the OU factors (a, its noise scale, b, its scale)."""
    entry = _CONSTANTS.get(id(config))
    if entry is None or entry[0] is not config:
        if len(_CONSTANTS) >= 64:
            _CONSTANTS.clear()
        entry = _CONSTANTS[id(config)] = (config, _make_constants(config))
    return entry[1]


def _make_constants(config: PuffConfig) -> tuple:
    dt, k = config.time_step, config.puffs_per_step
    cull2 = config.cull_distance**2 if math.isfinite(config.cull_distance) else math.inf
    a = math.exp(-dt / config.meander_time)
    b = math.exp(-dt / config.speed_time)
    release_ages = (np.arange(k) + 0.5) * (dt / k)
    release_ages.flags.writeable = False
    # the NumPy path's expressions: np.deg2rad(meander) * sqrt(1 - a^2), speed_meander * sqrt(1 - b^2)
    scales = (a, np.deg2rad(config.meander) * math.sqrt(1 - a * a), b, config.speed_meander * math.sqrt(1 - b * b))
    return (dt, config.lifetime, cull2, config.age_slots, release_ages, dt / k, *scales)


def _fused_step(state: PuffState, config: PuffConfig, fused) -> None:
    """puff_step's numba path in one compiled pass (physics/puff_kernels._step): the operations of
    wind_velocity, _advect_numpy and _release_and_wind, row by row, so the same floats."""
    dt, lifetime, cull2, age_slots, release_ages, release_mass, a, da, b, db = _step_constants(config)
    _redraw_noise(state)
    direction = state.direction
    factor = np.exp(state.log_speed - 0.5 * config.speed_meander**2)
    fused(
        state.x, state.y, state.age, state.travel, state.mass, state.alive, np.cos(direction), np.sin(direction),
        factor, state.heading_cos, state.heading_sin, state.source_u, dt, lifetime, state.source_x,
        state.source_y, cull2, state.culled, state.steps, age_slots, release_ages, state.source_q, release_mass,
        state.released, state.noise, direction, state.log_speed, a, da, b, db,
    )  # fmt: skip
    if state.aged is None:  # with age tables the factors are looked up where the sum is made
        _update_sigmas(state)
        if state.amplitude is None or state.amplitude.shape != state.x.shape:
            _update_factors(state)
        else:
            factors = (state.amplitude, state.inv_y, state.inv_z)
            factor_kernel()(state.sigma_y, state.sigma_z, state.mass, state.alive, _SQRT_2PI_CUBED, *factors)


def _advect_numpy(state: PuffState, vx, vy, speed, dt: float, config: PuffConfig) -> None:
    alive = state.alive
    # dead slots move and age too: they weigh nothing, and skipping them would cost a pass each
    state.x += vx[..., None] * dt
    state.y += vy[..., None] * dt
    state.age += dt
    state.travel += speed[..., None] * dt
    dying = state.age > config.lifetime
    if math.isfinite(config.cull_distance):
        ox = state.x - state.source_x[..., None]
        oy = state.y - state.source_y[..., None]
        ox *= ox
        oy *= oy
        ox += oy
        dying |= ox > config.cull_distance**2
    dying &= alive
    if dying.any():
        state.culled += np.where(dying, state.mass, 0.0).sum(axis=-1)
        alive &= ~dying


def _release_and_wind(state: PuffState, config: PuffConfig, vx, vy, speed) -> None:
    dt, k = config.time_step, config.puffs_per_step
    alive = state.alive
    # release k puffs into each episode's next block of the ring: those slots hold puffs older
    # than lifetime (episodes started at other times sit at other places in their ring)
    head = (state.steps % config.age_slots) * k
    if (head == head[0]).all():
        block = (slice(None), slice(None), slice(int(head[0]), int(head[0]) + k))
    else:
        E, S = state.source_x.shape
        block = (np.arange(E)[:, None, None], np.arange(S)[None, :, None], (head[:, None] + np.arange(k))[:, None, :])
    ages = (np.arange(k) + 0.5) * (dt / k)  # evenly spread release times within the step
    mass = state.source_q * (dt / k)
    state.x[block] = state.source_x[..., None] + vx[..., None] * ages
    state.y[block] = state.source_y[..., None] + vy[..., None] * ages
    state.age[block] = ages
    state.travel[block] = speed[..., None] * ages
    state.mass[block] = np.broadcast_to(mass[..., None], (*mass.shape, k))
    alive[block] = True
    state.released += mass * k
    if state.aged is None:  # with age tables the factors are looked up where the sum is made
        _update_sigmas(state)
        _update_factors(state)
    # the wind for the next step: exact OU updates, x' = a x + s sqrt(1 - a^2) n
    _redraw_noise(state)  # an episode's next block, from its own Generator
    i = state.steps % NOISE_BLOCK
    n = state.noise[np.arange(len(i)), (i + 1) % NOISE_BLOCK]
    a = math.exp(-dt / config.meander_time)
    state.direction = a * state.direction + np.deg2rad(config.meander) * math.sqrt(1 - a * a) * n[:, 0]
    b = math.exp(-dt / config.speed_time)
    state.log_speed = b * state.log_speed + config.speed_meander * math.sqrt(1 - b * b) * n[:, 1]
    state.steps += 1
