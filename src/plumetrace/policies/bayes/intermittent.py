"""The intermittent likelihood (``BayesConfig.likelihood = "intermittent"``): the planner's
reading model for a moving plume of puffs (physics/puffs.py, envs/moving.py), where a drone
inside the mean plume often reads 0 and a positive reading scatters widely around the mean.

Mean field. A hypothesis h = (class, cell) with strength q = Q/u has the time-averaged field of
the meandering plume (Gifford 1959): the steady plume with its crosswind variance
sigma_y(d)^2 + sigma_m(d)^2, sigma_y the puffs' own spread at downwind distance d. The heading
deviation theta is an OU process (std ``meander``, correlation time ``meander_time``); a puff
that travelled for T = d / u carries the mean of sin(theta) over its flight, so
sigma_m^2 = d^2 E[sin^2 theta] f(T / tau), E[sin^2 theta] = (1 - exp(-2 sigma_theta^2)) / 2 for a
Gaussian theta, and f(x) = 2 (x - 1 + e^-x) / x^2 (Taylor 1921: the variance of an OU integral
over the frozen-heading value, 1 at x = 0). Approximations: the small-angle form of Taylor's
factor times the exact frozen-angle variance; the wind speed u is not told, so T uses the
assumed ``wind_speed``; the downwind shortening by cos(theta) is left out.

Hurdle model. A reading is positive with probability p_hit(r | h) and then log y ~ N(log(m /
p_hit) - spread^2 / 2, spread^2), m = q g_mean(r) the mean field: E[y] = m, as the time average
requires (the -spread^2 / 2 makes the lognormal's mean m / p_hit). A zero
has probability 1 - p_hit. p_hit is Gifford's fluctuating plume: the instantaneous plume is the
puffs' Gaussian of width sigma_y around a centre line displaced by D ~ N(0, sigma_m^2), and reads
above the threshold within w = sigma_y sqrt(2 log(C_cl / thr)) of it (C_cl its centre-line
value, the steady plume's at cross = 0), so p_hit = ``hit_max`` P(|D - c| < w), c the crosswind
offset; ``hit_max`` < 1 stands for the gaps between puffs and means a zero never rules a
hypothesis out. The threshold is a share (``relative_threshold``) of the map's steady peak;
taken as the share of the hypothesis's own steady peak q G(class, H) (G the unit plume's largest
value over the lattice's offsets), C_cl / thr does not depend on q: p_hit is a table over
(class, offset, z, H) like log g, and zeros do not bound q at all (a stronger source has a
proportionally higher threshold).

Threshold levels. With several sources the map's peak is the strongest one's, so a weaker
source's threshold is a larger share of its own peak and its footprint smaller: scored at its
own peak's share alone, the zeros a swarm reads all over that larger footprint rule a weak
source out (traced: the wide class-A source of test map 22, whose own peak lies far below its
map's, at -237 nats after 300 steps). So each hypothesis is scored at two levels, the share of its own peak (weight
1 / M, M the sources: it is the strongest) and ``peak_ratio`` times it (the rest), the level
fixed over the episode: the q-free terms are summed per level and the score takes
log(w1 e^z1 + w2 e^z2). The positives' fit in log q uses the own level's ``log_cond``.

Per hypothesis the belief keeps, in the ``Stats`` fields (same arrays as the steady belief, other
meanings, so ``goals`` reads them unchanged): ``n`` the positive readings assigned to it, ``lo``
the first residual d = log y - log_cond (``HitModel.log_cond``) and ``a1``, ``a2`` the first two moments of
d - lo (so ``lo + a1 / n`` is the mean log q, as ``goals.detect`` reads it), ``zb2`` the sum of
the q-free terms, log(1 - p_hit) of each zero plus log p_hit of each assigned positive (``NEG``,
the reset value, reads as 0) and ``zb1`` the same sum at the higher threshold level
(``goals.detect`` reads no bound from it). A positive reading is assigned to h when
log p_hit plus a perfect fit's log density beats ``log_else`` (another remaining source made it),
else it costs h ``log_else``, as in the steady belief; the Gaussian in log q is integrated in
closed form over the prior's range. A positive reading that a confirmed source could have made
(some class at its cell passes the same gate, or has p_hit of at least ``explain_hit``) is that
source's: unused for the rest; zeros factor over sources and are
folded as they come. Confirmations are never dropped by a reading (a zero is always possible).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plumetrace.errors import check
from plumetrace.extras import require
from plumetrace.physics import STABILITY_CLASSES, sigmas
from plumetrace.physics.plume import plume_frame
from plumetrace.policies.bayes import belief as B
from plumetrace.policies.bayes.config import NEG, BayesConfig
from plumetrace.policies.bayes.intermittent_kernels import fold_kernel, score_kernel

numba = require("numba", extra="bayes", needed_by="the Bayesian planner (--policy bayes)")

_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


@dataclass(frozen=True, eq=False)
class HitModel:
    """The intermittent likelihood's tables (flat, float32, indexed as ``PlumeLattice.table``) and constants."""

    log_hit: np.ndarray
    """log p_hit of a reading (-inf where the hypothesis does not reach the receptor)."""
    log_miss: np.ndarray
    """log(1 - p_hit): a zero reading's log-probability."""
    log_cond: np.ndarray
    """log(g_mean / p_hit) - spread^2 / 2: a positive reading's mean log given a hit, less log q."""
    spread: float
    """Std (nats) of a positive reading's log around it."""
    log_explain: float
    """log of ``explain_hit``."""
    log_hit_high: np.ndarray
    """log p_hit and log(1 - p_hit) at the higher threshold level (``peak_ratio`` times the
    share; equal to ``log_hit``, ``log_miss`` with one level)."""
    log_miss_high: np.ndarray
    log_weights: tuple[float, float]
    """log weights of the two levels (own threshold, higher one); (0, -inf) with one level."""
    meander: float
    """The heading's wander (degrees), correlation time (s) and threshold share the tables assume."""
    meander_time: float
    relative_threshold: float

    @property
    def two_levels(self) -> bool:
        """Whether hypotheses are scored at two threshold levels (``peak_ratio`` > 1, several sources)."""
        return self.log_weights[1] > -math.inf

    @property
    def log_fit(self) -> float:
        """A perfect fit's log density: -log(spread sqrt(2 pi))."""
        return -(math.log(self.spread) + _LOG_SQRT_2PI)


