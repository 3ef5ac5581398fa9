"""Folding readings into a belief. Every new reading is first compared with the sources already
confirmed: a reading they explain becomes an upper bound for the others, a reading they
contradict (a zero where one predicts a clear concentration, a reading well below its
prediction) drops that confirmation and the belief is rebuilt from the history. The rest update
the per-hypothesis statistics (``belief.fold_positive`` / ``fold_bound``)."""

from __future__ import annotations

import numpy as np

from plumetrace.envs.sensors import Z_BOUND
from plumetrace.policies.bayes import belief as B
from plumetrace.policies.bayes import intermittent
from plumetrace.policies.bayes.config import DELTA, MIN_POS_LOG, NEG, SOURCE_FLOOR_MARGIN, ZERO_LOG
from plumetrace.policies.bayes.model import Model
from plumetrace.policies.bayes.state import Belief, History


def observe(
    m: Model, bel: Belief, hist: History, rows: np.ndarray, y: np.ndarray, cells: np.ndarray, record: bool = True
) -> None:
    """Update the rows' belief with readings y (R, N) at cells (R, N, 3). ``record``: also append
    them to the history and lower the floor estimate (the main belief; the next-source belief
    reads the same history)."""
    if m.hit is not None:
        return intermittent.observe(m, bel, hist, rows, y, cells, record)
    rebuild = np.zeros(len(rows), bool)
    if record:
        hist.append(rows, y, cells)
        if m.soft_zeros:
            positive = np.where(y > 0, y, np.inf).min(axis=1)
            new_floor = np.minimum(hist.floor_log[rows], np.log(positive))
            rebuild |= new_floor < hist.floor_log[rows] - np.log(10.0)
            hist.floor_log[rows] = new_floor
    kinds, values, bad = classify(m, bel, hist, rows, y, cells)
    rebuild |= bad.any(axis=(1, 2))
    if bad.any():
        drop_contradicted(bel, rows, bad)
    inc = np.flatnonzero(~rebuild)
    for lo in range(0, len(inc), m.config.chunk):  # bounded temporary memory
        part = inc[lo : lo + m.config.chunk]
        for a in range(y.shape[1]):
            fold(m, bel, hist, rows[part], kinds[part, a], values[part, a], cells[part, a])
    for r in rows[rebuild]:
        rebuild_row(m, bel, hist, int(r))


