"""Source-term belief for the Bayesian planner: which (cell, stability class) could hold a source,
given every reading the swarm has taken. Batched over episodes; no RL, no torch.

Model. A source at cell c with class s and strength q = Q/u gives C(r) = q * g_s(r - c; H) with
H = c_z * dx (the paper's Gaussian plume with ground reflection, the map's sigma scheme, the
known wind heading). ``unit_plume_table`` precomputes log g once per grid on the lattice of
offsets, in log space (readings span 1e-300..1e3), so the log-plume of every hypothesis at a
receptor is one gather. A reading is y = C (1 + k e), e ~ N(0, 1), k in [0.05, 0.10]: for C > 0,
log y = log q + log g + N(0, ~k^2). Exact zeros (paper sensor) occur only where C underflows, so
a zero at r says log q + log g(r) < ``ZERO_LOG`` for every source.

Belief: one score per single-source hypothesis h = (class, cell), with q profiled out. Per
hypothesis the residuals d_t = log y_t - log g_h(r_t) of the positive readings are summarised
by their minimum ``lo`` and the cluster of residuals within ``DELTA`` of it (count n and the
first two moments): for the true source, readings it dominates all sit at d = log q (+ noise),
readings dominated by other sources sit above (they add concentration), none below. Readings
outside the cluster are "explained elsewhere" at a cost (log_else per reading: mild while
several sources remain, prohibitive when one remains). Upper bounds on q (zero readings, and
readings already explained by confirmed sources) keep their two tightest values. Everything is
an O(1) update per new reading and hypothesis. Several sources are handled by sequential
conditioning: once a source is confirmed (an agent stood on its cell while it was the belief's
best, see bayesian.py), its predicted field is subtracted from the reading history and the stats
are rebuilt for the sources that remain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plumetrace.physics import STABILITY_CLASSES, sigmas
from plumetrace.physics.plume import plume_frame

ZERO_LOG = -700.0
"""A zero reading (paper sensor) is consistent with a predicted log C below this (C underflows
to 0 in float64 near log C = -745; the margin covers the field's evaluation order)."""
MIN_POS_LOG = -700.0
"""Positive readings below e^-700 (denormal range, few significant bits) are not used."""
DELTA = 0.5
"""Width (nats) of the residual cluster attributed to one source (noise sd <= ~0.11 nats)."""
Q_SLACK = 1.0
"""Nats beyond the prior's upper end of log q at which a residual cluster is no longer one the
hypothesis explains (see ``explains``)."""
NEG = np.float32(-1e30)


@dataclass(frozen=True)
class BeliefConfig:
    """The likelihood's constants (see the module docstring)."""

    sigma: float = 0.1
    """Noise sd of a log-reading, nats (k's upper end)."""
    log_q_range: tuple[float, float] = (float(np.log(0.1)), float(np.log(100.0)))
    """Log-uniform prior range of q = Q/u (g/s over m/s). The default spans an order of magnitude
    beyond each end of the paper's parameter grid (Q 5-20 g/s, u 2-10 m/s: q 0.5-10); the planner
    is not told a map's Q or u. The range matters: a reading bounds q only relative to the
    prior's lower end, so a prior down to 1e-3 leaves every cell a weak source could hide in
    (N = 2, first 100 suite episodes: 102.9 mean steps with 1e-3..1e3, 58.8 with 0.1..100)."""
    log_else_many: float = -5.0
    """Log-density of a reading explained by another unconfirmed source (several remain)."""
    log_else_one: float = -25.0
    """The same when only one source remains (a single source must explain every reading)."""
    free_violations: bool = False
    """A hypothesis that explains no reading, and whose bounds (zeros; readings other sources
    explain) lie below the prior's lower end of q, pays ``log_violation`` per broken bound (two
    tracked), as one that explains readings does; otherwise it keeps log(1e-3) of the q range."""
    log_violation: float = -30.0
    """Log-probability of a zero/bounded reading where the hypothesis predicts more (paper: a
    noise draw below -1/k; the realistic sensor's miss probability replaces it)."""


def unit_plume_table(grid_shape, cell_size: float, scheme: str, wind_direction: float) -> np.ndarray:
    """log g[s, a, b, z, H] (float32) for offset (a - nx + 1, b - ny + 1) cells, receptor height
    z and stack height H (cells), class s; -inf where the receptor is not downwind."""
    nx, ny, nz = grid_shape
    a = (np.arange(2 * nx - 1) - (nx - 1)) * cell_size
    b = (np.arange(2 * ny - 1) - (ny - 1)) * cell_size
    ox, oy = np.meshgrid(a, b, indexing="ij")
    down, cross = plume_frame(ox, oy, 0.0, 0.0, wind_direction)
    inside = down > 1e-9
    safe = np.where(inside, down, 1.0)
    z = np.arange(nz) * cell_size
    out = np.full((len(STABILITY_CLASSES), 2 * nx - 1, 2 * ny - 1, nz, nz), -np.inf, dtype=np.float64)
    for s, cls in enumerate(STABILITY_CLASSES):
        sy, sz = sigmas(safe, cls, scheme)
        lateral = -np.log(2 * np.pi * sy * sz) - cross**2 / (2 * sy**2)  # (A, B)
        zz, hh = z[:, None], z[None, :]
        sz3 = sz[:, :, None, None]
        vert = np.logaddexp(-(zz - hh) ** 2 / (2 * sz3**2), -(zz + hh) ** 2 / (2 * sz3**2))  # (A, B, z, H)
        val = lateral[:, :, None, None] + vert
        out[s] = np.where(inside[:, :, None, None], val, -np.inf)
    return out.astype(np.float32)


class PlumeLattice:
    """Gathers of log g for every hypothesis (class, cell) at given receptor cells."""

    def __init__(self, grid_shape, cell_size: float, scheme: str, wind_direction: float):
        self.grid_shape = tuple(int(n) for n in grid_shape)
        nx, ny, nz = self.grid_shape
        self.n_cells = nx * ny * nz
        self.n_classes = len(STABILITY_CLASSES)
        self.n_hyp = self.n_classes * self.n_cells
        self.table = unit_plume_table(self.grid_shape, cell_size, scheme, wind_direction).reshape(-1)
        A, B, Z = 2 * nx - 1, 2 * ny - 1, nz
        s, ci, cj, ck = np.meshgrid(np.arange(self.n_classes), np.arange(nx), np.arange(ny), np.arange(nz),
                                    indexing="ij")
        # int32 indices: the table has 1.5M entries, and take() runs about 2x faster than with int64
        self.offsets = (s * A * B * Z * Z - ci * B * Z * Z - cj * Z * Z + ck).reshape(-1).astype(np.int32)
        self._b = np.array([B * Z * Z, Z * Z, Z], dtype=np.int64)
        self._b0 = (nx - 1) * B * Z * Z + (ny - 1) * Z * Z
        self.strides = np.array([ny * nz, nz, 1], dtype=np.int64)
        self.coords = np.stack(np.unravel_index(np.arange(self.n_cells), self.grid_shape), axis=-1)

    def base(self, cells: np.ndarray) -> np.ndarray:
        """Table offset of receptor cells (..., 3) -> (...,) int32."""
        return (cells @ self._b + self._b0).astype(np.int32)

    def log_g(self, cells: np.ndarray) -> np.ndarray:
        """(R, n_hyp) float32 log unit plume of every hypothesis at receptor cells (R, 3)."""
        return self.table.take(self.base(cells)[:, None] + self.offsets[None, :])

    def log_g_at(self, cells: np.ndarray, hyp: np.ndarray) -> np.ndarray:
        """log g of hypotheses hyp (...,) at receptors cells (..., 3), elementwise."""
        return self.table.take(self.base(cells) + self.offsets[hyp])

    def flat(self, cells: np.ndarray) -> np.ndarray:
        return cells @ self.strides


@dataclass
class Stats:
    """Per-hypothesis sufficient statistics, each (R, n_hyp) float32 (see the module docstring)."""

    lo: np.ndarray  # smallest residual of a positive reading (+inf: none)
    n: np.ndarray  # residuals within DELTA of lo
    a1: np.ndarray  # sum of (d - lo) over the cluster
    a2: np.ndarray  # sum of (d - lo)^2 over the cluster
    zb1: np.ndarray  # largest log g - log bound over bounded readings (-inf: none)
    zb2: np.ndarray  # second largest

    @classmethod
    def empty(cls, n_rows: int, n_hyp: int) -> "Stats":
        def full(v):
            return np.full((n_rows, n_hyp), v, dtype=np.float32)

        return cls(full(np.inf), full(0.0), full(0.0), full(0.0), full(NEG), full(NEG))

    def fields(self):
        return ("lo", "n", "a1", "a2", "zb1", "zb2")

    def reset_rows(self, rows: np.ndarray) -> None:
        self.lo[rows] = np.inf
        self.n[rows] = 0.0
        self.a1[rows] = 0.0
        self.a2[rows] = 0.0
        self.zb1[rows] = NEG
        self.zb2[rows] = NEG


def add_positive(st: Stats, rows: np.ndarray, d: np.ndarray) -> None:
    """Fold residuals d (len(rows), n_hyp) of one positive reading per row into the stats."""
    lo, n, a1, a2 = st.lo[rows], st.n[rows], st.a1[rows], st.a2[rows]
    new_lo = np.minimum(lo, d)
    with np.errstate(invalid="ignore"):
        shift = lo - new_lo  # >= 0; inf when lo was inf; nan when both inf
    keep = (shift <= DELTA).astype(np.float32)  # nan/inf -> 0: start a fresh cluster
    # masks as multiplies of finite values (exact; np.where on a random mask is much slower)
    shift = np.fmin(shift, np.float32(DELTA)) * keep
    n = n * keep
    a2 = (a2 + 2 * shift * a1 + n * shift * shift) * keep
    a1 = (a1 + n * shift) * keep
    with np.errstate(invalid="ignore"):
        off = d - new_lo
    inside = off <= DELTA  # inf/nan -> False
    off = np.fmin(off, np.float32(DELTA)) * inside
    st.lo[rows] = new_lo
    st.n[rows] = n + inside
    st.a1[rows] = a1 + off
    st.a2[rows] = a2 + off * off


def add_bound(st: Stats, rows: np.ndarray, v: np.ndarray) -> None:
    """Fold v = log g - log bound (len(rows), n_hyp) of one bounded reading per row."""
    zb1, zb2 = st.zb1[rows], st.zb2[rows]
    st.zb2[rows] = np.maximum(zb2, np.minimum(zb1, v))
    st.zb1[rows] = np.maximum(zb1, v)


def build_stats(lattice: PlumeLattice, st: Stats, row: int, pos_cells, pos_logy, bnd_cells, bnd_logb,
                chunk: int = 64) -> None:
    """Recompute one row's stats from scratch (after the confirmed sources changed)."""
    rows = np.array([row])
    st.reset_rows(rows)
    for lo in range(0, len(pos_logy), chunk):
        G = lattice.log_g(pos_cells[lo:lo + chunk])
        D = pos_logy[lo:lo + chunk, None].astype(np.float32) - G
        m = D.min(axis=0)
        new_lo = np.minimum(st.lo[row], m)
        # merge the old cluster (approximately, as add_positive does) with this chunk's
        with np.errstate(invalid="ignore"):
            old_shift = st.lo[row] - new_lo  # nan where both are inf
            keep = old_shift <= DELTA
        old_shift = np.where(keep, old_shift, 0.0).astype(np.float32)
        n0 = np.where(keep, st.n[row], 0.0)
        a2 = np.where(keep, st.a2[row] + 2 * old_shift * st.a1[row] + n0 * old_shift**2, 0.0)
        a1 = np.where(keep, st.a1[row] + n0 * old_shift, 0.0)
        with np.errstate(invalid="ignore"):
            off = D - new_lo
        inside = off <= DELTA
        off = np.where(inside, off, 0.0).astype(np.float32)
        st.lo[row] = new_lo
        st.n[row] = n0 + inside.sum(axis=0)
        st.a1[row] = a1 + off.sum(axis=0)
        st.a2[row] = a2 + (off * off).sum(axis=0)
    for lo in range(0, len(bnd_logb), chunk):
        V = lattice.log_g(bnd_cells[lo:lo + chunk]) - bnd_logb[lo:lo + chunk, None].astype(np.float32)
        if V.shape[0] >= 2:
            top = -np.partition(-V, 1, axis=0)[:2]
            add_bound(st, rows, top[0][None])
            add_bound(st, rows, top[1][None])
        else:
            add_bound(st, rows, V[:1])


def explains(n: np.ndarray, lq: np.ndarray, cfg: BeliefConfig) -> np.ndarray:
    """Whether a hypothesis explains its residual cluster: it has one, and the cluster's log q
    is not beyond the prior's upper end. (A hypothesis that predicts next to nothing wherever
    the swarm has been has its smallest residual at a reading some other source made, with an
    absurd log q of hundreds: those readings are explained elsewhere, not by it.)"""
    with np.errstate(invalid="ignore"):
        return (n > 0) & (lq <= cfg.log_q_range[1] + Q_SLACK)


def scores(st: Stats, rows: np.ndarray, n_pos: np.ndarray, log_else: np.ndarray, cfg: BeliefConfig,
           log_violation: float) -> tuple[np.ndarray, np.ndarray]:
    """Log posterior score (len(rows), n_hyp) float32 of each hypothesis being a (next) source,
    and its profiled log q. n_pos (len(rows),) counts the positive readings, log_else per row.

    Explained readings (n >= 1): Gaussian marginal likelihood of the cluster with log q
    integrated over its log-uniform prior; no explained reading: the share of the prior range
    of q that stays below every bound. Then a penalty per violated bound (two tracked) and per
    reading left to other sources. (Written with in-place float32 passes: it runs every step.)"""
    f32 = np.float32
    lo, n, a1, a2 = st.lo[rows], st.n[rows], st.a1[rows], st.a2[rows]
    zb1, zb2 = st.zb1[rows], st.zb2[rows]
    q_lo, q_hi = cfg.log_q_range
    safe_n = np.maximum(n, f32(1.0))
    mean = a1 / safe_n
    sse = a2 - a1 * mean
    np.maximum(sse, 0.0, out=sse)
    with np.errstate(invalid="ignore"):
        lq = lo + mean  # inf where nothing is explained
    has = explains(n, lq, cfg)
    # selections as arithmetic on finite values (x * 1 + y * 0 is exact): np.where on a
    # random mask is ~5x slower than a multiply
    hasf = has.astype(f32)
    nothing = f32(1.0) - hasf
    n = n * hasf
    log_norm = f32(np.log(cfg.sigma * np.sqrt(2 * np.pi)))
    fit = (f32(1.0) - safe_n) * log_norm
    fit -= sse * f32(1.0 / (2 * cfg.sigma**2))
    fit -= f32(0.5) * np.log(safe_n)
    oor = np.maximum(lq - f32(q_hi), f32(q_lo) - lq)
    np.maximum(oor, 0.0, out=oor)
    np.fmin(oor, f32(1e4), out=oor)  # finite (inf where nothing is explained)
    oor *= hasf
    fit -= f32(0.5 / cfg.sigma**2) * oor * oor
    # nothing explained: q free below every bound
    upper = np.minimum(lo - f32(DELTA), -zb1)  # every positive reading bounds it too
    np.minimum(upper, f32(q_hi), out=upper)
    upper -= f32(q_lo)
    np.maximum(upper, f32(1e-3), out=upper)
    free = np.log(upper)  # the common -log(width) is added to both branches below
    if cfg.free_violations:  # bounds below the prior: even the weakest q breaks them
        free += ((zb1 + f32(q_lo) > 0).astype(f32) + (zb2 + f32(q_lo) > 0)) * f32(log_violation)
    ll = fit * hasf
    ll += free * nothing
    with np.errstate(invalid="ignore"):
        viol = (lq + zb1 > 0).astype(np.float32)
        viol += lq + zb2 > 0
    viol *= hasf
    ll += viol * f32(log_violation)
    n_else = n_pos[:, None].astype(np.float32) - n
    ll += n_else * log_else[:, None].astype(np.float32)
    np.fmin(lq, f32(1e4), out=lq)
    lq *= hasf
    lq += f32(q_lo) * nothing
    return ll, lq


def cell_log_marginal(score: np.ndarray, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised log P(source at cell) (R, n_cells) and the best class per cell."""
    R = score.shape[0]
    s3 = score.reshape(R, n_classes, -1)
    best = s3.argmax(axis=1)
    top = s3.max(axis=1)
    cell = top + np.log(np.exp(s3 - top[:, None]).sum(axis=1))
    m = cell.max(axis=1, keepdims=True)
    logz = m + np.log(np.exp(cell - m).sum(axis=1, keepdims=True))
    return cell - logz, best
