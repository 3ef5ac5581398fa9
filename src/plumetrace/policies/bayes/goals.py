"""Goals: candidate targets, probes and their assignment to agents.

Candidate targets are unvisited cells ranked by log P(source) - ``distance_weight`` * (moves
from the nearest agent). Agents pursue different hypotheses: targets are picked greedily, each
candidate losing ``overlap_weight`` per reading already explained by a picked target, and each
sure target goes to the nearest free agent. An agent without a sure target probes: the nearby
cell or candidate whose reading would reveal the most of the hidden belief mass per move,
keeping its previous goal unless another is clearly better (hysteresis)."""

from __future__ import annotations

import numpy as np

from plumetrace.policies.bayes import belief as B
from plumetrace.policies.bayes.config import DELTA, ZERO_LOG
from plumetrace.policies.bayes.evidence import confirmed_log_c
from plumetrace.policies.bayes.kernels import detect_kernel, systematic_draw_kernel
from plumetrace.policies.bayes.model import Model
from plumetrace.policies.bayes.state import Belief, History

AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
"""The six axis directions, in the order of the actions."""


def plan_goals(
    m: Model, bel: Belief, hist: History, probe_goal, rows, pos, score, cell_logp, best, avail, probe: bool = True
):
    """Goals (R, N, 3) of the agents ``avail`` (R, N) at pos (R, N, 3), which of them probe
    (R, N) (their goals are set by ``probe_goals`` only if ``probe``; ``probe_goal`` (E, N, 3)
    holds the previous ones) and the candidate targets (R, K)."""
    cfg, L = m.config, m.lattice
    R, N = pos.shape[:2]
    dist = moves_to_cells(pos, L.coords)  # (R, N, cells)
    dist = np.where(avail[:, :, None], dist, np.iinfo(dist.dtype).max)
    key = cell_logp - cfg.distance_weight * dist.min(axis=1).astype(np.float64)
    key = np.where(hist.visited[rows], -np.inf, key)
    K = min(max(cfg.n_candidates, N), L.n_cells)
    cand = np.argpartition(-key, K - 1, axis=1)[:, :K]  # (R, K)
    rr = np.arange(R)[:, None]
    ckey = key[rr, cand]
    order = np.argsort(-ckey, axis=1, kind="stable")
    cand, ckey = cand[rr, order], ckey[rr, order]
    targets, sure = pick_targets(m, bel, rows, cand, ckey, cell_logp, best, N)
    goal, free = nearest_free(pos, L.coords[targets], sure, avail)
    if probe and free.any():
        rows_f = np.flatnonzero(free.any(axis=1))
        goal[rows_f] = probe_goals(
            m,
            bel,
            hist,
            probe_goal,
            rows[rows_f],
            pos[rows_f],
            free[rows_f],
            goal[rows_f],
            score[rows_f],
            cand[rows_f],
            cell_logp[rows_f],
        )
    return goal, free, cand


def pick_targets(m: Model, bel: Belief, rows, cand, ckey, cell_logp, best, n_targets: int):
    """Targets (R, n) picked greedily from the ranked candidates (R, K) (keys ckey), each
    candidate losing ``overlap_weight`` per reading a picked one explains, and whether each is
    sure (likely enough and explaining nothing a picked one does)."""
    cfg, L = m.config, m.lattice
    R, K = cand.shape
    hyp = best[np.arange(R)[:, None], cand] * L.n_cells + cand  # (R, K)
    explained = explained_readings(m, bel, rows, hyp)  # (R, K, P)
    taken = np.zeros((R, K), bool)
    union = np.zeros(explained.shape[::2], bool)
    targets = np.zeros((R, n_targets), np.int64)
    sure = np.zeros((R, n_targets), bool)
    rr = np.arange(R)
    for j in range(n_targets):
        overlap = (explained & union[:, None, :]).sum(-1)
        adj = np.where(taken, -np.inf, ckey - cfg.overlap_weight * overlap)
        pick = adj.argmax(axis=1)
        taken[rr, pick] = True
        union |= explained[rr, pick]
        targets[:, j] = cand[rr, pick]
        sure[:, j] = (cell_logp[rr, targets[:, j]] >= np.log(cfg.explore_below)) & (overlap[rr, pick] == 0)
    return targets, sure


