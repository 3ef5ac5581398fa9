"""The planner's compiled loops (numba). Each runs over every (class, cell) hypothesis of every
episode every step, where NumPy passes over float32 arrays would dominate the planner's time.
Arithmetic inside is float64; the wrappers in ``belief`` and ``goals`` document the contracts."""

from __future__ import annotations

import numpy as np

from plumetrace.extras import require
from plumetrace.policies.bayes.config import DELTA, NEG

# numba is the [bayes] extra: without it the planner ends in one line naming it. No NumPy twin:
# NumPy's SIMD exp/log and pairwise sums round differently from these scalar loops.
numba = require("numba", extra="bayes", needed_by="the Bayesian planner (--policy bayes)")


@numba.njit(cache=True, nogil=True)
def peak_kernel(table, bases, offsets, out):
    """out[h]: the largest log g of hypothesis h over the receptor cells ``bases``."""
    for c in range(bases.shape[0]):
        b = bases[c]
        for h in range(offsets.shape[0]):
            v = table[b + offsets[h]]
            if v > out[h]:
                out[h] = v


@numba.njit(cache=True, nogil=True)
def fold_positive_kernel(lo, n, a1, a2, rows, base, logy, table, offsets, peak, reach):
    """Fold positive readings into every hypothesis's residual cluster (``belief.fold_positive``)."""
    gated = peak.shape[0] > 0
    for i in range(rows.shape[0]):  # in order: several readings of one row fold one after another
        r, b, y = rows[i], base[i], np.float64(logy[i])
        for h in range(offsets.shape[0]):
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
def fold_bound_kernel(zb1, zb2, rows, base, logb, table, offsets):
    """Fold upper bounds into every hypothesis's two tightest ones (``belief.fold_bound``)."""
    for i in range(rows.shape[0]):
        r, b, v0 = rows[i], base[i], np.float64(logb[i])
        for h in range(offsets.shape[0]):
            v = table[b + offsets[h]] - v0
            top = zb1[r, h]
            zb2[r, h] = max(zb2[r, h], min(top, v))
            zb1[r, h] = max(top, v)


@numba.njit(cache=True, nogil=True)
def scores_kernel(
    lo, n, a1, a2, zb1, zb2, rows, n_pos, log_else, q_lo, q_hi, q_max, sigma, log_violation, miss, ll, lq_out
):
    """Log score and profiled log q of every hypothesis (``belief.scores``)."""
    log_norm = np.log(sigma * np.sqrt(2 * np.pi))
    inv_2s2 = 1.0 / (2 * sigma * sigma)
    for i in range(rows.shape[0]):
        r, npos, le = rows[i], n_pos[i], log_else[i]
        for h in range(lo.shape[1]):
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
                # the common -log(width) is left out of both branches
                ll[i, h] = np.log(upper) + npos * le
                lq_out[i, h] = q_lo


@numba.njit(cache=True, nogil=True)
def cell_log_marginal_kernel(s3, cell, best):
    """Normalised log P(source at cell) and the best class per cell (``belief.cell_log_marginal``)."""
    n_rows, n_classes, n_cells = s3.shape
    neg = NEG
    for r in range(n_rows):
        for c in range(n_cells):
            k, top = 0, s3[r, 0, c]
            for s in range(1, n_classes):
                if s3[r, s, c] > top:  # the first of equal scores, as argmax
                    k, top = s, s3[r, s, c]
            best[r, c] = k
            if top == neg:  # every class out (visited): NEG + log(n_classes) is NEG in float32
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


@numba.njit(cache=True, nogil=True)
def detect_kernel(table, base, offsets, thr, known, lq, upper, inv_width, out):
    """out[r, c, s]: with margin = log g - thr (log g of hypothesis s at cell c; -inf where the
    cell is not downwind), 1 if a hypothesis that explains readings (known) is seen there
    (log q > -margin), else the share of its free q range that is seen."""
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            b, t = base[r, c], thr[r, c]
            for s in range(out.shape[2]):
                margin = table[b + offsets[r, s]] - t
                if known[r, s]:
                    out[r, c, s] = 1.0 if margin > -lq[r, s] else 0.0
                else:
                    out[r, c, s] = min(max((margin + upper[r, s]) * inv_width[r, s], 0.0), 1.0)


@numba.njit(cache=True, nogil=True)
def systematic_draw_kernel(score, out):
    """out[r, k]: the first hypothesis whose cumulative weight exp(score) reaches the share
    (k + 1/2) / S of row r's total (the inverse CDF at evenly spaced points)."""
    n_rows, n_hyp = score.shape
    n_samples = out.shape[1]
    neg = NEG
    w = np.empty(n_hyp)  # each weight computed once, used by both passes
    for r in range(n_rows):
        top = score[r].max()
        total = 0.0
        for h in range(n_hyp):
            if score[r, h] != neg:  # exp(NEG - top) is exactly 0: skipping it changes nothing
                w[h] = np.exp(np.float64(score[r, h]) - top)
                total += w[h]
        acc, k = 0.0, 0
        for h in range(n_hyp):
            if score[r, h] == neg:  # acc unchanged: the loop below would draw nothing here
                continue
            acc += w[h]
            while k < n_samples and acc >= (k + 0.5) * total / n_samples:
                out[r, k] = h
                k += 1
        while k < n_samples:  # rounding at the top end
            out[r, k] = n_hyp - 1
            k += 1