def meander_variance_factor(down: np.ndarray, meander: float, meander_time: float, wind_speed: float) -> np.ndarray:
    """sigma_m^2 / d^2 at downwind distances ``down`` (m): E[sin^2 theta] times Taylor's factor."""
    s = math.radians(meander)
    frozen = 0.5 * (1.0 - math.exp(-2.0 * s * s))
    if not (math.isfinite(meander_time) and math.isfinite(wind_speed)):
        return np.full(np.shape(down), frozen)
    x = np.abs(down) / (wind_speed * meander_time)
    safe = np.maximum(x, 1e-6)
    taylor = np.where(x < 1e-4, 1.0 - x / 3.0, 2.0 * (safe + np.expm1(-safe)) / (safe * safe))
    return frozen * taylor


@numba.njit(cache=True, nogil=True)
def _window_kernel(cross, w, sm, out):
    """out[i] = P(|D - c| < w) for D ~ N(0, sm^2), c = |cross| (sm = 0: the indicator)."""
    r2 = math.sqrt(2.0)
    for i in range(out.shape[0]):
        c, wi, s = abs(cross[i]), w[i], sm[i]
        if wi <= 0.0:
            out[i] = 0.0
        elif s <= 0.0:
            out[i] = 1.0 if c < wi else 0.0
        elif wi < c:  # both tails: no cancellation
            out[i] = 0.5 * (math.erfc((c - wi) / (s * r2)) - math.erfc((c + wi) / (s * r2)))
        else:
            out[i] = 1.0 - 0.5 * math.erfc((wi - c) / (s * r2)) - 0.5 * math.erfc((wi + c) / (s * r2))