def probe_goals(
    m: Model, bel: Belief, hist: History, probe_goal, rows, pos, free, goal, score, cand, cell_logp
) -> np.ndarray:
    """Goals for the free agents: the cell (nearby probes along the axes, the candidate targets,
    or the agent's previous probe goal) that resolves the most belief mass per move: the
    probability that its reading reveals a source the belief still hides (over hypotheses drawn
    from the belief) plus the probability that a source sits on it. Probes taken by one agent
    discount the same hypotheses for the next."""
    cfg, L = m.config, m.lattice
    R, N = pos.shape[:2]
    offs = np.concatenate([AXES * d for d in cfg.probe_distances])  # (D0, 3)
    near = np.clip(pos[:, :, None, :] + offs[None, None], 0, m.grid - 1)  # (R, N, D0, 3)
    prev = probe_goal[rows]  # (R, N, 3), -1: none
    prev = np.where((prev < 0).any(-1, keepdims=True), pos, prev)[:, :, None, :]
    own = np.concatenate([near, prev], axis=2)  # (R, N, D0 + 1, 3): each agent's own goals
    shared = L.coords[cand]  # (R, K, 3): goals every agent weighs
    D0, K = near.shape[2], shared.shape[1]
    # an agent's goals in order: its nearby probes, the shared goals, its last goal
    probes = np.concatenate([near, np.broadcast_to(shared[:, None], (R, N, K, 3)), prev], axis=2)  # (R, N, D, 3)
    hyp = draw(score, cfg.probe_samples)  # (R, S)
    # the detection of the shared goals once per row, not once per agent
    det_own = detect(m, bel, hist, rows, own.reshape(R, N * (D0 + 1), 3), hyp).reshape(R, N, D0 + 1, -1)
    det_shared = detect(m, bel, hist, rows, shared, hyp)  # (R, K, S)
    dist = np.abs(probes - pos[:, :, None, :]).sum(-1)  # (R, N, D)
    seen = np.zeros((R, hyp.shape[1]), np.float32)
    out = goal.copy()
    rr = np.arange(R)
    on_cell = np.exp(cell_logp[rr[:, None, None], L.flat(probes)])  # (R, N, D)
    taken = np.zeros((R, L.n_cells), bool)
    for a in range(N):
        flat_a = L.flat(probes[:, a])
        unseen = (1 - seen)[:, None, :]
        m_own, m_shared = (det_own[:, a] * unseen).mean(-1), (det_shared * unseen).mean(-1)
        mass = np.concatenate([m_own[:, :D0], m_shared, m_own[:, D0:]], axis=1) + np.where(
            taken[rr[:, None], flat_a], 0.0, on_cell[:, a]
        )
        val = mass / np.maximum(dist[:, a], 1)  # the mass resolved per move
        val[:, -1] *= cfg.probe_commitment  # hysteresis: no flip-flopping between near-equal goals
        fresh = ~hist.visited[rows[:, None], flat_a]
        val = np.where((dist[:, a] > 0) & fresh, val, -1.0)
        pick = val.argmax(axis=1)
        use = free[:, a]
        out[use, a] = probes[rr, a, pick][use]
        in_shared = (pick >= D0) & (pick < D0 + K)
        det_pick = np.where(
            in_shared[:, None],
            det_shared[rr, np.clip(pick - D0, 0, K - 1)],
            det_own[rr, a, np.where(pick < D0, pick, D0)],
        )
        seen = np.where(use[:, None], np.maximum(seen, det_pick), seen)
        taken[rr[use], flat_a[rr, pick][use]] = True
    return out


def draw(score, n_samples: int) -> np.ndarray:
    """(R, S) hypotheses drawn from the belief by systematic resampling (deterministic)."""
    out = np.empty((score.shape[0], n_samples), np.int64)
    systematic_draw_kernel(score, out)
    return out


