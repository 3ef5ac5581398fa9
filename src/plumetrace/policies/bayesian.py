"""The Bayesian multi-source planner (``--policy bayes``): source-term estimation that steers the
swarm. Batched over episodes; uses the observation (every agent's reading and cell) and the
found count.

Each joint step, per episode:

1. Belief update (policies.belief): every new reading is first compared with the sources already
   *confirmed*; a reading they explain becomes an upper bound for the others, a reading they
   contradict (a zero where one predicts a clear concentration, a reading well below its
   prediction) drops that confirmation. The rest update per-hypothesis statistics over all
   (class, cell) hypotheses with q = Q/u profiled out.
2. Confirmation (sequential conditioning): when the found count rises (env_state.found, what
   the global reward tells every agent), the find is placed on the agent cell the belief ranks
   highest; its best hypothesis there is confirmed, its field is subtracted from the reading
   history and the belief is rebuilt for the sources that remain. Cells stood on without a find
   hold no unfound source and leave the belief. Untold (env_state None), a visited top cell
   with probability >= ``confirm_prob`` counts as found instead; if every source is confirmed
   and the episode still runs, one was wrong: all are dropped and visited cells are banned.
3. Planning: candidate targets are unvisited cells ranked by log P(source) - ``distance_weight``
   * (moves from the nearest agent). Agents pursue different hypotheses: targets are picked
   greedily, each candidate losing ``overlap_weight`` per reading already explained by a
   picked target, and each target goes to the nearest free agent, which moves one cell
   along its largest coordinate gap. While the belief is broad this sends agents to the cells
   whose readings discriminate; once it is sharp the nearest agent goes straight there. An
   agent without a sure target probes (``_probe``): the nearby cell or candidate whose reading
   would reveal the most of the hidden belief mass per move, keeping its previous goal unless
   another is clearly better (hysteresis).
4. The next source before the first is found: once the best cell is likely
   (``condition_prob``) and the agent sent there is on its way, the other agents plan (step 3)
   on a second belief (``BayesState.shadow``) in which that cell's best hypothesis is taken
   as confirmed: the readings it explains become bounds, the rest is evidence for the next
   source.

Of ``env_state`` only the found set is read (a test checks it): its count, and whether an
episode has ended (the runner keeps stepping finished rows; those rows skip the update). In a
plain Gymnasium / PettingZoo loop the global reward tells the same (``act(..., reward=...)``).
Under UAV faults (``task.faults``, docs/faults.md) it reads ``fault_view``: only current entries
(alive, message of this step) are folded and mark visited cells; a stale entry (radio dropout)
or a failed drone's sentinel (``FAILED_READING``) is unused (NaN in the history: kind 0), so no
evidence is counted twice and the sentinel never contradicts a confirmation. A drone out of
contact is planned from where its last command took it (``classical.reckon``); only live drones
get goals (and chase the best cell); a find goes to a drone that was alive before and after the
step (a drone failing in it finds nothing), at its reported cell or, while its message is lost,
at its reckoned cell (crediting only drones that reported put finds of drones out of contact on
the wrong cell: 98.6 % and 106.6 steps under blackouts instead of 100 % and 54.5). Without
faults the decisions are bit-identical to before (tested). Under ``collision_rule="penalise"``
the reward no longer tells finds exactly: pass ``env_state`` (the runner does).
The per-hypothesis loops are compiled with numba (belief.py, ``_detect_kernel``,
``_systematic_draw``). Measured and left off (docs/bayesian.md): ``route_len`` (routes to the
probe goals through the cells whose readings reveal the most) and ``prune`` (exact zeros drop
hypotheses for good).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numba
import numpy as np

from plumetrace.envs.core import FIND_REWARD, CoreState
from plumetrace.envs.sensors import Z_BOUND, SensorConfig
from plumetrace.errors import check
from plumetrace.policies import belief as B
from plumetrace.policies.base import TaskInfo, fault_view, split_observation
from plumetrace.policies.classical import reckon


@dataclass(frozen=True)
class BayesConfig:
    """Settings of the Bayesian planner."""

    belief: B.BeliefConfig = field(default_factory=B.BeliefConfig)
    """Likelihood constants."""
    confirm_prob: float = 0.5
    """Posterior probability at which a visited top cell counts as a found source."""
    distance_weight: float = 0.6
    """Nats of log-probability one move of distance is worth when ranking targets (issue 6:
    0.3; 0.6 measured 49.7 vs 50.4 mean steps on 300 tuning episodes, benchmarks/README.md)."""
    overlap_weight: float = 6.0
    """Nats a candidate loses per reading already explained by a chosen target."""
    n_candidates: int = 12
    """Candidate cells examined per step for target selection."""
    explore_below: float = 0.05
    """A target less probable than this sends its agent to probe instead (information moves)."""
    probe_distances: tuple[int, ...] = (1, 3, 6)
    """Probe cells: this many cells from an agent along each axis direction."""
    probe_lattice: int = 0
    """> 0: the probe goals also include a global lattice of cells, every this many cells along
    each axis counted back from its last cell, so the far faces (the last downwind plane, for
    wind along an axis) are in it (3 on a 16-cube grid: 216 cells), so a probe can aim
    far when nothing nearby reveals much (0: only the nearby probes, the candidate targets and
    the previous goal). Measured for the realistic sensor (issue 11, seventh session): -5.7 +-
    6.0 mean steps on 1,000 episodes at 2.2x the time per step, so off."""
    probe_samples: int = 1024
    """Hypotheses drawn from the belief to value probe cells. After the first source is found the
    belief over the second is nearly flat over thousands of cells and one probe reveals a few
    tenths of a percent of it: 256 draws left most probes valued at 0 (a random walk). First 500
    suite episodes (N = 2): 1,024 draws 62.9 mean steps, 2,048 draws 61.5 at 1.3x the time."""
    probe_discount: float = 0.95
    """Per-move discount of a probe's value."""
    probe_commitment: float = 1.25
    """An agent's previous probe goal, while still unvisited, counts this much more (hysteresis:
    without it two near-equal goals can make an agent step back and forth for ever)."""
    value_per_move: bool = True
    """Value probe goals by the belief mass they resolve per move (mass / moves); False: mass x
    ``probe_discount`` ** moves (issue 6)."""
    explained_share: float = 0.5
    """A reading of which the confirmed sources predict at least this share is an upper bound
    for the others; below it, its residual is a positive reading for them."""
    reveal_share: float = 0.3
    """A probe reveals a hypothesis where it predicts at least this share of what the
    confirmed sources predict there."""
    condition_prob: float = 0.3
    """When the belief's best cell is this likely and another source remains, the agents not
    heading there plan on the belief over the next source given that cell's best hypothesis,
    so the second source's search starts before the first is found (> 1: never, issue 6)."""
    route_len: int = 0
    """> 0: an agent probing a goal two or more moves away takes, over its next this many moves,
    the shortest route whose readings reveal the most belief mass (0: the largest gap first)."""
    route_beam: int = 8
    """Partial routes kept per move by the route search (``route_len``)."""
    floor_from_sources: bool = True
    """A sensor with a relative floor (the realistic one: 1e-3 of the map's largest
    concentration): once a source is confirmed, zero readings bound the others' q by the floor
    its predicted field implies (that share of its largest concentration in the grid, +
    ``SOURCE_FLOOR_MARGIN``), not by the smallest positive reading, which lies 3.3 nats (median)
    above the floor while the second source is searched (``benchmarks/bayes_floor.py --off``).
    Assumes the confirmed sources make the map's maximum; a stronger remaining source pays the
    sensor's miss penalty for the zeros it breaks (two tracked), not exclusion. Issue 11, eighth
    session: 228.6 -> 207.7 mean steps and 98.4 -> 99.2 % success on 1,000 realistic episodes."""
    own_footprint: bool = True
    """A sensor with a relative floor: a positive reading can only be explained by a hypothesis
    whose own footprint holds the cell, i.e. whose log g there lies within the reach
    ``_footprint_reach`` gives of its own peak in the grid. (The map's maximum is at least a
    source's own peak, the floor is that share of the maximum, and a positive reading lies above
    the floor, so the source that makes a reading reads there at least ~the floor's share of its
    own peak.) Before, a far hypothesis with a large q could explain it. Issue 11, ninth
    session: on the 10,000 realistic episodes 210.1 -> 209.3 mean steps (paired -0.8 +- 1.1, not
    a measurable gain) and 99.56 -> 99.58 % success; kept because the sensor model implies it
    (benchmarks/README.md)."""
    prune: bool = False
    """Paper sensor: drop for good the hypotheses an exact zero reading rules out for every q of
    the prior (``belief.Support``), so that the folds and scores skip them."""
    chunk: int = 256
    """Episodes scored together (bounds temporary memory)."""


