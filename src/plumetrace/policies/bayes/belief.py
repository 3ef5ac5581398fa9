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
best, see ``confirm``), its predicted field is subtracted from the reading history and the stats
are rebuilt for the sources that remain.
"""

from __future__ import annotations

import numpy as np

from plumetrace.physics import STABILITY_CLASSES, sigmas
from plumetrace.physics.plume import plume_frame
from plumetrace.policies.bayes.config import Q_SLACK, BeliefConfig
from plumetrace.policies.bayes.kernels import (
    cell_log_marginal_kernel,
    fold_bound_kernel,
    fold_positive_kernel,
    peak_kernel,
    scores_kernel,
)
from plumetrace.policies.bayes.state import Stats

__all__ = [
    "PlumeLattice",
    "build_stats",
    "cell_log_marginal",
    "explains",
    "fold_bound",
    "fold_positive",
    "scores",
    "unit_plume_table",
]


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
        vert = np.logaddexp(-((zz - hh) ** 2) / (2 * sz3**2), -((zz + hh) ** 2) / (2 * sz3**2))  # (A, B, z, H)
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
        s, ci, cj, ck = np.meshgrid(
            np.arange(self.n_classes), np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"
        )
        # int32 indices: take() on the large table runs faster than with int64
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
        """Flat cell index (...,) of cells (..., 3)."""
        return cells @ self.strides

    def peak(self) -> np.ndarray:
        """(n_hyp,) float32: each hypothesis's largest log g over the grid's cells (-inf where its
        plume never enters the grid). Computed on first use."""
        if self._peak is None:
            self._peak = np.full(self.n_hyp, -np.inf, np.float32)
            peak_kernel(self.table, self.base(self.coords), self.offsets, self._peak)
        return self._peak


_NO_GATE = (np.zeros(0, np.float32), np.zeros(0, np.float32))


def fold_positive(
    lattice: PlumeLattice,
    st: Stats,
    rows: np.ndarray,
    cells: np.ndarray,
    logy: np.ndarray,
    reach: np.ndarray | None = None,
) -> None:
    """Fold one positive reading per entry (log reading logy at cell cells[i], episode rows[i];
    repeated rows fold in order) into the residual clusters of every hypothesis. With ``reach``
    (per entry), a hypothesis whose log g at the cell lies more than reach[i] below its own peak
    (``PlumeLattice.peak``; reach <= 0) cannot explain that reading: it counts as not reaching
    the cell."""
    gate = _NO_GATE if reach is None else (lattice.peak(), np.asarray(reach, np.float32))
    fold_positive_kernel(
        st.lo,
        st.n,
        st.a1,
        st.a2,
        np.asarray(rows, np.int64),
        lattice.base(cells),
        np.asarray(logy, np.float32),
        lattice.table,
        lattice.offsets,
        *gate,
    )


def fold_bound(lattice: PlumeLattice, st: Stats, rows: np.ndarray, cells: np.ndarray, logb: np.ndarray) -> None:
    """Fold one upper bound per entry (log bound logb at cell cells[i], episode rows[i]): the
    two tightest bounds on log q per hypothesis."""
    fold_bound_kernel(
        st.zb1,
        st.zb2,
        np.asarray(rows, np.int64),
        lattice.base(cells),
        np.asarray(logb, np.float32),
        lattice.table,
        lattice.offsets,
    )


def build_stats(
    lattice: PlumeLattice,
    st: Stats,
    row: int,
    pos_cells,
    pos_logy,
    bnd_cells,
    bnd_logb,
    reach: np.ndarray | None = None,
) -> None:
    """Recompute one row's stats from scratch (after the confirmed sources changed): the same
    folds, in the history's order (the positive readings gated by ``reach``, as in
    ``fold_positive``)."""
    st.reset_rows(np.array([row]))
    fold_positive(lattice, st, np.full(len(pos_logy), row), pos_cells, pos_logy, reach)
    fold_bound(lattice, st, np.full(len(bnd_logb), row), bnd_cells, bnd_logb)


def explains(n: np.ndarray, lq: np.ndarray, cfg: BeliefConfig) -> np.ndarray:
    """Whether a hypothesis explains its residual cluster: it has one, and the cluster's log q
    is not beyond the prior's upper end. (A hypothesis that predicts next to nothing wherever
    the swarm has been has its smallest residual at a reading some other source made, with an
    absurd log q of hundreds: those readings are explained elsewhere, not by it.)"""
    with np.errstate(invalid="ignore"):
        return (n > 0) & (lq <= cfg.log_q_range[1] + Q_SLACK)


def scores(
    st: Stats,
    rows: np.ndarray,
    n_pos: np.ndarray,
    log_else: np.ndarray,
    cfg: BeliefConfig,
    log_violation: float,
    miss: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Log posterior score (len(rows), n_hyp) float32 of each hypothesis being a (next) source,
    and its profiled log q. n_pos (len(rows),) counts the positive readings, log_else per row.

    Explained readings (``explains``): Gaussian marginal likelihood of the cluster with log q
    integrated over its log-uniform prior; no explained reading: the share of the prior range
    of q that stays below every bound; with a sensor that misses readings (``miss`` > 0, the
    probability that a reading reports 0), the q above a bound counts too, at ``miss`` per bound
    it breaks (two tracked): a zero where the hypothesis would read clearly costs it the chance
    of a miss, not nearly all its mass (1e-3 of the range otherwise). Then a penalty per violated
    bound (two tracked) and per reading left to other sources."""
    rows = np.asarray(rows, np.int64)
    q_lo, q_hi = cfg.log_q_range
    ll = np.empty((len(rows), st.lo.shape[1]), np.float32)
    lq = np.empty_like(ll)
    scores_kernel(
        st.lo,
        st.n,
        st.a1,
        st.a2,
        st.zb1,
        st.zb2,
        rows,
        np.asarray(n_pos, np.float64),
        np.asarray(log_else, np.float64),
        q_lo,
        q_hi,
        q_hi + Q_SLACK,
        cfg.sigma,
        log_violation,
        float(miss),
        ll,
        lq,
    )
    return ll, lq


def cell_log_marginal(score: np.ndarray, n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised log P(source at cell) (R, n_cells) float32 and the best class per cell."""
    R = score.shape[0]
    s3 = np.ascontiguousarray(score).reshape(R, n_classes, -1)
    cell = np.empty((R, s3.shape[2]), np.float32)
    best = np.empty((R, s3.shape[2]), np.int64)
    cell_log_marginal_kernel(s3, cell, best)
    return cell, best
