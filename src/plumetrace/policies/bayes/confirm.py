"""Confirmations (sequential conditioning). When the found count rises, the find is placed on
the agent cell the belief ranks highest; its best hypothesis there is confirmed, its field is
subtracted from the reading history and the belief is rebuilt for the sources that remain.
Untold, a visited top cell with probability >= ``confirm_prob`` counts as found instead; if
every source is confirmed and the episode still runs, one was wrong: all are dropped and the
visited cells are banned."""

from __future__ import annotations

import numpy as np

from plumetrace.envs.core import FIND_REWARD
from plumetrace.policies.bayes import evidence
from plumetrace.policies.bayes.model import Model
from plumetrace.policies.bayes.state import BayesState


def finds_in_reward(reward: np.ndarray) -> np.ndarray:
    """Sources found in a step, from its global reward (``FIND_REWARD`` per new find, otherwise
    ``STEP_PENALTY``, or 0 under the paper-literal rule)."""
    return np.maximum(np.rint(np.asarray(reward, dtype=np.float64) / FIND_REWARD), 0).astype(np.int64)


def take_found_count(st: BayesState, n_src: int, start: np.ndarray, env_state, reward, hidden: bool = False) -> None:
    """Record the found count of this step: from ``env_state`` (its found set only), else from
    the global ``reward``, else nothing (untold: -1). Rises become pending finds.

    A map with fewer sources than slots (a varying count) has its padding slots found from the
    start; finds are the rises from there. Told the count (``hidden`` False), the padding is the
    count: those slots are ``Belief.absent``; in the declare task (``hidden``) it is not read."""
    hist, finds = st.history, st.finds
    if env_state is not None:
        total = env_state.found.sum(axis=1)
        if start.any():
            finds.base[start] = total[start]
            if not hidden:
                st.belief.absent[start] = total[start]
                if st.shadow is not None:
                    st.shadow.absent[start] = total[start]
        found = total - finds.base
    elif reward is not None:
        found = np.where(start, 0, np.maximum(hist.n_found, 0) + finds_in_reward(reward))
    else:
        hist.n_found[:] = -1
        return
    finds.ended = (found + (0 if hidden else finds.base) >= n_src) & ~start
    told = ~start & (hist.n_found >= 0)
    finds.pending[told] += np.maximum(found[told] - hist.n_found[told], 0)
    hist.n_found = np.asarray(found, dtype=np.int64)


def confirm(m: Model, st: BayesState, rows: np.ndarray, pos: np.ndarray):
    """Place the rows' finds (agents at pos (R, N, 3)) and return the main belief's final scores
    (``evidence.score``). Where the found count is told, a reported find goes to the agent cell
    the belief ranks highest, and a known source whose hypothesis was dropped gets the best one
    at its cell again; where it is not told, a visited top cell with P >= ``confirm_prob``
    counts as found."""
    bel, finds = st.belief, st.finds
    told = st.history.n_found[rows] >= 0
    lost = ((finds.src_cell[rows] >= 0) & (bel.conf_hyp[rows] < 0)).any(axis=1)
    redo = told & ((finds.pending[rows] > 0) | lost)
    if redo.any():
        place_finds(m, st, rows[redo], pos[redo])
    if told.all():
        return evidence.score(m, bel, st.history, rows)
    return confirm_untold(m, st, rows)


def place_finds(m: Model, st: BayesState, rows: np.ndarray, pos: np.ndarray) -> None:
    """Put each pending find on the best-ranked agent cell not yet known to hold one, and
    confirm the best hypothesis at every known source cell whose slot is empty."""
    bel, finds, nc = st.belief, st.finds, m.lattice.n_cells
    _, lq, cell_logp, best = evidence.score(m, bel, st.history, rows, mask_visited=False)
    for i, r in enumerate(rows):
        agent_cells = m.lattice.flat(pos[i])
        if not st.swarm.finder[r].all():  # faults: only a drone alive before and after the step (it moved)
            agent_cells = agent_cells[st.swarm.finder[r]]
        for _ in range(int(finds.pending[r])):
            free = np.flatnonzero(finds.src_cell[r] < 0)
            fresh = ~np.isin(agent_cells, finds.src_cell[r])
            if len(free) == 0 or not fresh.any():
                break
            finds.src_cell[r, free[0]] = agent_cells[fresh][cell_logp[i, agent_cells[fresh]].argmax()]
        finds.pending[r] = 0
        for slot in np.flatnonzero((finds.src_cell[r] >= 0) & (bel.conf_hyp[r] < 0)):
            c = finds.src_cell[r, slot]
            h = best[i, c] * nc + c
            bel.conf_hyp[r, slot] = h
            bel.conf_lq[r, slot] = lq[i, h]  # the prior's lower end where it explains nothing
        evidence.rebuild_row(m, bel, st.history, int(r))


def confirm_untold(m: Model, st: BayesState, rows: np.ndarray):
    """Confirm visited top cells with P >= ``confirm_prob`` until none is left; returns the
    final scores."""
    bel, hist, nc = st.belief, st.history, m.lattice.n_cells
    score, lq, cell_logp, best = evidence.score(m, bel, hist, rows)
    for _ in range(m.n_src + 1):
        top = cell_logp.argmax(axis=1)
        rr = np.arange(len(rows))
        ok = (
            (cell_logp[rr, top] >= np.log(m.config.confirm_prob))
            & hist.visited[rows, top]
            & ~st.finds.banned[rows, top]
        )
        exhausted = evidence.remaining(m, bel, rows) <= 0
        if not (ok.any() or exhausted.any()):
            break
        for i in np.flatnonzero(ok | exhausted):
            r = rows[i]
            if exhausted[i]:
                bel.conf_hyp[r] = -1
                st.finds.banned[r] |= hist.visited[r]
            else:
                h = best[i, top[i]] * nc + top[i]
                slot = int(np.flatnonzero(bel.conf_hyp[r] < 0)[0])
                bel.conf_hyp[r, slot] = h
                bel.conf_lq[r, slot] = lq[i, h]
            evidence.rebuild_row(m, bel, hist, int(r))
        score, lq, cell_logp, best = evidence.score(m, bel, hist, rows)
    return score, lq, cell_logp, best
