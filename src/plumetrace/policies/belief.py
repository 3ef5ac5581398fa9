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

import numba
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
        self._peak: np.ndarray | None = None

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

    def peak(self) -> np.ndarray:
        """(n_hyp,) float32: each hypothesis's largest log g over the grid's cells (-inf where its
        plume never enters the grid). Computed on first use (0.15 s on a 16-cube grid here)."""
        if self._peak is None:
            self._peak = np.full(self.n_hyp, -np.inf, np.float32)
            _peak(self.table, self.base(self.coords), self.offsets, self._peak)
        return self._peak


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


# The per-hypothesis loops below are compiled (numba): each runs over all 24,576 hypotheses of
# every episode every step, and as NumPy passes over float32 arrays they were ~45 % of the
# planner's time (benchmarks/README.md, "issue 11"). Arithmetic inside is float64.

@numba.njit(cache=True, nogil=True)
def _peak(table, bases, offsets, out):
    for c in range(bases.shape[0]):
        b = bases[c]
        for h in range(offsets.shape[0]):
            v = table[b + offsets[h]]
            if v > out[h]:
                out[h] = v


@numba.njit(cache=True, nogil=True)
def _fold_positive(lo, n, a1, a2, rows, base, logy, table, offsets, act, n_act, peak, reach):
    pruned = act.shape[0] > 0  # else every hypothesis, in order
    gated = peak.shape[0] > 0
    for i in range(rows.shape[0]):  # in order: several readings of one row fold one after another
        r, b, y = rows[i], base[i], np.float64(logy[i])
        for j in range(n_act[r] if pruned else offsets.shape[0]):
            h = act[r, j] if pruned else j
            g = table[b + offsets[h]]
            if gated and g < peak[h] + reach[i]:  # outside its own footprint: it cannot explain y
                g = -np.inf
            d = y - g  # +inf where the hypothesis does not reach the cell (or is gated out)
            old = np.float64(lo[r, h])
            new_lo = min(old, d)
            shift = old - new_lo  # nan when both are inf: a fresh cluster
            if shift <= DELTA:
                cnt = np.float64(n[r, h])
                s1 = np.float64(a1[r, h])
                s2 = a2[r, h] + 2.0 * shift * s1 + cnt * shift * shift
                s1 += cnt * shift
            else:
                cnt, s1, s2 = 0.0, 0.0, 0.0
            off = d - new_lo
            if off <= DELTA:
                cnt += 1.0
                s1 += off
                s2 += off * off
            lo[r, h], n[r, h], a1[r, h], a2[r, h] = new_lo, cnt, s1, s2


@numba.njit(cache=True, nogil=True)
def _fold_bound(zb1, zb2, rows, base, logb, table, offsets, act, n_act, kill, kill_above):
    pruned = act.shape[0] > 0
    for i in range(rows.shape[0]):
        r, b, v0 = rows[i], base[i], np.float64(logb[i])
        w = 0
        for j in range(n_act[r] if pruned else offsets.shape[0]):
            h = act[r, j] if pruned else j
            v = table[b + offsets[h]] - v0
            if pruned:
                if kill[i] and v > kill_above:  # no q of the prior fits under this zero: drop h
                    continue
                act[r, w] = h
                w += 1
            top = zb1[r, h]
            zb2[r, h] = max(zb2[r, h], min(top, v))
            zb1[r, h] = max(top, v)
        if pruned:
            n_act[r] = w


@dataclass
class Support:
    """The hypotheses still possible per row (``BayesConfig.prune``): ``idx[r, :n[r]]`` (int32,
    ascending). A hard zero reading (paper sensor) at which even the prior's weakest q would
    read above underflow (log g + log q_min > ``ZERO_LOG``) removes a hypothesis for good; the
    folds and the scores then skip it (its score is ``NEG``)."""

    idx: np.ndarray  # (R, n_hyp) int32
    n: np.ndarray  # (R,) int64

    @classmethod
    def full(cls, n_rows: int, n_hyp: int) -> "Support":
        return cls(np.tile(np.arange(n_hyp, dtype=np.int32), (n_rows, 1)), np.full(n_rows, n_hyp, np.int64))

    def reset_rows(self, rows: np.ndarray) -> None:
        self.idx[rows] = np.arange(self.idx.shape[1], dtype=np.int32)
        self.n[rows] = self.idx.shape[1]

    def select(self, keep: np.ndarray) -> "Support":
        return Support(self.idx[keep], self.n[keep])


_ALL = (np.zeros((0, 0), np.int32), np.zeros(0, np.int64))
_NO_GATE = (np.zeros(0, np.float32), np.zeros(0, np.float32))