def hit_tables(grid_shape, cell_size: float, scheme: str, wind_direction: float, *, meander: float,
               meander_time: float, wind_speed: float, relative_threshold: float, hit_max: float):  # fmt: skip
    """(log g_mean, log p_hit, log(1 - p_hit)) float64 arrays [class, a, b, z, H] in the layout of
    ``belief.unit_plume_table`` (-inf, -inf, 0 where the receptor is not downwind)."""
    nx, ny, nz = grid_shape
    a = (np.arange(2 * nx - 1) - (nx - 1)) * cell_size
    b = (np.arange(2 * ny - 1) - (ny - 1)) * cell_size
    ox, oy = np.meshgrid(a, b, indexing="ij")
    down, cross = plume_frame(ox, oy, 0.0, 0.0, wind_direction)
    inside = down > 1e-9
    safe = np.where(inside, down, 1.0)
    sm2 = safe**2 * meander_variance_factor(safe, meander, meander_time, wind_speed)
    z = np.arange(nz) * cell_size
    zz, hh = z[:, None], z[None, :]
    shape = (len(STABILITY_CLASSES), 2 * nx - 1, 2 * ny - 1, nz, nz)
    log_mean = np.full(shape, -np.inf)
    log_hit = np.full(shape, -np.inf)
    log_miss = np.zeros(shape)
    A, Bn = down.shape
    for s, cls in enumerate(STABILITY_CLASSES):
        sy, sz = sigmas(safe, cls, scheme)
        sz3 = sz[:, :, None, None]
        vert = np.logaddexp(-((zz - hh) ** 2) / (2 * sz3**2), -((zz + hh) ** 2) / (2 * sz3**2))  # (A, B, z, H)
        centre = (-np.log(2 * np.pi * sy * sz))[:, :, None, None] + vert  # the instantaneous centre line
        steady = centre - (cross**2 / (2 * sy**2))[:, :, None, None]
        peak = np.where(inside[:, :, None, None], steady, -np.inf).max(axis=(0, 1, 2))  # (H,): G(class, H)
        se2 = sy**2 + sm2
        mean = (-np.log(2 * np.pi * np.sqrt(se2) * sz) - cross**2 / (2 * se2))[:, :, None, None] + vert
        ratio = centre - peak[None, None, None, :] - math.log(relative_threshold)
        w = sy[:, :, None, None] * np.sqrt(2.0 * np.maximum(ratio, 0.0))
        shape4 = (A, Bn, nz, nz)
        p = np.empty(A * Bn * nz * nz)
        _window_kernel(
            np.broadcast_to(cross[:, :, None, None], shape4).ravel().copy(),
            np.ascontiguousarray(w).ravel(),
            np.broadcast_to(np.sqrt(sm2)[:, :, None, None], shape4).ravel().copy(),
            p,
        )
        p = hit_max * p.reshape(shape4)
        ok = inside[:, :, None, None]
        log_mean[s] = np.where(ok, mean, -np.inf)
        with np.errstate(divide="ignore"):
            log_hit[s] = np.where(ok, np.log(p), -np.inf)
        log_miss[s] = np.where(ok, np.log1p(-p), 0.0)
    return log_mean, log_hit, log_miss


def _task_value(own, puffs, name: str, fallback: float) -> float:
    if own is not None:
        return float(own)
    return float(getattr(puffs, name)) if puffs is not None else fallback