def detect(m: Model, bel: Belief, hist: History, rows, cells, hyp) -> np.ndarray:
    """(R, C, S) float32: whether a reading at each cell (R, C, 3) would reveal each drawn
    hypothesis (R, S): its predicted concentration exceeds ``reveal_share`` of what the
    confirmed sources predict there (and the floor). A hypothesis that explains no reading yet
    has q free under its bounds: the share of that range that would be seen. (float32: this is
    the planner's hottest loop.)"""
    cfg, L = m.config, m.lattice
    f32 = np.float32
    q_lo, q_hi = cfg.belief.log_q_range
    st = bel.stats
    lo = st.lo[rows[:, None], hyp]
    n = st.n[rows[:, None], hyp]
    with np.errstate(invalid="ignore"):
        lq = lo + st.a1[rows[:, None], hyp] / np.maximum(n, 1)
    known = B.explains(n, lq, cfg.belief)
    lq = np.where(known, lq, 0).astype(f32)
    # the intermittent likelihood keeps no bounds (its zb1 is the higher threshold level's sum)
    bound = -st.zb1[rows[:, None], hyp] if m.hit is None else np.float32(q_hi)
    with np.errstate(invalid="ignore"):
        upper = np.minimum(np.minimum(np.where(np.isfinite(lo), lo - DELTA, q_hi), bound), q_hi).astype(f32)
    inv_width = (1.0 / np.maximum(upper - f32(q_lo), f32(1e-3))).astype(f32)
    logc = confirmed_log_c(m, bel, rows, cells)  # (R, C, M)
    tot = np.logaddexp.reduce(logc, axis=2) if logc.shape[2] > 1 else logc[:, :, 0]
    thr = np.maximum(tot + np.log(cfg.reveal_share), ZERO_LOG)
    if m.soft_zeros:
        floor = np.minimum(hist.floor_log[rows], bel.source_floor[rows])
        thr = np.maximum(thr, np.where(np.isfinite(floor), floor, -50.0)[:, None])
    out = np.empty(cells.shape[:2] + hyp.shape[1:], f32)
    detect_kernel(L.table, L.base(cells), L.offsets[hyp], thr.astype(f32), known, lq, upper, inv_width, out)
    return out


def explained_readings(m: Model, bel: Belief, rows, hyp) -> np.ndarray:
    """(R, K, P) whether each candidate hypothesis explains each current positive reading."""
    P = max(int(bel.n_pos[rows].max()), 1)
    cells = bel.pos_cell[rows, :P].astype(np.int64)  # (R, P, 3)
    logy = bel.pos_logy[rows, :P]
    g = m.lattice.log_g_at(cells[:, None, :, :], hyp[:, :, None])  # (R, K, P)
    lo = bel.stats.lo[rows[:, None], hyp]  # (R, K)
    valid = np.arange(P)[None, :] < bel.n_pos[rows][:, None]
    with np.errstate(invalid="ignore"):
        return (logy[:, None, :] - g <= lo[:, :, None] + DELTA) & valid[:, None, :]


def nearest_free(pos: np.ndarray, targets: np.ndarray, sure: np.ndarray, avail: np.ndarray):
    """Sure targets (R, N, 3) in priority order go to the nearest free agent of ``avail``
    (R, N); returns goals (R, N, 3) and which agents are left free (they probe; their goal is
    their unsure target until then)."""
    R, N = pos.shape[:2]
    free = avail.copy()
    goal = targets.copy()
    rr = np.arange(R)
    for j in range(N):
        d = np.abs(pos - targets[:, j : j + 1, :]).sum(-1)
        d = np.where(free, d, np.iinfo(np.int64).max)
        agent = d.argmin(axis=1)
        s = sure[:, j] & free.any(axis=1)
        goal[rr[s], agent[s]] = targets[s, j]
        free[rr[s], agent[s]] = False
    return goal, free


def moves_to_cells(pos: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """Moves (..., N, C) int16 from agents at pos (..., N, 3) to cells coords (C, 3), one axis
    at a time (no (..., N, C, 3) temporary)."""
    p, c = pos.astype(np.int16), coords.T.astype(np.int16)
    return sum(np.abs(p[..., k, None] - c[k]) for k in range(3))


def move_towards(pos: np.ndarray, goal: np.ndarray, grid_shape: np.ndarray) -> np.ndarray:
    """Action (...,) that shrinks the largest coordinate gap from pos to goal (..., 3). At the goal
    itself (an unvisited start cell) the agent steps off the grid if it can (it stays put and
    the move counts), else moves inward to come back next step."""
    diff = goal - pos
    axis = np.abs(diff).argmax(axis=-1)
    step = np.take_along_axis(diff, axis[..., None], axis=-1)[..., 0]
    action = 2 * axis + (step < 0)
    at_goal = (diff == 0).all(axis=-1)
    if at_goal.any():
        low = pos == 0
        high = pos == grid_shape - 1
        edge_axis = np.where(low.any(-1), low.argmax(-1), high.argmax(-1))
        on_edge = low.any(-1) | high.any(-1)
        off = np.where(low.any(-1), 2 * edge_axis + 1, 2 * edge_axis)  # move off the grid
        action = np.where(at_goal, np.where(on_edge, off, 0), action)
    return action.astype(np.int64)
