"""The Bayesian multi-source planner (``--policy bayes``): source-term estimation that steers the
swarm. Batched over episodes; uses the observation (every agent's reading and cell) and the
found count.

Each joint step, per episode:

1. Belief update (``evidence``): the new readings are folded into the belief over every
   (class, cell) hypothesis with q = Q/u profiled out, given the sources already confirmed.
2. Confirmation (``confirm``): a rise of the found count places a find on the best-ranked agent
   cell and conditions the belief on it; cells stood on without a find hold no unfound source.
3. Planning (``goals``): agents pursue different candidate targets; an agent without a sure one
   probes where a reading reveals the most hidden belief mass per move.
4. The next source before the first is found: once the best cell is likely
   (``condition_prob``) and the agent sent there is on its way, the other agents plan on a
   second belief (``BayesState.shadow``) in which that cell's best hypothesis is taken as
   confirmed, so they search for the next source meanwhile.

5. The count (``count``): told, the episode ends at the last find. In the declare task
   (``TaskInfo.declare``, docs/hidden-count.md) the planner keeps a belief over the count too:
   P(a source remains) from the belief's mass left, and the swarm declares (action 6) once it
   falls below ``stop_risk``.

Of ``env_state`` only the found set is read (a test checks it): its count, and whether an
episode has ended (in the declare task: only its rises, never the padding slots a map with
fewer sources than slots starts with). In a plain Gymnasium / PettingZoo loop the global reward tells the same
(``act(..., reward=...)``). Under UAV faults (docs/faults.md) only current entries (alive, message
of this step) are folded and mark visited cells: a stale entry or a failed drone's sentinel is
unused (NaN in the history), so no evidence counts twice. A drone out of contact is planned from
where its last command took it (``classical.reckon``); only live drones get goals; a find goes
to a drone alive before and after the step, at its reported or reckoned cell. Under
``collision_rule="penalise"`` the reward no longer tells finds exactly: pass ``env_state``.
"""

from __future__ import annotations

import numpy as np

from plumetrace.envs.core import CoreState
from plumetrace.envs.declare import DECLARE
from plumetrace.envs.sensors import SensorConfig
from plumetrace.policies.base import Selectable, TaskInfo, fault_view, split_observation
from plumetrace.policies.bayes import confirm, count, evidence, goals
from plumetrace.policies.bayes.config import NEG, STALE, BayesConfig
from plumetrace.policies.bayes.model import Model
from plumetrace.policies.bayes.state import BayesState, Belief, Finds, History, Swarm
from plumetrace.policies.classical import reckon