@dataclass
class BayesState:
    """Per-episode memory of the planner (rows = episodes)."""

    stats: B.Stats
    visited: np.ndarray  # (E, n_cells) bool: stood on after a move
    banned: np.ndarray  # (E, n_cells) bool: may not be confirmed again
    hist_y: np.ndarray  # (E, cap) float64 readings
    hist_cell: np.ndarray  # (E, cap, 3) int16
    hist_len: np.ndarray  # (E,)
    pos_cell: np.ndarray  # (E, capP, 3) int16: current positive (residual) readings
    pos_logy: np.ndarray  # (E, capP) float32
    n_pos: np.ndarray  # (E,)
    conf_hyp: np.ndarray  # (E, M) int64 confirmed hypotheses, -1 empty
    conf_lq: np.ndarray  # (E, M) float64 their log q
    src_cell: np.ndarray  # (E, M) int64 cells known to hold a found source (found-count feedback), -1 empty
    n_found: np.ndarray  # (E,) sources found so far, as the reward tells (-1: not told)
    pending: np.ndarray  # (E,) finds reported this step, not yet placed on a cell
    probe_goal: np.ndarray  # (E, N, 3) int64 each agent's last probe goal, -1: none
    floor_log: np.ndarray  # (E,) realistic sensor: log of the smallest positive reading
    source_floor: np.ndarray  # (E,) relative floor: log of the floor the confirmed sources imply, +inf: none
    ended: np.ndarray  # (E,) bool
    guess: np.ndarray  # (E, N, 3) int64 faults: the cells planned from last step (dead reckoning)
    last_act: np.ndarray  # (E, N) int64 faults: the actions given last step
    was_alive: np.ndarray  # (E, N) bool faults: alive before this step (so it made a move)
    finder: np.ndarray  # (E, N) bool faults: drones a find of this step may be credited to
    probe_via: np.ndarray  # (E, N, 3) int64 the next cell of this step's route to the probe goal (``route_len``), -1
    last_cell_logp: np.ndarray | None = None  # (E, n_cells) float32, for drawing
    shadow: "BayesState | None" = None  # the belief given the best cell's hypothesis (``condition_prob``)
    support: "B.Support | None" = None  # the hypotheses still possible (``prune``), shared with the shadow


STALE = -2
"""A shadow belief's confirmation slot that never equals a wanted one: rebuild before use."""
SOURCE_FLOOR_MARGIN = 0.5
"""Nats above the floor the confirmed sources imply that a zero reading still allows: a reading
is C (1 + k e) with k <= 0.10, so C reads below the floor for e below -3 at C up to 1 / 0.7 of it
(0.36 nats); the rest covers the error of the confirmed sources' q."""


def _grow(arr: np.ndarray, size: int, fill) -> np.ndarray:
    if arr.shape[1] >= size:
        return arr
    new_cap = max(size, 2 * arr.shape[1])
    out = np.full((arr.shape[0], new_cap) + arr.shape[2:], fill, dtype=arr.dtype)
    out[:, : arr.shape[1]] = arr
    return out