def confirmed_log_c(m: Model, bel: Belief, rows: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """(R, C, M) log C of each confirmed source at cells (R, C, 3) (-inf where a slot is empty)."""
    hyp = bel.conf_hyp[rows]  # (R, M)
    have = hyp >= 0
    g = m.lattice.log_g_at(cells[:, :, None, :], np.where(have, hyp, 0)[:, None, :])
    return np.where(have[:, None, :], bel.conf_lq[rows][:, None, :] + g, -np.inf)


def classify(m: Model, bel: Belief, hist: History, rows, y, cells):
    """Per reading: kind 1 positive (value = log residual reading), 2 bound (value = log
    bound), 0 unused; and which confirmed sources it contradicts (R, N, M)."""
    logc = confirmed_log_c(m, bel, rows, cells)  # (R, N, M)
    with np.errstate(divide="ignore"):
        logy = np.log(y)
    tot = np.logaddexp.reduce(logc, axis=2) if logc.shape[2] > 1 else logc[:, :, 0]
    kinds = np.zeros(y.shape, np.int8)
    values = np.zeros(y.shape)
    zero = y <= 0
    if m.soft_zeros:
        fl = zero_bound(bel, hist, rows)[:, None]
        zb = zero & np.isfinite(fl)
        kinds[zb] = 2
        values[zb] = np.broadcast_to(fl, y.shape)[zb]
        bad_zero = np.zeros(logc.shape, bool)
    else:
        kinds[zero] = 2
        values[zero] = ZERO_LOG
        bad_zero = zero[:, :, None] & (logc > ZERO_LOG + 50)
    pos = ~zero & (logy >= MIN_POS_LOG)
    with np.errstate(invalid="ignore", over="ignore"):
        rho = np.exp(np.minimum(tot - logy, 50.0))
    bad_pos = pos[:, :, None] & (logc > logy[:, :, None] + 1.0)
    share = m.config.explained_share
    explained = pos & (rho >= share)
    kinds[explained] = 2
    values[explained] = (logy + np.log(np.maximum(1 - rho, 0) + 0.3))[explained]
    free = pos & (rho < share)
    kinds[free] = 1
    with np.errstate(invalid="ignore"):
        values[free] = (logy + np.log1p(-np.minimum(rho, share)))[free]
    return kinds, values, bad_zero | bad_pos


def zero_bound(bel: Belief, hist: History, rows) -> np.ndarray:
    """(R,) log C that a zero reading bounds (soft zeros; +inf: unknown): the smallest
    positive reading (the floor lies below it) or, tighter, the floor the confirmed sources
    imply (``floor_from_sources``), each with a margin for the noise."""
    return np.minimum(hist.floor_log[rows] + 0.3, bel.source_floor[rows] + SOURCE_FLOOR_MARGIN)


def set_source_floor(m: Model, bel: Belief, rows) -> None:
    """The floor the rows' confirmed sources imply (``floor_from_sources``, ``confirmed_floor``;
    never below the sensor's absolute floor, the larger of the two applies)."""
    bel.source_floor[rows] = np.inf
    if m.sensor.relative_floor > 0 and m.config.floor_from_sources:
        implied = confirmed_floor(
            m.lattice, bel.conf_hyp[rows], bel.conf_lq[rows], m.sensor.relative_floor, m.config.belief.log_q_range[0]
        )
        if m.sensor.detection_floor > 0:
            implied = np.maximum(implied, np.log(m.sensor.detection_floor))
        bel.source_floor[rows] = implied


def confirmed_floor(
    lattice: B.PlumeLattice, hyp: np.ndarray, lq: np.ndarray, relative_floor: float, q_min: float
) -> np.ndarray:
    """(R,) log of the relative floor that confirmed sources imply: ``relative_floor`` times the
    largest concentration of their summed predicted field over the grid (hypotheses hyp (R, M),
    -1 empty, log q lq (R, M)). +inf where none is confirmed, or where one's q is not pinned by
    readings (at or below the prior's lower end ``q_min``: it explained none when confirmed,
    e.g. found by standing on it)."""
    out = np.full(len(hyp), np.inf)
    have = hyp >= 0
    pinned = ~have | (lq > q_min)
    i = np.flatnonzero(have.any(axis=1) & pinned.all(axis=1))
    if len(i) == 0:
        return out
    L = lattice
    g = L.table.take(L.base(L.coords)[None, None, :] + L.offsets[np.where(have[i], hyp[i], 0)][:, :, None])
    log_c = np.where(have[i][:, :, None], g + lq[i][:, :, None], -np.inf)  # (R, M, cells)
    out[i] = np.logaddexp.reduce(log_c, axis=1).max(axis=1) + np.log(relative_floor)
    return out


def drop_contradicted(bel: Belief, rows, bad) -> None:
    """Empty the confirmation slots that a reading contradicts (bad (R, N, M))."""
    r_idx, m_idx = np.nonzero(bad.any(axis=1))
    bel.conf_hyp[rows[r_idx], m_idx] = -1


def fold(m: Model, bel: Belief, hist: History, rows, kind, value, cells) -> None:
    """Fold one reading per row (kind, value, cell) into the stats and the positive list."""
    p = kind == 1
    if p.any():
        pr = rows[p]
        B.fold_positive(m.lattice, bel.stats, pr, cells[p], value[p], footprint_reach(m, hist, pr, value[p]))
        bel.set_positives(pr, cells[p], value[p], bel.n_pos[pr])
        bel.n_pos[pr] += 1
    b = kind == 2
    if b.any():
        B.fold_bound(m.lattice, bel.stats, rows[b], cells[b], value[b])


def footprint_reach(m: Model, hist: History, rows, logy) -> np.ndarray | None:
    """Per positive reading (log residual logy of episode row rows): how far below its own
    peak a hypothesis's log g may lie and still explain it (``own_footprint``); None: no
    such limit. A source q g with own peak q g_max: the floor f = share x maximum >= share x
    q g_max, and the smallest positive reading so far lies above f (``floor_log``). A
    residual y it explains reads q g (1 + k e), so g / g_max >= share (y / f) / (1 + 6 k_max),
    and y / f >= min(1, y / smallest reading). DELTA more covers the rest of the cluster (the
    other sources' share)."""
    share = m.sensor.relative_floor
    if share <= 0 or not m.config.own_footprint:
        return None
    noise = np.log1p(float(Z_BOUND) * m.sensor.noise_high)
    return np.log(share) - noise - DELTA + np.minimum(0.0, logy - hist.floor_log[rows])


def rebuild_row(m: Model, bel: Belief, hist: History, row: int) -> None:
    """Recompute a row's belief from its whole reading history and its confirmations."""
    if m.hit is not None:
        return intermittent.rebuild_row(m, bel, hist, row)
    rows = np.array([row])
    n = int(hist.length[row])
    y = hist.y[row, :n].reshape(1, n)
    cells = hist.cell[row, :n].astype(np.int64).reshape(1, n, 3)
    for _ in range(m.n_src + 1):
        set_source_floor(m, bel, rows)
        kinds, values, bad = classify(m, bel, hist, rows, y, cells)
        if not bad.any():
            break
        drop_contradicted(bel, rows, bad)
    kinds, values, cells = kinds[0], values[0], cells[0]
    p, b = kinds == 1, kinds == 2
    k = int(p.sum())
    B.build_stats(
        m.lattice,
        bel.stats,
        row,
        cells[p],
        values[p],
        cells[b],
        values[b],
        footprint_reach(m, hist, np.full(k, row), values[p]),
    )
    bel.n_pos[row] = k
    if k:
        bel.set_positives(np.full(k, row), cells[p], values[p], np.arange(k))


def remaining(m: Model, bel: Belief, rows) -> np.ndarray:
    """(R,) sources not yet confirmed."""
    return m.n_src - (bel.conf_hyp[rows] >= 0).sum(axis=1) - bel.absent[rows]


def score(m: Model, bel: Belief, hist: History, rows, mask_visited: bool = True):
    """Scores (R, n_hyp) of the next source's hypotheses, their log q, the cell marginal
    log P(source at cell) (R, n_cells) and the best class per cell. Where the found count is
    told, a visited cell holds no unfound source, so its hypotheses are out (``mask_visited``)."""
    if m.hit is not None:
        return intermittent.score(m, bel, hist, rows, mask_visited)
    cfg = m.config.belief
    log_else = np.where(remaining(m, bel, rows) <= 1, cfg.log_else_one, cfg.log_else_many)
    score_, lq = B.scores(
        bel.stats,
        rows,
        bel.n_pos[rows],
        log_else,
        cfg,
        m.log_violation,
        miss=m.sensor.miss_probability if m.soft_zeros else 0.0,
    )
    if mask_visited:
        out = hist.visited[rows] & (hist.n_found[rows] >= 0)[:, None]
        if out.any():
            s3 = score_.reshape(len(rows), m.lattice.n_classes, -1)
            np.copyto(s3, NEG, where=out[:, None, :])
    cell_logp, best = B.cell_log_marginal(score_, m.lattice.n_classes)
    return score_, lq, cell_logp, best