class BayesPolicy(Selectable):
    """See the module docstring."""

    def __init__(
        self,
        task: TaskInfo,
        rng: np.random.Generator | None = None,
        config: BayesConfig | None = None,
        sensor: str | SensorConfig | None = None,
    ):
        self.task = task
        self.config = config or BayesConfig()
        self.model = Model.from_task(task, self.config, sensor)
        self.sensor = self.model.sensor
        """The model's sensor and lattice, at hand for the tools that inspect a planner."""
        self.lattice = self.model.lattice
        self.record_belief = False
        """When True, episode row 0's belief (P(source at cell), (n_cells,)) is kept every step
        in ``belief_history`` (for `plumetrace simulate`, which draws it)."""
        self.belief_history: list[np.ndarray] = []
        self.hidden = bool(getattr(task, "declare", False))
        """Whether the count is hidden (the declare task): the planner then declares the end."""

    # ---- memory -----------------------------------------------------------------------------
    def initial_state(self, n_envs: int) -> BayesState:
        m, L = self.model, self.model.lattice
        sizes = {"n_hyp": L.n_hyp, "n_cells": L.n_cells, "n_src": m.n_src, "n_agents": m.n_agents}
        next_source = self.config.condition_prob <= 1 and m.n_src >= 2 and m.n_agents >= 2
        return BayesState(
            history=History.empty(n_envs, **sizes),
            belief=Belief.empty(n_envs, **sizes),
            finds=Finds.empty(n_envs, **sizes),
            swarm=Swarm.empty(n_envs, **sizes),
            shadow=Belief.empty(n_envs, **sizes) if next_source else None,
        )

    def cell_posterior(self, state: BayesState, rows=None, belief: Belief | None = None) -> np.ndarray:
        """P(an unconfirmed source sits at cell) (len(rows), n_cells), from the current belief
        (or ``belief``, e.g. ``state.shadow``)."""
        rows = np.arange(state.visited.shape[0]) if rows is None else np.asarray(rows)
        bel = state.belief if belief is None else belief
        return np.exp(evidence.score(self.model, bel, state.history, rows)[2].astype(np.float64))

    # ---- the protocol -----------------------------------------------------------------------
    def act(
        self,
        observation: np.ndarray,
        state: BayesState,
        episode_start: np.ndarray,
        env_state: CoreState | None = None,
        reward: np.ndarray | None = None,
    ):
        """Joint actions (E, N) and the new memory. The planner is told how many sources each
        step found either by ``env_state`` (of which it reads the found set only: the evaluation
        runner passes it) or, in a plain Gymnasium / PettingZoo loop, by ``reward``: the global
        reward (E,) of the step that led to ``observation`` (ignored where ``episode_start``).
        Both carry the same information and give the same decisions (tested); with neither it
        guesses finds from its belief (weaker)."""
        n_agents = self.model.n_agents
        readings, cells = split_observation(observation, n_agents)
        start = np.asarray(episode_start, dtype=bool)
        if start.any():
            state.reset_rows(np.flatnonzero(start))
        readings, pos, alive, current = self._fault_view(observation, state, readings, cells, start)
        self._mark_visited(state, cells, start, current)
        confirm.take_found_count(state, self.model.n_src, start, env_state, reward, hidden=self.hidden)
        planning = ~state.ended if alive is None else ~state.ended & alive.any(axis=1)
        rows = np.flatnonzero(planning)
        actions = np.zeros((observation.shape[0], n_agents), dtype=np.int64)
        if self.hidden:  # every slot found: nothing can remain
            actions[state.ended] = DECLARE
        if len(rows) == 0:
            return actions, state
        self._observe(state, rows, readings[rows], cells[rows])
        for lo in range(0, len(rows), self.config.chunk):
            part = rows[lo : lo + self.config.chunk]
            actions[part] = self._plan(state, part, pos[part], None if alive is None else alive[part])
        if self.model.faults:
            state.swarm.guess = pos.copy()
            state.swarm.last_act = actions.copy()
        return actions, state

    def _fault_view(self, observation, state: BayesState, readings, cells, start):
        """(readings, cells to plan from, alive, current); without faults alive and current are
        None. With faults, only current entries are read (NaN: unused, never the sentinel), a
        drone out of contact is planned from its reckoned cell, and a find of this step can only
        be a drone's that made a move in it (alive before and after)."""
        if not self.model.faults:
            return readings, cells, None, None
        swarm = state.swarm
        alive, current = fault_view(observation, self.model.n_agents)
        pos = reckon(cells, current | ~alive | start[:, None], swarm.guess, swarm.last_act, self.model.grid)
        swarm.finder = np.where(start[:, None], True, alive & swarm.was_alive)
        swarm.was_alive = alive.copy()
        return np.where(current, readings, np.nan), pos, alive, current

    def _mark_visited(self, state: BayesState, cells, start, current) -> None:
        """Mark the cells stood on after a move (with faults, only current entries)."""
        moved = np.flatnonzero(~start)
        if len(moved) == 0:
            return
        agent_rows = np.repeat(moved, self.model.n_agents)
        flat = self.model.lattice.flat(cells[moved]).ravel()
        if current is not None:
            ok = current[moved].ravel()
            agent_rows, flat = agent_rows[ok], flat[ok]
        state.history.visited[agent_rows, flat] = True

    def _observe(self, state: BayesState, rows, y, cells) -> None:
        """Fold the readings into the main belief and, where another source remains and its last
        plan used it, into the next-source belief (the others are rebuilt when next used)."""
        evidence.observe(self.model, state.belief, state.history, rows, y, cells)
        sh = state.shadow
        if sh is None:
            return
        keep = (evidence.remaining(self.model, state.belief, rows) >= 2) & (sh.conf_hyp[rows] != STALE).all(axis=1)
        sh.conf_hyp[rows[~keep]] = STALE
        if keep.any():
            evidence.observe(self.model, sh, state.history, rows[keep], y[keep], cells[keep], record=False)

    # ---- planning ---------------------------------------------------------------------------
    def _plan(self, st: BayesState, rows: np.ndarray, pos: np.ndarray, alive: np.ndarray | None = None) -> np.ndarray:
        """Joint actions (R, N) for agents at pos (R, N, 3); with faults only the drones ``alive``
        (R, N) get goals."""
        m = self.model
        score, lq, cell_logp, best = confirm.confirm(m, st, rows, pos)
        stop = np.zeros(len(rows), bool)
        if self.hidden:
            st.finds.p_remain[rows] = count.remain_probability(m, st, rows, score)
            stop = st.finds.p_remain[rows] < self.config.stop_risk
        if self.record_belief and rows[0] == 0:
            self.belief_history.append(np.exp(cell_logp[0].astype(np.float64)))
        avail = np.ones(pos.shape[:2], bool) if alive is None else alive
        probe_goal = st.swarm.probe_goal
        goal, free, cand = goals.plan_goals(
            m, st.belief, st.history, probe_goal, rows, pos, score, cell_logp, best, avail, probe=False
        )
        planned = np.zeros(len(rows), bool)
        if st.shadow is not None:
            planned = self._plan_next_source(st, rows, pos, lq, cell_logp, best, goal, free, alive)
        rest = np.flatnonzero(~planned & free.any(axis=1))  # the other rows' free agents probe here
        if len(rest):
            goal[rest] = goals.probe_goals(
                m,
                st.belief,
                st.history,
                probe_goal,
                rows[rest],
                pos[rest],
                free[rest],
                goal[rest],
                score[rest],
                cand[rest],
                cell_logp[rest],
            )
        probe_goal[rows[~planned]] = np.where(free[:, :, None], goal, -1)[~planned]
        return np.where(stop[:, None], DECLARE, goals.move_towards(pos, goal, m.grid))

    def _plan_next_source(self, st: BayesState, rows, pos, lq, cell_logp, best, goal, free, alive=None):
        """Where the belief's best cell is likely (P >= ``condition_prob``) and another source
        remains, the agent heading there keeps its goal and the others plan on the belief
        over the next source given that cell's best hypothesis (``st.shadow``: the readings it
        explains become bounds). Updates goal (R, N, 3) in place; returns the rows (R,) it
        planned."""
        m, sh = self.model, st.shadow
        L = m.lattice
        rr = np.arange(len(rows))
        top = cell_logp.argmax(axis=1)
        chaser = (~free) & (L.flat(goal) == top[:, None])  # (R, N): the agents sent to the best cell
        others = ~chaser
        if alive is not None:  # faults: the chaser and the others must be alive
            chaser &= alive
            others = alive & ~chaser
        use = (
            (evidence.remaining(m, st.belief, rows) >= 2)
            & (cell_logp[rr, top] >= np.log(m.config.condition_prob))
            & chaser.any(axis=1)
            & others.any(axis=1)
        )
        sh.conf_hyp[rows[~use]] = STALE
        if not use.any():
            return use
        i_use = np.flatnonzero(use)
        r_use = rows[i_use]
        self._condition_on(st, r_use, best[i_use, top[i_use]] * L.n_cells + top[i_use], lq[i_use])
        score_s, _, cell_logp_s, best_s = evidence.score(m, sh, st.history, r_use)
        # the tentative source's own cell is the chaser's, not a next source's
        s3 = score_s.reshape(len(r_use), L.n_classes, -1)
        s3[np.arange(len(r_use)), :, top[i_use]] = NEG
        cell_logp_s[np.arange(len(r_use)), top[i_use]] = -np.inf
        avail = others[i_use]
        goal_s, free_s, _ = goals.plan_goals(
            m, sh, st.history, st.swarm.probe_goal, r_use, pos[i_use], score_s, cell_logp_s, best_s, avail
        )
        goal[i_use] = np.where(avail[:, :, None], goal_s, goal[i_use])
        st.swarm.probe_goal[r_use] = np.where((avail & free_s)[:, :, None], goal_s, -1)
        return use

    def _condition_on(self, st: BayesState, rows, tentative, lq) -> None:
        """Make the next-source belief of the rows the main one's confirmations plus the
        hypotheses ``tentative`` (R,) (log q from lq (R, n_hyp)); rebuild the rows it changes."""
        sh = st.shadow
        want = st.belief.conf_hyp[rows].copy()
        want_lq = st.belief.conf_lq[rows].copy()
        slot = (want >= 0).sum(axis=1)
        k = np.arange(len(rows))
        want[k, slot] = tentative
        want_lq[k, slot] = lq[k, tentative]
        for i in np.flatnonzero((sh.conf_hyp[rows] != want).any(axis=1)):
            r = int(rows[i])
            sh.conf_hyp[r], sh.conf_lq[r] = want[i], want_lq[i]
            evidence.rebuild_row(self.model, sh, st.history, r)
