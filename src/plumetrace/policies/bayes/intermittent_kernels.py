"""The intermittent likelihood's compiled loops (numba): folding readings into every
hypothesis's hurdle statistics and scoring them, with the log normal-CDF helpers. They run over
every (class, cell) hypothesis of every episode every step; kept apart from ``intermittent``
(the model, its tables and the NumPy wrappers that document the contracts) as ``kernels`` is
kept apart from ``belief``. Arithmetic inside is float64."""

from __future__ import annotations

import math

import numpy as np

from plumetrace.extras import require
from plumetrace.policies.bayes.config import NEG

numba = require("numba", extra="bayes", needed_by="the Bayesian planner (--policy bayes)")


@numba.njit(cache=True, nogil=True)
def fold_kernel(lo, n, a1, a2, z, z_high, rows, base, logy, gate, log_hit, log_miss, log_cond, log_hit_high,
                log_miss_high, offsets, two):  # fmt: skip
    """Fold readings into every hypothesis, in order (logy -inf: a zero; else a positive,
    assigned to a hypothesis whose log p_hit is at least gate[i]); z and, if ``two``, z_high at
    the two threshold levels."""
    neg = NEG
    for i in range(rows.shape[0]):
        r, b, y, g = rows[i], base[i], np.float64(logy[i]), gate[i]
        if y == -np.inf:
            for h in range(offsets.shape[0]):
                k = b + offsets[h]
                old = np.float64(z[r, h])
                if old == neg:
                    old = 0.0
                z[r, h] = old + log_miss[k]
                if two:
                    old = np.float64(z_high[r, h])
                    if old == neg:
                        old = 0.0
                    z_high[r, h] = old + log_miss_high[k]
            continue
        for h in range(offsets.shape[0]):
            k = b + offsets[h]
            lh = np.float64(log_hit[k])
            if lh < g:  # another source's reading (costs log_else when scored)
                continue
            d = y - log_cond[k]
            old = np.float64(z[r, h])
            if old == neg:
                old = 0.0
            z[r, h] = old + lh
            if two:
                old = np.float64(z_high[r, h])
                if old == neg:
                    old = 0.0
                z_high[r, h] = old + log_hit_high[k]
            cnt = n[r, h]
            if cnt == 0:
                lo[r, h], a1[r, h], a2[r, h] = d, 0.0, 0.0
            else:
                off = d - np.float64(lo[r, h])
                a1[r, h] += off
                a2[r, h] += off * off
            n[r, h] = cnt + 1


@numba.njit(cache=True, nogil=True)
def _log_ndtr(x):
    if x > -20.0:
        return math.log(0.5 * math.erfc(-x / math.sqrt(2.0)))
    return -0.5 * x * x - math.log(-x) - 0.5 * math.log(2.0 * math.pi)


@numba.njit(cache=True, nogil=True)
def _log_ndtr_diff(a, b):
    """log(Phi(b) - Phi(a)), a < b."""
    if a > 0.0:
        a, b = -b, -a
    lb, la = _log_ndtr(b), _log_ndtr(a)
    return lb + math.log1p(-math.exp(min(la - lb, 0.0)) + 1e-300)


@numba.njit(cache=True, nogil=True)
def score_kernel(lo, n, a1, a2, z, z_high, rows, n_pos, log_else, q_lo, q_hi, spread, lw, lw_high, ll, lq_out):
    """Log score and mean log q of every hypothesis (see ``intermittent``'s docstring)."""
    neg = NEG
    two = lw_high > -np.inf
    log_norm = math.log(spread) + 0.5 * math.log(2.0 * math.pi)
    inv_2s2 = 1.0 / (2.0 * spread * spread)
    log_width = math.log(q_hi - q_lo)
    for i in range(rows.shape[0]):
        r, npos, le = rows[i], n_pos[i], log_else[i]
        for h in range(lo.shape[1]):
            zz = np.float64(z[r, h])
            if zz == neg:
                zz = 0.0
            if two:
                zh = np.float64(z_high[r, h])
                if zh == neg:
                    zh = 0.0
                a, c = lw + zz, lw_high + zh
                top = max(a, c)
                zz = top + math.log1p(math.exp(min(a, c) - top)) if top > -np.inf else top
            cnt = np.float64(n[r, h])
            if cnt > 0:
                mean = a1[r, h] / cnt
                d_bar = lo[r, h] + mean
                sse = max(a2[r, h] - a1[r, h] * mean, 0.0)
                k = math.sqrt(cnt) / spread
                fit = (
                    -(cnt - 1.0) * log_norm
                    - 0.5 * math.log(cnt)
                    - sse * inv_2s2
                    + _log_ndtr_diff((q_lo - d_bar) * k, (q_hi - d_bar) * k)
                    - log_width
                )
                lq_out[i, h] = min(max(d_bar, q_lo), q_hi)
            else:
                fit = 0.0
                lq_out[i, h] = q_lo
            ll[i, h] = zz + fit + (npos - cnt) * le