class BayesPolicy:
    """See the module docstring."""

    def __init__(self, task: TaskInfo, rng: np.random.Generator | None = None,
                 config: BayesConfig | None = None, sensor: str | SensorConfig | None = None):
        self.task = task
        self.config = config or BayesConfig()
        if sensor is None:
            sensor = getattr(task, "sensor", "paper")
        self.sensor = SensorConfig.named(sensor) if isinstance(sensor, str) else sensor
        check(isinstance(self.sensor, SensorConfig), f"sensor {sensor!r} must be a model name or a SensorConfig")
        self.soft_zeros = (self.sensor.relative_floor > 0 or self.sensor.detection_floor > 0
                           or self.sensor.miss_probability > 0)
        self.log_violation = (float(np.log(max(self.sensor.miss_probability, 1e-3))) if self.soft_zeros
                              else self.config.belief.log_violation)
        self.lattice = B.PlumeLattice(task.grid_shape, task.cell_size, task.scheme, task.wind_direction)
        self._pruned = self.config.prune and not self.soft_zeros  # only exact zeros rule out for good
        stride = self.config.probe_lattice
        check(isinstance(stride, int) and stride >= 0, f"probe_lattice={stride!r} must be an integer >= 0")
        edge = (np.asarray(task.grid_shape) - 1) % stride if stride > 0 else None
        self._lattice = (None if stride == 0 else
                         self.lattice.coords[(self.lattice.coords % stride == edge).all(axis=1)])
        """The probe lattice's cells (K, 3) (``probe_lattice``), None: none."""
        self.n_src = task.n_sources
        self.n_agents = task.n_agents
        self.record_belief = False
        """When True, episode row 0's belief (P(source at cell), (n_cells,)) is kept every step
        in ``belief_history`` (for `plumetrace simulate`, which draws it)."""
        self.belief_history: list[np.ndarray] = []

    # ---- memory -----------------------------------------------------------------------------
    def initial_state(self, n_envs: int, shadow: bool = True) -> BayesState:
        L, E = self.lattice, n_envs
        shadow = shadow and self.config.condition_prob <= 1 and self.n_src >= 2 and self.n_agents >= 2
        support = B.Support.full(E, L.n_hyp) if self._pruned else None
        sub = self.initial_state(n_envs, shadow=False) if shadow else None
        if sub is not None:
            sub.support = support
        return BayesState(
            shadow=sub, support=support,
            stats=B.Stats.empty(E, L.n_hyp), visited=np.zeros((E, L.n_cells), bool),
            banned=np.zeros((E, L.n_cells), bool), hist_y=np.zeros((E, 64)),
            hist_cell=np.zeros((E, 64, 3), np.int16), hist_len=np.zeros(E, np.int64),
            pos_cell=np.zeros((E, 32, 3), np.int16), pos_logy=np.zeros((E, 32), np.float32),
            n_pos=np.zeros(E, np.int64), conf_hyp=np.full((E, self.n_src), -1, np.int64),
            conf_lq=np.zeros((E, self.n_src)), src_cell=np.full((E, self.n_src), -1, np.int64),
            n_found=np.full(E, -1, np.int64), pending=np.zeros(E, np.int64),
            probe_goal=np.full((E, self.n_agents, 3), -1, np.int64), floor_log=np.full(E, np.inf),
            source_floor=np.full(E, np.inf),
            ended=np.zeros(E, bool), guess=np.zeros((E, self.n_agents, 3), np.int64),
            last_act=np.zeros((E, self.n_agents), np.int64), was_alive=np.ones((E, self.n_agents), bool),
            finder=np.ones((E, self.n_agents), bool),
            probe_via=np.full((E, self.n_agents, 3), -1, np.int64))

    def select_rows(self, state: BayesState, keep: np.ndarray) -> BayesState:
        """The memory of a subset of rows, in order (the runner drops ended episodes)."""
        keep = np.asarray(keep)
        stats = B.Stats(*(getattr(state.stats, f)[keep] for f in state.stats.fields()))
        rows = {f.name: getattr(state, f.name)[keep] for f in fields(state)
                if f.name not in ("stats", "last_cell_logp", "shadow", "support")}
        last = None if state.last_cell_logp is None else state.last_cell_logp[keep]
        support = None if state.support is None else state.support.select(keep)
        shadow = None if state.shadow is None else self.select_rows(state.shadow, keep)
        if shadow is not None:
            shadow.support = support
        return BayesState(stats=stats, last_cell_logp=last, shadow=shadow, support=support, **rows)

    def _reset_rows(self, st: BayesState, rows: np.ndarray) -> None:
        st.stats.reset_rows(rows)
        if st.support is not None:
            st.support.reset_rows(rows)
        st.visited[rows] = False
        st.banned[rows] = False
        st.hist_len[rows] = 0
        st.n_pos[rows] = 0
        st.conf_hyp[rows] = -1
        st.src_cell[rows] = -1
        st.n_found[rows] = -1
        st.pending[rows] = 0
        st.probe_goal[rows] = -1
        st.floor_log[rows] = np.inf
        st.source_floor[rows] = np.inf
        st.ended[rows] = False
        st.was_alive[rows] = True
        st.finder[rows] = True
        if st.shadow is not None:
            self._reset_rows(st.shadow, rows)

    # ---- the protocol -----------------------------------------------------------------------
    def act(self, observation: np.ndarray, state: BayesState, episode_start: np.ndarray,
            env_state: CoreState | None = None, reward: np.ndarray | None = None):
        """Joint actions (E, N) and the new memory. The planner is told how many sources each
        step found either by ``env_state`` (of which it reads the found set only: the evaluation
        runner passes it) or, in a plain Gymnasium / PettingZoo loop, by ``reward``: the global
        reward (E,) of the step that led to ``observation`` (ignored where ``episode_start``).
        Both carry the same information and give the same decisions (tested); with neither it
        guesses finds from its belief (weaker)."""
        readings, cells = split_observation(observation, self.n_agents)
        E = observation.shape[0]
        start = np.asarray(episode_start, dtype=bool)
        if start.any():
            self._reset_rows(state, np.flatnonzero(start))
        faulty = bool(getattr(self.task, "faults", False))
        if faulty:  # docs/faults.md: fold, mark and credit only current entries
            alive, current = fault_view(observation, self.n_agents)
            # plan a drone out of contact from where its last command took it (dead reckoning)
            pos = reckon(cells, current | ~alive | start[:, None], state.guess, state.last_act,
                         np.asarray(self.task.grid_shape))
            readings = np.where(current, readings, np.nan)  # NaN: unused (kind 0), never the sentinel
            # a find of this step: by a drone that made a move in it (alive before and after); a
            # drone out of contact is at its reckoned cell (pos)
            state.finder = np.where(start[:, None], True, alive & state.was_alive)
            state.was_alive = alive.copy()
        else:
            alive = current = None
            pos = cells
        moved = np.flatnonzero(~start)
        if len(moved):
            flat = self.lattice.flat(cells[moved])
            if faulty:
                state.visited[np.repeat(moved, self.n_agents)[current[moved].ravel()],
                              flat.ravel()[current[moved].ravel()]] = True
            else:
                state.visited[np.repeat(moved, self.n_agents), flat.ravel()] = True
        if env_state is not None:
            found = env_state.found.sum(axis=1)
        elif reward is not None:
            found = np.where(start, 0, np.maximum(state.n_found, 0) + finds_in_reward(reward))
        else:
            found = None
        if found is not None:
            state.ended = (found >= self.n_src) & ~start
            told = ~start & (state.n_found >= 0)
            state.pending[told] += np.maximum(found[told] - state.n_found[told], 0)
            state.n_found = np.asarray(found, dtype=np.int64)
        else:
            state.n_found[:] = -1
        rows = np.flatnonzero(~state.ended if alive is None else ~state.ended & alive.any(axis=1))
        actions = np.zeros((E, self.n_agents), dtype=np.int64)
        if len(rows) == 0:
            return actions, state
        self._observe(state, rows, readings[rows], cells[rows])
        if state.shadow is not None:
            self._observe_shadow(state, rows, readings[rows], cells[rows])
        for lo in range(0, len(rows), self.config.chunk):
            part = rows[lo:lo + self.config.chunk]
            actions[part] = self._plan(state, part, pos[part], None if alive is None else alive[part])
        if faulty:
            state.guess = pos.copy()
            state.last_act = actions.copy()
        return actions, state

    # ---- belief update ----------------------------------------------------------------------
    def _observe_shadow(self, st: BayesState, rows, y, cells) -> None:
        """Fold the readings into the shadow belief where another source remains; it reads the
        main history (rows it skips are rebuilt from it when next used)."""
        sh = st.shadow
        sh.hist_y, sh.hist_cell, sh.hist_len = st.hist_y, st.hist_cell, st.hist_len
        sh.floor_log = st.floor_log  # the same fact; a shadow that skipped rows must not lag behind
        sh.support = st.support
        # only rows whose shadow the last plan used; the others are rebuilt when next used
        keep = (self._remaining(st, rows) >= 2) & (sh.conf_hyp[rows] != STALE).all(axis=1)
        sh.conf_hyp[rows[~keep]] = STALE
        if keep.any():
            self._observe(sh, rows[keep], y[keep], cells[keep], record=False)

    def _observe(self, st: BayesState, rows: np.ndarray, y: np.ndarray, cells: np.ndarray,
                 record: bool = True) -> None:
        """Append the readings (R, N) at cells (R, N, 3) (if ``record``) and update the rows'
        beliefs."""
        N = self.n_agents
        if record:
            need = int(st.hist_len[rows].max()) + N
            st.hist_y = _grow(st.hist_y, need, 0.0)
            st.hist_cell = _grow(st.hist_cell, need, 0)
            cols = st.hist_len[rows][:, None] + np.arange(N)
            st.hist_y[rows[:, None], cols] = y
            st.hist_cell[rows[:, None], cols] = cells
            st.hist_len[rows] += N
        rebuild = np.zeros(len(rows), bool)
        if self.soft_zeros:
            pos = np.where(y > 0, y, np.inf).min(axis=1)
            new_floor = np.minimum(st.floor_log[rows], np.log(pos))
            rebuild |= new_floor < st.floor_log[rows] - np.log(10.0)
            st.floor_log[rows] = new_floor
        kinds, values, bad = self._classify(st, rows, y, cells)
        hard = (y <= 0) & (st.support is not None)  # exact zeros rule hypotheses out for good (``prune``)
        rebuild |= bad.any(axis=(1, 2))
        if bad.any():
            self._drop_contradicted(st, rows, y, cells, bad)
        inc = np.flatnonzero(~rebuild)
        for lo in range(0, len(inc), self.config.chunk):  # bounded temporary memory
            part = inc[lo:lo + self.config.chunk]
            for a in range(N):
                self._fold(st, rows[part], kinds[part, a], values[part, a], cells[part, a], hard[part, a])
        for r in rows[rebuild]:
            self._rebuild(st, int(r))

    def _confirmed_log_c(self, st: BayesState, rows: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """(R, N, M) log C of each confirmed source at each agent's cell (-inf when empty)."""
        hyp = st.conf_hyp[rows]  # (R, M)
        have = hyp >= 0
        g = self.lattice.log_g_at(cells[:, :, None, :], np.where(have, hyp, 0)[:, None, :])
        return np.where(have[:, None, :], st.conf_lq[rows][:, None, :] + g, -np.inf)

    def _classify(self, st, rows, y, cells):
        """Per reading: kind 1 positive (value = log residual reading), 2 bound (value = log
        bound), 0 unused; and which confirmed sources it contradicts (R, N, M)."""
        logc = self._confirmed_log_c(st, rows, cells)  # (R, N, M)
        with np.errstate(divide="ignore"):
            logy = np.log(y)
        tot = np.logaddexp.reduce(logc, axis=2) if logc.shape[2] > 1 else logc[:, :, 0]
        kinds = np.zeros(y.shape, np.int8)
        values = np.zeros(y.shape)
        zero = y <= 0
        if self.soft_zeros:
            fl = self._zero_bound(st, rows)[:, None]
            zb = zero & np.isfinite(fl)
            kinds[zb] = 2
            values[zb] = np.broadcast_to(fl, y.shape)[zb]
            bad_zero = np.zeros(logc.shape, bool)
        else:
            kinds[zero] = 2
            values[zero] = B.ZERO_LOG
            bad_zero = zero[:, :, None] & (logc > B.ZERO_LOG + 50)
        pos = ~zero & (logy >= B.MIN_POS_LOG)
        with np.errstate(invalid="ignore", over="ignore"):
            rho = np.exp(np.minimum(tot - logy, 50.0))
        bad_pos = pos[:, :, None] & (logc > logy[:, :, None] + 1.0)
        share = self.config.explained_share
        explained = pos & (rho >= share)
        kinds[explained] = 2
        values[explained] = (logy + np.log(np.maximum(1 - rho, 0) + 0.3))[explained]
        free = pos & (rho < share)
        kinds[free] = 1
        with np.errstate(invalid="ignore"):
            values[free] = (logy + np.log1p(-np.minimum(rho, share)))[free]
        return kinds, values, bad_zero | bad_pos

    def _zero_bound(self, st, rows) -> np.ndarray:
        """(R,) log C that a zero reading bounds (soft zeros; +inf: unknown): the smallest
        positive reading (the floor lies below it) or, tighter, the floor the confirmed sources
        imply (``floor_from_sources``), each with a margin for the noise."""
        return np.minimum(st.floor_log[rows] + 0.3, st.source_floor[rows] + SOURCE_FLOOR_MARGIN)

    def _set_source_floor(self, st, rows) -> None:
        """The floor the rows' confirmed sources imply (``floor_from_sources``, ``confirmed_floor``;
        never below the sensor's absolute floor, the larger of the two applies)."""
        st.source_floor[rows] = np.inf
        if self.sensor.relative_floor > 0 and self.config.floor_from_sources:
            implied = confirmed_floor(self.lattice, st.conf_hyp[rows], st.conf_lq[rows], self.sensor.relative_floor,
                                      self.config.belief.log_q_range[0])
            if self.sensor.detection_floor > 0:
                implied = np.maximum(implied, np.log(self.sensor.detection_floor))
            st.source_floor[rows] = implied

    def _drop_contradicted(self, st, rows, y, cells, bad):
        drop = bad.any(axis=1)  # (R, M)
        r_idx, m_idx = np.nonzero(drop)
        st.conf_hyp[rows[r_idx], m_idx] = -1

    def _fold(self, st: BayesState, rows, kind, value, cells, hard=None) -> None:
        """Fold one reading per row (kind, value, cell) into the stats and positive list; the
        readings ``hard`` (exact zeros) also shrink the support (``prune``)."""
        L = self.lattice
        p = kind == 1
        if p.any():
            pr = rows[p]
            B.fold_positive(L, st.stats, pr, cells[p], value[p], st.support, self._footprint_reach(st, pr, value[p]))
            self._append_pos(st, pr, cells[p], value[p])
        b = kind == 2
        if b.any():
            B.fold_bound(L, st.stats, rows[b], cells[b], value[b], st.support, None if hard is None else hard[b],
                         self.config.belief.log_q_range[0])

    def _footprint_reach(self, st, rows, logy) -> np.ndarray | None:
        """Per positive reading (log residual logy of episode row rows): how far below its own
        peak a hypothesis's log g may lie and still explain it (``own_footprint``); None: no
        such limit. A source q g with own peak q g_max: the floor f = share x maximum >= share x
        q g_max, and the smallest positive reading so far lies above f (``floor_log``). A
        residual y it explains reads q g (1 + k e), so g / g_max >= share (y / f) / (1 + 6 k_max),
        and y / f >= min(1, y / smallest reading). DELTA more covers the rest of the cluster (the
        other sources' share)."""
        share = self.sensor.relative_floor
        if share <= 0 or not self.config.own_footprint:
            return None
        noise = np.log1p(float(Z_BOUND) * self.sensor.noise_high)
        return np.log(share) - noise - B.DELTA + np.minimum(0.0, logy - st.floor_log[rows])

    def _append_pos(self, st, rows, cells, logy) -> None:
        need = int(st.n_pos[rows].max()) + 1
        st.pos_cell = _grow(st.pos_cell, need, 0)
        st.pos_logy = _grow(st.pos_logy, need, 0.0)
        st.pos_cell[rows, st.n_pos[rows]] = cells
        st.pos_logy[rows, st.n_pos[rows]] = logy
        st.n_pos[rows] += 1

    def _rebuild(self, st: BayesState, row: int) -> None:
        """Recompute a row's belief from its whole reading history and its confirmations."""
        rows = np.array([row])
        n = int(st.hist_len[row])
        y = st.hist_y[row, :n].reshape(1, n)
        cells = st.hist_cell[row, :n].astype(np.int64).reshape(1, n, 3)
        for _ in range(self.n_src + 1):
            self._set_source_floor(st, rows)
            kinds, values, bad = self._classify(st, rows, y, cells)
            if not bad.any():
                break
            self._drop_contradicted(st, rows, y, cells, bad)
        kinds, values, cells = kinds[0], values[0], cells[0]
        p, b = kinds == 1, kinds == 2
        hard = (y[0] <= 0)[b] if st.support is not None else None  # exact zeros (``prune``)
        B.build_stats(self.lattice, st.stats, row, cells[p], values[p], cells[b], values[b], st.support, hard,
                      self.config.belief.log_q_range[0],
                      self._footprint_reach(st, np.full(int(p.sum()), row), values[p]))
        st.n_pos[row] = 0
        if p.any():
            k = int(p.sum())
            st.pos_cell = _grow(st.pos_cell, k, 0)
            st.pos_logy = _grow(st.pos_logy, k, 0.0)
            st.pos_cell[row, :k] = cells[p]
            st.pos_logy[row, :k] = values[p]
            st.n_pos[row] = k

    def cell_posterior(self, state: BayesState, rows=None) -> np.ndarray:
        """P(an unconfirmed source sits at cell) (len(rows), n_cells), from the current belief."""
        rows = np.arange(state.visited.shape[0]) if rows is None else np.asarray(rows)
        return np.exp(self._score(state, rows)[2].astype(np.float64))

    # ---- scoring, confirmation, planning ------------------------------------------------------
    def _remaining(self, st, rows) -> np.ndarray:
        return self.n_src - (st.conf_hyp[rows] >= 0).sum(axis=1)

    def _log_else(self, st, rows) -> np.ndarray:
        cfg = self.config.belief
        return np.where(self._remaining(st, rows) <= 1, cfg.log_else_one, cfg.log_else_many)

    def _score(self, st, rows, mask_visited: bool = True):
        """Scores of the next source's hypotheses. Where the found count is told, a visited cell
        holds no unfound source, so its hypotheses are out (``mask_visited``)."""
        cfg = self.config.belief
        score, lq = B.scores(st.stats, rows, st.n_pos[rows], self._log_else(st, rows), cfg, self.log_violation,
                             st.support, miss=self.sensor.miss_probability if self.soft_zeros else 0.0)
        if mask_visited:
            out = st.visited[rows] & (st.n_found[rows] >= 0)[:, None]
            if out.any():
                s3 = score.reshape(len(rows), self.lattice.n_classes, -1)
                np.copyto(s3, B.NEG, where=out[:, None, :])
        cell_logp, best = B.cell_log_marginal(score, self.lattice.n_classes)
        return score, lq, cell_logp, best

    def _confirm(self, st, rows, pos):
        """Sequential conditioning; returns the final scores. Where the found count is told
        (env_state), a reported find is placed on the agent cell the belief ranks highest, and
        a known source whose hypothesis was dropped gets the best one at its cell again. Where
        it is not told, a visited top cell with P >= ``confirm_prob`` counts as found."""
        told = st.n_found[rows] >= 0
        redo = told & ((st.pending[rows] > 0) | ((st.src_cell[rows] >= 0) & (st.conf_hyp[rows] < 0)).any(axis=1))
        if redo.any():
            self._place_finds(st, rows[redo], pos[redo])
        if told.all():
            return self._score(st, rows)
        return self._confirm_untold(st, rows)

    def _place_finds(self, st, rows, pos):
        nc = self.lattice.n_cells
        score, lq, cell_logp, best = self._score(st, rows, mask_visited=False)
        for i, r in enumerate(rows):
            agent_cells = self.lattice.flat(pos[i])
            if not st.finder[r].all():  # faults: only a drone alive before and after the step (it moved)
                agent_cells = agent_cells[st.finder[r]]
            for _ in range(int(st.pending[r])):
                free = np.flatnonzero(st.src_cell[r] < 0)
                fresh = ~np.isin(agent_cells, st.src_cell[r])
                if len(free) == 0 or not fresh.any():
                    break
                c = agent_cells[fresh][cell_logp[i, agent_cells[fresh]].argmax()]
                st.src_cell[r, free[0]] = c
            st.pending[r] = 0
            for slot in np.flatnonzero((st.src_cell[r] >= 0) & (st.conf_hyp[r] < 0)):
                c = st.src_cell[r, slot]
                h = best[i, c] * nc + c
                st.conf_hyp[r, slot] = h
                st.conf_lq[r, slot] = lq[i, h]  # the prior's lower end where it explains nothing
            self._rebuild(st, int(r))

    def _confirm_untold(self, st, rows):
        nc = self.lattice.n_cells
        score, lq, cell_logp, best = self._score(st, rows)
        for _ in range(self.n_src + 1):
            top = cell_logp.argmax(axis=1)
            rr = np.arange(len(rows))
            ok = ((cell_logp[rr, top] >= np.log(self.config.confirm_prob)) & st.visited[rows, top]
                  & ~st.banned[rows, top])
            exhausted = self._remaining(st, rows) <= 0
            if not (ok.any() or exhausted.any()):
                break
            for i in np.flatnonzero(ok | exhausted):
                r = rows[i]
                if exhausted[i]:
                    st.conf_hyp[r] = -1
                    st.banned[r] |= st.visited[r]
                else:
                    h = best[i, top[i]] * nc + top[i]
                    slot = int(np.flatnonzero(st.conf_hyp[r] < 0)[0])
                    st.conf_hyp[r, slot] = h
                    st.conf_lq[r, slot] = lq[i, h]
                self._rebuild(st, int(r))
            score, lq, cell_logp, best = self._score(st, rows)
        return score, lq, cell_logp, best

    def _plan(self, st: BayesState, rows: np.ndarray, pos: np.ndarray, alive: np.ndarray | None = None) -> np.ndarray:
        """Joint actions (R, N) for agents at pos (R, N, 3); with faults only the drones ``alive``
        (R, N) get goals."""
        score, lq, cell_logp, best = self._confirm(st, rows, pos)
        if st.last_cell_logp is not None and st.last_cell_logp.shape[0] == st.visited.shape[0]:
            st.last_cell_logp[rows] = cell_logp
        if self.record_belief and rows[0] == 0:
            self.belief_history.append(np.exp(cell_logp[0].astype(np.float64)))
        avail = np.ones(pos.shape[:2], bool) if alive is None else alive
        if self.config.route_len > 0:
            st.probe_via[rows] = -1
        goal, free, cand = self._goals(st, rows, pos, score, cell_logp, best, avail, probe=False)
        planned = np.zeros(len(rows), bool)
        if st.shadow is not None:
            planned = self._plan_next_source(st, rows, pos, lq, cell_logp, best, goal, free, alive)
        rest = np.flatnonzero(~planned & free.any(axis=1))  # the other rows' free agents probe here
        if len(rest):
            goal[rest] = self._probe(st, rows[rest], pos[rest], free[rest], goal[rest], score[rest], cand[rest],
                                     cell_logp[rest])
        st.probe_goal[rows[~planned]] = np.where(free[:, :, None], goal, -1)[~planned]
        if self.config.route_len > 0:  # a probe goal's route: its next cell
            via = st.probe_via[rows]
            goal = np.where((via >= 0).all(-1, keepdims=True), via, goal)
        return move_towards(pos, goal, np.asarray(self.task.grid_shape))

    def _plan_next_source(self, st, rows, pos, lq, cell_logp, best, goal, free, alive=None) -> np.ndarray:
        """Where the belief's best cell is likely (P >= ``condition_prob``) and another source
        remains, the agent heading there keeps its goal and the others plan on the belief
        over the next source given that cell's best hypothesis (``st.shadow``: the readings it
        explains become bounds), so the search for the second source starts before the first
        is found. Updates goal (R, N, 3) in place; returns the rows (R,) it planned."""
        cfg, L = self.config, self.lattice
        sh = st.shadow
        sh.visited, sh.n_found = st.visited, st.n_found  # the same facts
        sh.support = st.support
        sh.probe_via = st.probe_via  # an agent's route, whichever belief planned it
        rr = np.arange(len(rows))
        top = cell_logp.argmax(axis=1)
        chaser = (~free) & (L.flat(goal) == top[:, None])  # (R, N): the agents sent to the best cell
        others = ~chaser
        if alive is not None:  # faults: the chaser and the others must be alive
            chaser &= alive
            others = alive & ~chaser
        use = ((self._remaining(st, rows) >= 2) & (cell_logp[rr, top] >= np.log(cfg.condition_prob))
               & chaser.any(axis=1) & others.any(axis=1))
        sh.conf_hyp[rows[~use]] = STALE
        if not use.any():
            return use
        i_use = np.flatnonzero(use)
        r_use = rows[i_use]
        want = st.conf_hyp[r_use].copy()
        want_lq = st.conf_lq[r_use].copy()
        tentative = best[i_use, top[i_use]] * L.n_cells + top[i_use]
        slot = (want >= 0).sum(axis=1)
        want[np.arange(len(r_use)), slot] = tentative
        want_lq[np.arange(len(r_use)), slot] = lq[i_use, tentative]
        stale = (sh.conf_hyp[r_use] != want).any(axis=1)
        for k in np.flatnonzero(stale):
            r = int(r_use[k])
            sh.conf_hyp[r], sh.conf_lq[r] = want[k], want_lq[k]
            self._rebuild(sh, r)
        score_s, _, cell_logp_s, best_s = self._score(sh, r_use)
        # the tentative source's own cell is the chaser's, not a next source's
        s3 = score_s.reshape(len(r_use), L.n_classes, -1)
        s3[np.arange(len(r_use)), :, top[i_use]] = B.NEG
        cell_logp_s[np.arange(len(r_use)), top[i_use]] = -np.inf
        sh.probe_goal[r_use] = st.probe_goal[r_use]
        avail = others[i_use]
        goal_s, free_s, _ = self._goals(sh, r_use, pos[i_use], score_s, cell_logp_s, best_s, avail)
        goal[i_use] = np.where(avail[:, :, None], goal_s, goal[i_use])
        st.probe_goal[r_use] = np.where((avail & free_s)[:, :, None], goal_s, -1)
        return use

    def _goals(self, st, rows, pos, score, cell_logp, best, avail, probe: bool = True):
        """Goals (R, N, 3) of the agents ``avail`` (R, N), which of them probe (R, N) (their
        goals are set by ``_probe`` only if ``probe``) and the candidate targets (R, K)."""
        cfg = self.config
        L = self.lattice
        R, N = pos.shape[:2]
        dist = moves_to_cells(pos, L.coords)  # (R, N, cells)
        dist = np.where(avail[:, :, None], dist, np.iinfo(dist.dtype).max)
        key = cell_logp - cfg.distance_weight * dist.min(axis=1).astype(np.float64)
        key = np.where(st.visited[rows], -np.inf, key)
        K = min(max(cfg.n_candidates, N), L.n_cells)
        cand = np.argpartition(-key, K - 1, axis=1)[:, :K]  # (R, K)
        rr = np.arange(R)[:, None]
        ckey = key[rr, cand]
        order = np.argsort(-ckey, axis=1, kind="stable")
        cand, ckey = cand[rr, order], ckey[rr, order]
        hyp = best[rr, cand] * L.n_cells + cand  # (R, K)
        explained = self._explained(st, rows, hyp)  # (R, K, P)
        taken = np.zeros((R, K), bool)
        union = np.zeros(explained.shape[::2], bool)
        targets = np.zeros((R, N), np.int64)
        sure = np.zeros((R, N), bool)
        for j in range(N):
            overlap = (explained & union[:, None, :]).sum(-1)
            adj = np.where(taken, -np.inf, ckey - cfg.overlap_weight * overlap)
            pick = adj.argmax(axis=1)
            taken[np.arange(R), pick] = True
            union |= explained[np.arange(R), pick]
            targets[:, j] = cand[np.arange(R), pick]
            sure[:, j] = (cell_logp[np.arange(R), targets[:, j]] >= np.log(cfg.explore_below)) & \
                (overlap[np.arange(R), pick] == 0)
        goal, free = self._assign(pos, L.coords[targets], sure, avail)
        if probe and free.any():
            rows_f = np.flatnonzero(free.any(axis=1))
            goal[rows_f] = self._probe(st, rows[rows_f], pos[rows_f], free[rows_f], goal[rows_f],
                                       score[rows_f], cand[rows_f], cell_logp[rows_f])
        return goal, free, cand

    def _probe(self, st, rows, pos, free, goal, score, cand, cell_logp) -> np.ndarray:
        """Goals for the free agents: the cell (nearby probes along the axes, or the candidate
        targets) that resolves the most belief mass per move: the probability that its reading
        reveals a source the belief still hides (over hypotheses drawn from the belief) plus
        the probability that a source sits on it."""
        cfg, L = self.config, self.lattice
        R, N = pos.shape[:2]
        grid = np.asarray(self.task.grid_shape)
        dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
        offs = np.concatenate([dirs * d for d in cfg.probe_distances])  # (D, 3)
        near = np.clip(pos[:, :, None, :] + offs[None, None], 0, grid - 1)  # (R, N, D0, 3)
        prev = st.probe_goal[rows]  # (R, N, 3), -1: none
        prev = np.where((prev < 0).any(-1, keepdims=True), pos, prev)[:, :, None, :]
        own = np.concatenate([near, prev], axis=2)  # (R, N, D0 + 1, 3): each agent's own goals
        shared = L.coords[cand]  # (R, K, 3): goals every agent weighs (the candidate targets, the lattice)
        if self._lattice is not None:  # far goals too
            shared = np.concatenate([shared, np.broadcast_to(self._lattice, (R,) + self._lattice.shape)], axis=1)
        D0, K = near.shape[2], shared.shape[1]
        # an agent's goals in order: its nearby probes, the shared goals, its last goal
        probes = np.concatenate([near, np.broadcast_to(shared[:, None], (R, N, K, 3)), prev], axis=2)  # (R, N, D, 3)
        hyp = self._draw(score, cfg.probe_samples)  # (R, S)
        # the detection of the shared goals once per row, not once per agent
        det_own = self._detect(st, rows, own.reshape(R, N * (D0 + 1), 3), hyp).reshape(R, N, D0 + 1, -1)
        det_shared = self._detect(st, rows, shared, hyp)  # (R, K, S)
        dist = np.abs(probes - pos[:, :, None, :]).sum(-1)  # (R, N, D)
        seen = np.zeros((R, hyp.shape[1]), np.float32)
        out = goal.copy()
        rr = np.arange(R)
        on_cell = np.exp(cell_logp[rr[:, None, None], L.flat(probes)])  # (R, N, D)
        taken = np.zeros((R, L.n_cells), bool)
        if cfg.route_len > 0:
            routes = _Routes(self, st, rows, pos, hyp, cell_logp)
        for a in range(N):
            flat_a = L.flat(probes[:, a])
            unseen = (1 - seen)[:, None, :]
            m_own, m_shared = (det_own[:, a] * unseen).mean(-1), (det_shared * unseen).mean(-1)
            mass = (np.concatenate([m_own[:, :D0], m_shared, m_own[:, D0:]], axis=1)
                    + np.where(taken[rr[:, None], flat_a], 0.0, on_cell[:, a]))
            val = self._goal_value(mass, dist[:, a])
            val[:, -1] *= cfg.probe_commitment  # hysteresis: no flip-flopping between near-equal goals
            fresh = ~st.visited[rows[:, None], flat_a]
            val = np.where((dist[:, a] > 0) & fresh, val, -1.0)
            pick = val.argmax(axis=1)
            use = free[:, a]
            out[use, a] = probes[rr, a, pick][use]
            if cfg.route_len > 0:  # the shortest route to the goal that reveals the most on the way
                far = use & (dist[rr, a, pick] >= 2)
                if far.any():
                    via, unseen = routes.route(a, far, out[:, a], seen, taken)
                    st.probe_via[rows[far], a] = via
                    seen[far] = 1 - unseen
            in_shared = (pick >= D0) & (pick < D0 + K)
            det_pick = np.where(in_shared[:, None], det_shared[rr, np.clip(pick - D0, 0, K - 1)],
                                det_own[rr, a, np.where(pick < D0, pick, D0)])
            seen = np.where(use[:, None], np.maximum(seen, det_pick), seen)
            taken[rr[use], flat_a[rr, pick][use]] = True
        return out

    def _goal_value(self, mass: np.ndarray, moves: np.ndarray) -> np.ndarray:
        """A probe goal's value from the belief mass its reading resolves and its distance."""
        if self.config.value_per_move:
            return mass / np.maximum(moves, 1)
        return mass * self.config.probe_discount ** moves

    def _draw(self, score, n_samples: int) -> np.ndarray:
        """(R, S) hypotheses drawn from the belief by systematic resampling (deterministic)."""
        out = np.empty((score.shape[0], n_samples), np.int64)
        _systematic_draw(score, out)
        return out

    def _detect(self, st, rows, cells, hyp) -> np.ndarray:
        """(R, C, S) float32: whether a reading at each cell (R, C, 3) would reveal each drawn
        hypothesis (R, S): its predicted concentration exceeds 0.3 of what the confirmed sources
        predict there (and the floor). A hypothesis that explains no reading yet has q free
        under its bounds: the share of that range that would be seen. (float32, in place: this
        is the planner's hottest loop.)"""
        cfg, L = self.config, self.lattice
        f32 = np.float32
        q_lo, q_hi = cfg.belief.log_q_range
        st_ = st.stats
        lo = st_.lo[rows[:, None], hyp]
        n = st_.n[rows[:, None], hyp]
        with np.errstate(invalid="ignore"):
            lq = lo + st_.a1[rows[:, None], hyp] / np.maximum(n, 1)
        known = B.explains(n, lq, cfg.belief)
        lq = np.where(known, lq, 0).astype(f32)
        with np.errstate(invalid="ignore"):
            upper = np.minimum(np.minimum(np.where(np.isfinite(lo), lo - B.DELTA, q_hi),
                                          -st_.zb1[rows[:, None], hyp]), q_hi).astype(f32)
        inv_width = (1.0 / np.maximum(upper - f32(q_lo), f32(1e-3))).astype(f32)
        logc = self._confirmed_log_c(st, rows, cells)  # (R, C, M)
        tot = np.logaddexp.reduce(logc, axis=2) if logc.shape[2] > 1 else logc[:, :, 0]
        thr = np.maximum(tot + np.log(cfg.reveal_share), B.ZERO_LOG)
        if self.soft_zeros:
            floor = np.minimum(st.floor_log[rows], st.source_floor[rows])
            thr = np.maximum(thr, np.where(np.isfinite(floor), floor, -50.0)[:, None])
        out = np.empty(cells.shape[:2] + hyp.shape[1:], f32)
        _detect_kernel(L.table, L.base(cells), L.offsets[hyp], thr.astype(f32), known, lq, upper, inv_width, out)
        return out

    def _explained(self, st, rows, hyp) -> np.ndarray:
        """(R, K, P) whether each candidate hypothesis explains each current positive reading."""
        P = max(int(st.n_pos[rows].max()), 1)
        cells = st.pos_cell[rows, :P].astype(np.int64)  # (R, P, 3)
        logy = st.pos_logy[rows, :P]
        g = self.lattice.log_g_at(cells[:, None, :, :], hyp[:, :, None])  # (R, K, P)
        lo = st.stats.lo[rows[:, None], hyp]  # (R, K)
        valid = np.arange(P)[None, :] < st.n_pos[rows][:, None]
        with np.errstate(invalid="ignore"):
            return (logy[:, None, :] - g <= lo[:, :, None] + B.DELTA) & valid[:, None, :]

    def _assign(self, pos: np.ndarray, targets: np.ndarray, sure: np.ndarray, avail: np.ndarray):
        """Sure targets in priority order go to the nearest free agent of ``avail`` (R, N);
        returns goals (R, N, 3) and which of them are left free (they probe; their goal is
        their unsure target)."""
        R, N = pos.shape[:2]
        free = avail.copy()
        goal = targets.copy()
        rr = np.arange(R)
        for j in range(N):
            d = np.abs(pos - targets[:, j:j + 1, :]).sum(-1)
            d = np.where(free, d, np.iinfo(np.int64).max)
            agent = d.argmin(axis=1)
            s = sure[:, j] & free.any(axis=1)
            goal[rr[s], agent[s]] = targets[s, j]
            free[rr[s], agent[s]] = False
        # agents without a sure target keep the remaining targets in order (used if no probe)
        return goal, free


class _Routes:
    """Shortest routes to the probe goals (``route_len``): among the monotone move sequences
    from an agent towards its goal, the first ``route_len`` moves whose readings reveal the most
    (``_best_route``); the detection of the drawn hypotheses is computed on the cells of the
    box between agent and goal within that many moves only."""

    def __init__(self, policy, st, rows, pos, hyp, cell_logp):
        self.policy, self.st, self.rows, self.pos, self.hyp, self.cell_logp = policy, st, rows, pos, hyp, cell_logp
        self.offs, self.lookup = _octant(policy.config.route_len)

    def route(self, a, far, goal, seen, taken):
        """The next cell (F, 3) of agent a's route to its goal (R, 3) in the rows ``far`` (F of
        them), and the drawn hypotheses' unseen weight after its first moves (F, S)."""
        policy, L = self.policy, self.policy.lattice
        i = np.flatnonzero(far)
        p = self.pos[i, a]
        gap = goal[i] - p
        cells = p[:, None, :] + self.offs[None] * np.sign(gap)[:, None, :]  # (F, C, 3)
        inside = (self.offs[None] <= np.abs(gap)[:, None, :]).all(-1)  # between agent and goal
        cells = np.clip(cells, 0, np.asarray(policy.task.grid_shape) - 1)  # (the others are never used)
        det = policy._detect(self.st, self.rows[i], cells, self.hyp[i])
        flat = L.flat(cells)
        on = np.exp(self.cell_logp[i[:, None], flat].astype(np.float64))
        out_cell = self.st.visited[self.rows[i][:, None], flat] | ~inside | taken[i[:, None], flat]
        on = np.where(out_cell, 0.0, on).astype(np.float32)
        unseen = (1 - seen[i]).astype(np.float32)
        first = np.full(len(i), -1, np.int64)
        after = unseen.copy()
        _best_route(det, on, unseen, self.offs, self.lookup, inside, self.policy.config.route_beam, first, after)
        via = cells[np.arange(len(i)), np.maximum(first, 0)]
        return np.where((first >= 0)[:, None], via, -1), after


def _octant(radius: int):
    """Offsets (C, 3) >= 0 within ``radius`` moves (the origin first) and a lookup
    (r+1)^3 -> index."""
    r = np.arange(radius + 1)
    o = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)
    o = o[o.sum(-1) <= radius]
    o = o[np.argsort(o.sum(-1), kind="stable")]
    lookup = np.full((radius + 1,) * 3, -1, np.int64)
    lookup[o[:, 0], o[:, 1], o[:, 2]] = np.arange(len(o))
    return o.astype(np.int64), lookup