def _support(support: "Support | None"):
    return _ALL if support is None else (support.idx, support.n)


def fold_positive(lattice: "PlumeLattice", st: Stats, rows: np.ndarray, cells: np.ndarray, logy: np.ndarray,
                  support: "Support | None" = None, reach: np.ndarray | None = None) -> None:
    """Fold one positive reading per entry (log reading logy at cell cells[i], episode rows[i];
    repeated rows fold in order) into the residual clusters of every hypothesis (of the
    support, if given). With ``reach`` (per entry), a hypothesis whose log g at the cell lies
    more than reach[i] below its own peak (``PlumeLattice.peak``; reach <= 0) cannot explain
    that reading: it counts as not reaching the cell."""
    gate = _NO_GATE if reach is None else (lattice.peak(), np.asarray(reach, np.float32))
    _fold_positive(st.lo, st.n, st.a1, st.a2, np.asarray(rows, np.int64), lattice.base(cells),
                   np.asarray(logy, np.float32), lattice.table, lattice.offsets, *_support(support), *gate)


def fold_bound(lattice: "PlumeLattice", st: Stats, rows: np.ndarray, cells: np.ndarray, logb: np.ndarray,
               support: "Support | None" = None, hard: np.ndarray | None = None,
               q_min: float = 0.0) -> None:
    """Fold one upper bound per entry (log bound logb at cell cells[i], episode rows[i]): the
    two tightest bounds on log q per hypothesis. With a support, the entries ``hard`` (exact
    zeros) also remove the hypotheses no q >= exp(q_min) fits under."""
    kill = np.zeros(len(rows), bool) if hard is None else np.asarray(hard, bool)
    _fold_bound(st.zb1, st.zb2, np.asarray(rows, np.int64), lattice.base(cells), np.asarray(logb, np.float32),
                lattice.table, lattice.offsets, *_support(support), kill, -float(q_min))


def build_stats(lattice: PlumeLattice, st: Stats, row: int, pos_cells, pos_logy, bnd_cells, bnd_logb,
                support: "Support | None" = None, hard: np.ndarray | None = None, q_min: float = 0.0,
                reach: np.ndarray | None = None) -> None:
    """Recompute one row's stats from scratch (after the confirmed sources changed): the same
    folds, in the history's order (over the support, if given, which the bounds ``hard`` shrink;
    the positive readings gated by ``reach``, as in ``fold_positive``)."""
    st.reset_rows(np.array([row]))
    fold_positive(lattice, st, np.full(len(pos_logy), row), pos_cells, pos_logy, support, reach)
    fold_bound(lattice, st, np.full(len(bnd_logb), row), bnd_cells, bnd_logb, support, hard, q_min)


def explains(n: np.ndarray, lq: np.ndarray, cfg: BeliefConfig) -> np.ndarray:
    """Whether a hypothesis explains its residual cluster: it has one, and the cluster's log q
    is not beyond the prior's upper end. (A hypothesis that predicts next to nothing wherever
    the swarm has been has its smallest residual at a reading some other source made, with an
    absurd log q of hundreds: those readings are explained elsewhere, not by it.)"""
    with np.errstate(invalid="ignore"):
        return (n > 0) & (lq <= cfg.log_q_range[1] + Q_SLACK)


