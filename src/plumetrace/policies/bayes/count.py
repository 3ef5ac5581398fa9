"""The count of sources, when it is hidden (the declare task, docs/hidden-count.md), and when to
stop.

A belief over the count as well as the places. With k sources found (and confirmed), the count
M is k or more: a uniform prior over 1..M_max (``TaskInfo.n_sources``, the most a map of the
task may have) leaves prior weights 1 for every M >= max(k, 1). The evidence for one source
more is the belief's own normaliser: the mean, over the (class, cell) hypotheses of the next
source (uniform prior) and over its log q (log-uniform prior), of each hypothesis's likelihood
of every reading relative to "no further source" (``belief.scores`` leaves out the common
-log(width) of the q range; this module puts it back). A hypothesis no reading constrains
scores 1, one that a zero reading or a stood-on cell rules out next to 0, so the ratio ``f`` is
the share of the prior's mass the swarm has not yet ruled out: the posterior mass left. j more
sources hide in the mass left with evidence ``f**j``; and as the maps' sources are an unordered
set of cells drawn uniformly (``draw_sources``), k found of k + j sources weighs C(k + j, j)
against k of k (any j of the k + j may be the hidden ones), so

    P(a source remains) = sum_{j>=1} C(k+j, j) f**j / (1 + sum_{j>=1} C(k+j, j) f**j),   j up to M_max - k,

and it is 1 before the first find (without C, P(one more) would be k + 1 times too small: the
planner declared early more often than its stop_risk, docs/results.md). A positive reading the
confirmed sources do not explain counts for a further source only through the hypotheses that
explain it: the scores leave it to "elsewhere" at ``log_else`` per reading, and so does the null
(a confirmed source's fitted q or class can leave a residual; a drone standing still reads it
again every step). The planner declares the search complete when it falls below
``BayesConfig.stop_risk``; told the count, it never needs to.
"""

from __future__ import annotations

import math

import numpy as np

from plumetrace.policies.bayes import evidence
from plumetrace.policies.bayes.model import Model
from plumetrace.policies.bayes.state import BayesState


def log_mass_left(m: Model, score: np.ndarray, residual: np.ndarray | None = None) -> np.ndarray:
    """(R,) log f: log of the mean likelihood ratio of one more source over the hypotheses, from
    the main belief's scores (R, n_hyp) (visited cells out). ``residual`` (R,): the log-likelihood
    the scores give the positive readings no confirmed source explains when a hypothesis leaves
    them to "elsewhere"; the null (no further source) leaves them there too, so it is taken out."""
    q_lo, q_hi = m.config.belief.log_q_range
    s = score.astype(np.float64)
    top = s.max(axis=1)
    total = np.log(np.exp(s - top[:, None]).sum(axis=1)) + top
    out = total - np.log(s.shape[1]) - np.log(q_hi - q_lo)
    return out if residual is None else out - residual


def remain_probability(m: Model, st: BayesState, rows: np.ndarray, score: np.ndarray) -> np.ndarray:
    """(R,) P(a source remains unfound) for the rows (see the module docstring)."""
    found = np.maximum(st.history.n_found[rows], 0)
    left = m.n_src - found  # how many more the prior allows
    cfg = m.config.belief
    log_else = np.where(evidence.remaining(m, st.belief, rows) <= 1, cfg.log_else_one, cfg.log_else_many)
    log_f = log_mass_left(m, score, st.belief.n_pos[rows] * log_else)
    p = np.zeros(len(rows))
    for i in range(len(rows)):
        j = np.arange(1, int(left[i]) + 1)
        log_c = np.log([math.comb(int(found[i]) + k, k) for k in j])
        with np.errstate(over="ignore"):
            more = float(np.sum(np.exp(np.minimum(log_c + j * log_f[i], 700.0)))) if len(j) else 0.0
        p[i] = more / (1.0 + more)
    p = np.where(found == 0, 1.0, p)
    return np.where(left <= 0, 0.0, p)