@numba.njit(cache=True, nogil=True)
def _best_route(det, on_cell, unseen, offs, lookup, inside, beam, out_first, out_unseen):
    """Per row r: beam search (``beam`` kept per move) over the monotone move sequences from the
    origin (offsets offs >= 0 on the agent-to-goal axes, index lookup; only cells ``inside``
    the box) of up to lookup.shape[0] - 1 moves. A sequence's value is
    sum_k mean_s(max(det[c_k, s] - (1 - u_s), 0)) (u_s: the share of drawn hypothesis s not yet
    revealed, min(u_s, 1 - det[c, s]) after each cell: a reading reveals an upper interval of a
    hypothesis's q, so the union over readings is the largest) plus on_cell of its cells.
    Writes the first cell (index) of the most valuable of the longest sequences and the unseen
    weight after it."""
    n_rows, n_cells, S = det.shape
    depth = lookup.shape[0] - 1
    inv_s = 1.0 / S
    for r in range(n_rows):
        u = np.empty((beam, S), np.float32)
        val = np.zeros(beam)
        last = np.zeros(beam, np.int64)  # the origin is index 0
        first = np.full(beam, -1, np.int64)
        u[0] = unseen[r]
        nb = 1
        cval = np.empty(beam * 3)
        cpar = np.empty(beam * 3, np.int64)
        ccell = np.empty(beam * 3, np.int64)
        nu = np.empty((beam, S), np.float32)
        nval, nlast, nfirst = np.empty(beam), np.empty(beam, np.int64), np.empty(beam, np.int64)
        out_unseen[r] = unseen[r]
        for k in range(depth):
            m = 0
            for b in range(nb):
                for d in range(3):  # x, y, z: one step further along that axis
                    x, y, z = offs[last[b], 0], offs[last[b], 1], offs[last[b], 2]
                    if d == 0:
                        x += 1
                    elif d == 1:
                        y += 1
                    else:
                        z += 1
                    if x + y + z > depth:
                        continue
                    c = lookup[x, y, z]
                    if c < 0 or not inside[r, c]:
                        continue
                    g = 0.0
                    for s in range(S):
                        g += max(det[r, c, s] + u[b, s] - 1.0, 0.0)
                    cval[m] = val[b] + g * inv_s + on_cell[r, c]
                    cpar[m] = b
                    ccell[m] = c
                    m += 1
            if m == 0:
                break
            order = np.argsort(-cval[:m], kind="mergesort")
            keep = min(beam, m)
            for i in range(keep):
                j = order[i]
                b, c = cpar[j], ccell[j]
                for s in range(S):
                    nu[i, s] = min(u[b, s], 1.0 - det[r, c, s])
                nval[i], nlast[i] = cval[j], c
                nfirst[i] = c if k == 0 else first[b]
            nb = keep
            u[:nb] = nu[:nb]
            val[:nb], last[:nb], first[:nb] = nval[:nb], nlast[:nb], nfirst[:nb]
            out_first[r] = first[0]
            out_unseen[r] = u[0]