def scores(st: Stats, rows: np.ndarray, n_pos: np.ndarray, log_else: np.ndarray, cfg: BeliefConfig,
           log_violation: float, support: "Support | None" = None,
           miss: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Log posterior score (len(rows), n_hyp) float32 of each hypothesis being a (next) source,
    and its profiled log q. n_pos (len(rows),) counts the positive readings, log_else per row.

    Explained readings (``explains``): Gaussian marginal likelihood of the cluster with log q
    integrated over its log-uniform prior; no explained reading: the share of the prior range
    of q that stays below every bound; with a sensor that misses readings (``miss`` > 0, the
    probability that a reading reports 0), the q above a bound counts too, at ``miss`` per bound
    it breaks (two tracked): a zero where the hypothesis would read clearly costs it the chance
    of a miss, not nearly all its mass (1e-3 of the range otherwise). Then a penalty per violated
    bound (two tracked) and per reading left to other sources. Outside the support (if given):
    ``NEG`` (log q: the prior's lower end)."""
    rows = np.asarray(rows, np.int64)
    q_lo, q_hi = cfg.log_q_range
    ll = np.empty((len(rows), st.lo.shape[1]), np.float32)  # with a support the kernel writes NEG outside it
    lq = np.empty_like(ll)
    _scores(st.lo, st.n, st.a1, st.a2, st.zb1, st.zb2, rows, np.asarray(n_pos, np.float64),
            np.asarray(log_else, np.float64), q_lo, q_hi, q_hi + Q_SLACK, cfg.sigma, log_violation,
            cfg.free_violations, float(miss), ll, lq, *_support(support))
    return ll, lq


@numba.njit(cache=True, nogil=True)
def _scores(lo, n, a1, a2, zb1, zb2, rows, n_pos, log_else, q_lo, q_hi, q_max, sigma, log_violation,
            free_violations, miss, ll, lq_out, act, n_act):
    log_norm = np.log(sigma * np.sqrt(2 * np.pi))
    inv_2s2 = 1.0 / (2 * sigma * sigma)
    pruned = act.shape[0] > 0
    n_hyp = lo.shape[1]
    for i in range(rows.shape[0]):
        r, npos, le = rows[i], n_pos[i], log_else[i]
        gap = 0  # pruned: the support is ascending; the hypotheses between its entries are out
        for j in range(n_act[r] + 1 if pruned else n_hyp):
            if pruned:
                h = act[r, j] if j < n_act[r] else n_hyp
                for g in range(gap, h):
                    ll[i, g] = NEG
                    lq_out[i, g] = q_lo
                gap = h + 1
                if h == n_hyp:
                    break
            else:
                h = j
            cnt, low = np.float64(n[r, h]), np.float64(lo[r, h])
            safe = max(cnt, 1.0)
            mean = a1[r, h] / safe
            q = low + mean  # inf where nothing is explained
            if cnt > 0 and q <= q_max:  # explains its cluster (``explains``)
                sse = max(a2[r, h] - a1[r, h] * mean, 0.0)
                out = max(q - q_hi, q_lo - q, 0.0)
                fit = (1.0 - safe) * log_norm - sse * inv_2s2 - 0.5 * np.log(safe) - inv_2s2 * out * out
                broken = (q + zb1[r, h] > 0) + (q + zb2[r, h] > 0)
                ll[i, h] = fit + broken * log_violation + (npos - cnt) * le
                lq_out[i, h] = q
            else:  # q free below every bound (every positive reading bounds it too)
                if miss > 0:  # above the tightest bound, each broken one reads as a miss
                    cap = min(low - DELTA, q_hi)
                    u1, u2 = -zb1[r, h], -zb2[r, h]  # u1 <= u2
                    w0 = max(min(u1, cap) - q_lo, 0.0)
                    w1 = max(min(u2, cap) - max(u1, q_lo), 0.0)
                    w2 = max(cap - max(u2, q_lo), 0.0)
                    upper = max(w0 + miss * w1 + miss * miss * w2, 1e-3)
                else:
                    upper = max(min(low - DELTA, -zb1[r, h], q_hi) - q_lo, 1e-3)
                free = np.log(upper)  # the common -log(width) is left out of both branches
                if free_violations:  # bounds below the prior: even the weakest q breaks them
                    free += ((zb1[r, h] + q_lo > 0) + (zb2[r, h] + q_lo > 0)) * log_violation
                ll[i, h] = free + npos * le
                lq_out[i, h] = q_lo


def cell_log_marginal(score: np.ndarray, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised log P(source at cell) (R, n_cells) float32 and the best class per cell."""
    R = score.shape[0]
    s3 = np.ascontiguousarray(score).reshape(R, n_classes, -1)
    cell = np.empty((R, s3.shape[2]), np.float32)
    best = np.empty((R, s3.shape[2]), np.int64)
    _cell_log_marginal(s3, cell, best)
    return cell, best


@numba.njit(cache=True, nogil=True)
def _cell_log_marginal(s3, cell, best):
    n_rows, n_classes, n_cells = s3.shape
    neg = NEG
    for r in range(n_rows):
        for c in range(n_cells):
            k, top = 0, s3[r, 0, c]
            for s in range(1, n_classes):
                if s3[r, s, c] > top:  # the first of equal scores, as argmax
                    k, top = s, s3[r, s, c]
            best[r, c] = k
            if top == neg:  # every class out (visited, pruned): NEG + log(n_classes) is NEG in float32
                cell[r, c] = neg
                continue
            total = 0.0
            for s in range(n_classes):
                if s3[r, s, c] != neg:  # exp(NEG - top) is exactly 0
                    total += np.exp(np.float64(s3[r, s, c]) - top)
            cell[r, c] = top + np.log(total)
        m = cell[r].max()
        total = 0.0
        for c in range(n_cells):
            if cell[r, c] != neg:
                total += np.exp(np.float64(cell[r, c]) - m)
        cell[r] -= m + np.log(total)