def hit_model(task, config: BayesConfig, lattice: B.PlumeLattice) -> HitModel:
    """The tables for ``task`` (its ``puffs``, a PuffConfig or None, gives the meander and the
    threshold unless ``config.intermittent`` sets them); makes ``lattice``'s table the mean field."""
    ic = config.intermittent
    puffs = getattr(task, "puffs", None)
    meander = _task_value(ic.meander, puffs, "meander", 0.0)
    meander_time = _task_value(ic.meander_time, puffs, "meander_time", math.inf)
    share = _task_value(ic.relative_threshold, puffs, "relative_threshold", 0.0)
    check(
        0 < share < 1,
        f"the intermittent likelihood needs a relative detection threshold in (0, 1), got {share!r}: "
        "the task's puffs have none; set intermittent.relative_threshold",
    )
    check(meander_time > 0, f"intermittent meander_time {meander_time!r} s must be > 0")
    check(
        share * ic.peak_ratio < 1,
        f"intermittent peak_ratio {ic.peak_ratio!r} times the threshold share {share!r} must be < 1",
    )

    def tables(relative_threshold):
        return hit_tables(
            lattice.grid_shape,
            task.cell_size,
            task.scheme,
            task.wind_direction,
            meander=meander,
            meander_time=meander_time,
            wind_speed=ic.wind_speed,
            relative_threshold=relative_threshold,
            hit_max=ic.hit_max,
        )

    log_mean, log_hit, log_miss = tables(share)
    n_src = int(getattr(task, "n_sources", 1))
    if ic.peak_ratio > 1 and n_src > 1:
        _, log_hit_high, log_miss_high = tables(share * ic.peak_ratio)
        log_weights = (-math.log(n_src), math.log1p(-1.0 / n_src))
    else:
        log_hit_high, log_miss_high, log_weights = log_hit, log_miss, (0.0, -math.inf)
    with np.errstate(invalid="ignore"):
        log_cond = np.where(np.isfinite(log_hit), log_mean - log_hit - 0.5 * ic.spread**2, np.inf)
    lattice.table = log_mean.astype(np.float32).reshape(-1)
    lattice._peak = None
    return HitModel(
        log_hit=log_hit.astype(np.float32).reshape(-1),
        log_miss=log_miss.astype(np.float32).reshape(-1),
        log_cond=log_cond.astype(np.float32).reshape(-1),
        spread=float(ic.spread),
        log_explain=math.log(ic.explain_hit),
        log_hit_high=log_hit_high.astype(np.float32).reshape(-1),
        log_miss_high=log_miss_high.astype(np.float32).reshape(-1),
        log_weights=log_weights,
        meander=meander,
        meander_time=meander_time,
        relative_threshold=share,
    )


# ---- the belief's updates (``evidence`` dispatches here) ------------------------------------------


def remaining(m, bel, rows) -> np.ndarray:
    """(R,) sources not yet confirmed."""
    return m.n_src - (bel.conf_hyp[rows] >= 0).sum(axis=1)


def log_else(m, bel, rows) -> np.ndarray:
    """(R,) log-density of a positive reading another remaining source made."""
    cfg = m.config.belief
    return np.where(remaining(m, bel, rows) <= 1, cfg.log_else_one, cfg.log_else_many)


def classify(m, bel, rows, y, cells):
    """Per reading (R, N): kind 2 zero, 1 positive for the remaining sources, 0 unused (NaN, or
    a confirmed source's: some class at its cell has a p_hit there that passes the same gate as
    the remaining hypotheses, since a find pins the cell but not the class); and log y."""
    hm, L = m.hit, m.lattice
    with np.errstate(divide="ignore", invalid="ignore"):
        logy = np.log(y)
    kinds = np.zeros(y.shape, np.int8)
    kinds[y == 0] = 2
    pos = (y > 0) & np.isfinite(logy)
    hyp = bel.conf_hyp[rows]
    have = hyp >= 0
    if have.any() and pos.any():
        cell = np.where(have, hyp, 0) % L.n_cells  # (R, M)
        every = cell[:, :, None] + L.n_cells * np.arange(L.n_classes)  # (R, M, classes)
        k = L.base(cells)[:, :, None, None] + L.offsets[every][:, None]  # (R, N, M, classes)
        lh = np.where(have[:, None, :, None], hm.log_hit.take(k), -np.inf)
        gate = log_else(m, bel, rows) - hm.log_fit
        pos &= ~(lh.max(axis=(2, 3)) >= np.minimum(gate, hm.log_explain)[:, None])
    kinds[pos] = 1
    return kinds, logy