@numba.njit(cache=True, nogil=True)
def _detect_kernel(table, base, offsets, thr, known, lq, upper, inv_width, out):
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
def _systematic_draw(score, out):
    """out[r, k]: the first hypothesis whose cumulative weight exp(score) reaches the share
    (k + 1/2) / S of row r's total (the inverse CDF at evenly spaced points)."""
    n_rows, n_hyp = score.shape
    n_samples = out.shape[1]
    neg = B.NEG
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


def confirmed_floor(lattice: B.PlumeLattice, hyp: np.ndarray, lq: np.ndarray, relative_floor: float,
                    q_min: float) -> np.ndarray:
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


def moves_to_cells(pos: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """Moves (..., N, C) int16 from agents at pos (..., N, 3) to cells coords (C, 3), one axis
    at a time (no (..., N, C, 3) temporary)."""
    p, c = pos.astype(np.int16), coords.T.astype(np.int16)
    return sum(np.abs(p[..., k, None] - c[k]) for k in range(3))


def finds_in_reward(reward: np.ndarray) -> np.ndarray:
    """Sources found in a step, from its global reward (``FIND_REWARD`` per new find, otherwise
    ``STEP_PENALTY``, or 0 under the paper-literal rule)."""
    return np.maximum(np.rint(np.asarray(reward, dtype=np.float64) / FIND_REWARD), 0).astype(np.int64)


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