def fold(m, bel, rows, kinds, logy, cells) -> None:
    """Fold the readings of kinds 1 and 2 (R, N) into the rows' stats and positive lists."""
    hm, st, L = m.hit, bel.stats, m.lattice
    R, N = kinds.shape
    use = (kinds > 0).ravel()
    if not use.any():
        return
    gate = (log_else(m, bel, rows) - hm.log_fit).astype(np.float64)
    entry_rows = np.repeat(np.asarray(rows, np.int64), N)[use]
    values = np.where(kinds == 2, -np.inf, logy).ravel()[use]
    fold_kernel(
        st.lo,
        st.n,
        st.a1,
        st.a2,
        st.zb2,
        st.zb1,
        entry_rows,
        L.base(cells).reshape(-1)[use],
        values.astype(np.float64),
        np.repeat(gate, N)[use],
        hm.log_hit,
        hm.log_miss,
        hm.log_cond,
        hm.log_hit_high,
        hm.log_miss_high,
        L.offsets,
        hm.two_levels,
    )
    for a in range(N):
        p = kinds[:, a] == 1
        if p.any():
            pr = rows[p]
            bel.set_positives(pr, cells[p, a], logy[p, a], bel.n_pos[pr])
            bel.n_pos[pr] += 1


def observe(m, bel, hist, rows, y, cells, record: bool = True) -> None:
    """``evidence.observe`` for the intermittent likelihood (no reading contradicts a confirmation)."""
    if record:
        hist.append(rows, y, cells)
        positive = np.where(y > 0, y, np.inf).min(axis=1)
        hist.floor_log[rows] = np.minimum(hist.floor_log[rows], np.log(positive))
    kinds, logy = classify(m, bel, rows, y, cells)
    fold(m, bel, rows, kinds, logy, cells)


def rebuild_row(m, bel, hist, row: int) -> None:
    """Recompute a row's belief from its whole reading history and its confirmations."""
    rows = np.array([row])
    n = int(hist.length[row])
    bel.stats.reset_rows(rows)
    bel.n_pos[row] = 0
    if n == 0:
        return
    y = hist.y[row, :n].reshape(1, n)
    cells = hist.cell[row, :n].astype(np.int64).reshape(1, n, 3)
    kinds, logy = classify(m, bel, rows, y, cells)
    hm, st, L = m.hit, bel.stats, m.lattice
    use = kinds[0] > 0
    if use.any():
        gate = float(log_else(m, bel, rows)[0] - hm.log_fit)
        fold_kernel(
            st.lo,
            st.n,
            st.a1,
            st.a2,
            st.zb2,
            st.zb1,
            np.full(int(use.sum()), row, np.int64),
            L.base(cells[0][use]),
            np.where(kinds[0] == 2, -np.inf, logy[0])[use].astype(np.float64),
            np.full(int(use.sum()), gate),
            hm.log_hit,
            hm.log_miss,
            hm.log_cond,
            hm.log_hit_high,
            hm.log_miss_high,
            L.offsets,
            hm.two_levels,
        )
    p = kinds[0] == 1
    k = int(p.sum())
    bel.n_pos[row] = k
    if k:
        bel.set_positives(np.full(k, row), cells[0][p], logy[0][p], np.arange(k))


def score(m, bel, hist, rows, mask_visited: bool = True):
    """``evidence.score`` for the intermittent likelihood."""
    rows = np.asarray(rows, np.int64)
    st = bel.stats
    q_lo, q_hi = m.config.belief.log_q_range
    ll = np.empty((len(rows), st.lo.shape[1]), np.float32)
    lq = np.empty_like(ll)
    score_kernel(
        st.lo,
        st.n,
        st.a1,
        st.a2,
        st.zb2,
        st.zb1,
        rows,
        np.asarray(bel.n_pos[rows], np.float64),
        np.asarray(log_else(m, bel, rows), np.float64),
        float(q_lo),
        float(q_hi),
        m.hit.spread,
        *m.hit.log_weights,
        ll,
        lq,
    )
    if mask_visited:
        out = hist.visited[rows] & (hist.n_found[rows] >= 0)[:, None]
        if out.any():
            s3 = ll.reshape(len(rows), m.lattice.n_classes, -1)
            np.copyto(s3, NEG, where=out[:, None, :])
    cell_logp, best = B.cell_log_marginal(ll, m.lattice.n_classes)
    return ll, lq, cell_logp, best
