"""Run a policy over a suite, batched through PlumeCore, and collect per-episode results.

    suite = load_suite("suite.json"); dataset = default_dataset()
    policy = make_suite_policy("greedy", suite, dataset)
    results = run_suite(policy, suite, dataset)          # EpisodeResults
    summarize(results)                                    # evaluation.metrics

Episodes are run in batches of ``batch_size`` through one core holding every map of the
dataset (so the core's map index is the dataset map id). All episodes of a batch start
together; the policy acts for every row each step and rows whose episode has ended are masked
(their results are frozen at the step they ended; the batch stops when all have ended or at
the suite's cap; the policy's ``select_rows`` lets the runner drop ended rows). The runner
replaces the core's readings with ``episode_readings``, whose noise is keyed by each episode's
suite seed, so an episode's readings do not depend on the batch it ran in (see
evaluation.noise); the core's own draws come from a throwaway Generator. With faults, the suite's
failure steps are given to the core and the radio dropouts are keyed draws too
(``episode_dropouts``), so every policy meets the same faults.

Batch layout (batch_size, workers): a deterministic policy gives the same results for any layout
(tested). A policy that declares ``rows_first_rng = True`` (the random walk) has its ``rng`` replaced,
for each batch, by per-episode keyed draws (``EpisodeRandom``, salted once per run from its own
generator), so it too gives the same results for any layout (tested). Other policies that draw
random numbers, and learned policies whose network arithmetic can differ in the last bits between
batch sizes (which can flip a near-tie of Q-values), may still depend on the layout; every result
therefore records it (``EpisodeResults.layout``, and the result file's ``layout``), and
``plumetrace evaluate --workers`` does not change the batch size.
"""

from __future__ import annotations

import time
from contextlib import closing
from dataclasses import dataclass, field, fields

import numpy as np

from plumetrace.envs.core import CoreState, EnvConfig, PlumeCore
from plumetrace.envs.faults import collision_pairs
from plumetrace.envs.moving import episode_puff_rngs
from plumetrace.envs.sensors import SensorConfig
from plumetrace.errors import check
from plumetrace.evaluation.noise import EpisodeNoise, EpisodeRandom, episode_dropouts, episode_readings, noise_levels
from plumetrace.evaluation.suite import Suite
from plumetrace.physics.puffs import PuffState, puff_select
from plumetrace.policies.base import Policy, TaskInfo
from plumetrace.policies.oracle import oracle_steps
from plumetrace.progress import progress_bar
from plumetrace.scenarios.dataset import MapDataset
from plumetrace.seeding import Streams

DEFAULT_BATCH = 2000
OUTCOMES = (
    ("success", bool, False),
    ("steps", np.int64, "max_steps"),
    ("reward", np.float64, 0.0),
    ("found", np.int64, 0),
    ("visited_share", np.float64, 0.0),
    ("collisions", np.int64, 0),
    ("moves", np.int64, 0),
    ("alive", np.int64, "n_agents"),
)
"""The per-episode outcome arrays of EpisodeResults that the batches fill: name, dtype and the
value a batch starts each episode from (a name: that setting of the suite)."""
DECLARE_OUTCOMES = (("declared", bool, False),)
"""The declare task's outcome (kept only for its suites)."""


@dataclass
class EpisodeResults:
    """Per-episode outcome of one policy on one suite (arrays of length n_episodes)."""

    policy: str
    """Name the policy was evaluated under."""
    suite: str
    """Fingerprint of the suite (Suite.fingerprint())."""
    n_agents: int
    """Drones N."""
    n_sources: int
    """Sources M per map."""
    n_cells: int
    """Cells of the grid."""
    max_steps: int
    """The suite's step cap."""
    map_ids: np.ndarray
    """Dataset map id of each episode."""
    success: np.ndarray
    """Whether every source was found before the cap, bool."""
    steps: np.ndarray
    """Joint steps taken (the cap for failures), int64."""
    reward: np.ndarray
    """Return: sum of the global rewards, float64."""
    found: np.ndarray
    """Sources found, int64."""
    visited_share: np.ndarray
    """Share of the grid's cells visited by any agent (start cells included)."""
    oracle_steps: np.ndarray
    """The oracle's fewest joint steps for the same episode (the lower bound)."""
    wall_s: float
    """Wall-clock seconds the evaluation took."""
    paths: list | None = field(default=None)
    """When recorded: per episode an array (steps + 1, N, 3) of the agents' cells."""
    layout: dict = field(default_factory=dict)
    """How the episodes were batched: batch_size, workers, and keyed_policy_draws (whether the
    policy's own draws were keyed per episode, see the module docstring)."""
    collisions: np.ndarray | None = None
    """Colliding drone pairs summed over the episode's steps (envs.faults.collision_pairs), int64."""
    moves: np.ndarray | None = None
    """Moves (cell changes) of all drones together: the energy spent, int64."""
    alive: np.ndarray | None = None
    """Drones still flying when the episode ended, int64 (N without faults)."""
    declared: np.ndarray | None = None
    """Declare task (the hidden count): whether the swarm declared the search complete, bool;
    None for the paper's task. ``success`` is then every source found and declared."""
    source_counts: np.ndarray | None = None
    """Declare task: each episode's true source count, int64 (None for the paper's task)."""

    @property
    def n_episodes(self) -> int:
        return int(self.success.shape[0])


def suite_core(suite: Suite, dataset: MapDataset) -> PlumeCore:
    """The core the suite runs on (every map of the dataset; map index = dataset map id)."""
    suite.check_dataset(dataset)
    config = EnvConfig(
        n_agents=suite.n_agents,
        max_steps=suite.max_steps,
        sensor=SensorConfig.named(suite.sensor),
        faults=suite.faults,
        puffs=suite.puffs,
        task=getattr(suite, "task", "paper"),
    )
    return PlumeCore(dataset, config)


def suite_task(suite: Suite, dataset: MapDataset) -> TaskInfo:
    """What a searcher is told about the suite's task."""
    return TaskInfo.from_core(suite_core(suite, dataset))


def make_suite_policy(name: str, suite: Suite, dataset: MapDataset, seed: int = 0, **kwargs) -> Policy:
    """A registered policy for this suite; privileged ones (the oracle) get the suite's core."""
    from plumetrace.policies.registry import PRIVILEGED, make_policy

    core = suite_core(suite, dataset)
    if name in PRIVILEGED:
        kwargs.setdefault("core", core)
    return make_policy(name, TaskInfo.from_core(core), Streams(seed).generator("policy"), **kwargs)


def run_suite(
    policy: Policy,
    suite: Suite,
    dataset: MapDataset,
    batch_size: int = DEFAULT_BATCH,
    progress: bool = True,
    record_paths: bool = False,
    name: str = "policy",
    workers: int = 1,
) -> EpisodeResults:
    """Evaluate ``policy`` on every episode of ``suite``; see the module docstring.

    ``workers`` > 1 runs the batches in that many forked processes (Linux/macOS), each with its
    own copy of the policy. An episode's readings do not depend on the batch it runs in, so a
    deterministic policy gives the same results with any number of workers (tested); a policy
    that draws random numbers follows the batch layout, as it already does with batch_size."""
    check(
        callable(getattr(policy, "select_rows", None)),
        f"policy {type(policy).__name__} has no select_rows(state, rows): every policy gives its memory for a "
        "subset of rows (plumetrace.policies.base)",
    )
    check(
        isinstance(batch_size, (int, np.integer)) and batch_size >= 1,
        f"batch_size {batch_size!r} must be an integer >= 1",
    )
    check(isinstance(workers, (int, np.integer)) and workers >= 1, f"workers {workers!r} must be an integer >= 1")
    core = suite_core(suite, dataset)
    check(
        tuple(core.grid_shape) == tuple(suite.grid_shape),
        f"suite grid {suite.grid_shape} differs from the dataset grid {tuple(core.grid_shape)}",
    )
    n = suite.n_episodes
    start = time.perf_counter()
    salt = keyed_salt(policy)
    batches = [np.arange(lo, min(lo + batch_size, n)) for lo in range(0, n, batch_size)]
    with (
        progress_bar(n, desc=f"evaluate {name}", unit="ep", enabled=progress) as bar,
        closing(_batches(policy, core, suite, batches, record_paths, workers, salt)) as batch_results,
    ):  # closing: an interrupt stops the workers here, not whenever the generator is collected
        out, paths = _gather(batch_results, n, record_paths, bar)
    wall = time.perf_counter() - start
    layout = {"batch_size": int(batch_size), "workers": int(workers), "keyed_policy_draws": salt is not None}
    return suite_results(name, suite, dataset, out, wall, layout, paths)


def suite_results(name: str, suite, dataset, outcomes: dict, wall: float, layout: dict, paths=None) -> EpisodeResults:
    """A suite's EpisodeResults from its outcome arrays (``OUTCOMES``), with the suite's facts and
    the oracle's bound per episode."""
    bound = oracle_steps(suite.starts, dataset.cells[suite.map_ids], dataset.grid.shape, dataset.blocked, suite.map_ids)
    if getattr(suite, "task", "paper") == "declare":
        outcomes = {**outcomes, "source_counts": dataset.source_counts[suite.map_ids]}
    else:
        outcomes = {k: v for k, v in outcomes.items() if k != "declared"}
    return EpisodeResults(
        policy=name,
        suite=suite.fingerprint(),
        n_agents=suite.n_agents,
        n_sources=dataset.n_sources,
        n_cells=dataset.grid.n_cells,
        max_steps=suite.max_steps,
        map_ids=suite.map_ids.copy(),
        oracle_steps=bound,
        wall_s=wall,
        paths=paths,
        layout=layout,
        **outcomes,
    )


def _gather(batch_results, n: int, record_paths: bool, bar) -> tuple[dict, list | None]:
    """The n episodes' outcome arrays (and paths, when recorded) from ``(rows, results)`` batches
    arriving in any order; ``bar`` counts the episodes in."""
    out = {key: np.zeros(n, dtype=dtype) for key, dtype, _ in OUTCOMES + DECLARE_OUTCOMES}
    paths: list | None = [None] * n if record_paths else None
    for rows, batch in batch_results:
        for key in out:
            out[key][rows] = batch[key]
        if paths is not None:
            paths[rows[0] : rows[0] + len(rows)] = batch["paths"]
        bar.update(len(rows))
    return out, paths


def keyed_salt(policy) -> int | None:
    """The salt of a policy's per-episode keyed draws (drawn once from its own generator), or
    None when the policy does not declare ``rows_first_rng``."""
    rng = getattr(policy, "rng", None)
    if not (getattr(policy, "rows_first_rng", False) and isinstance(rng, np.random.Generator)):
        return None
    return int(rng.integers(0, 2**63 - 1))


_FORKED: tuple | None = None  # (policy, core, suite, record_paths, salt), inherited by forked workers


def _forked_batch(rows: np.ndarray):
    policy, core, suite, record_paths, salt = _FORKED
    return rows, _run_batch(policy, core, suite, rows, record_paths, salt)


def _batches(policy, core, suite, batches, record_paths, workers, salt=None):
    """(rows, results) per batch, in this process or in forked workers as they finish."""
    if workers <= 1 or len(batches) <= 1:
        for rows in batches:
            yield rows, _run_batch(policy, core, suite, rows, record_paths, salt)
        return
    import multiprocessing

    from plumetrace.files import held_signals

    global _FORKED
    _FORKED = (policy, core, suite, record_paths, salt)
    pool = None
    try:
        with held_signals():  # a worker forked now gets the stop signals only once its handlers are reset
            pool = multiprocessing.get_context("fork").Pool(min(workers, len(batches)), initializer=_quiet_worker)
        yield from pool.imap_unordered(_forked_batch, batches)
    finally:
        if pool is not None:
            with held_signals():  # a second signal must not cut the clean-up short and leave workers
                pool.terminate()  # SIGTERM ends each worker at once (its default action)
        _FORKED = None


def _quiet_worker() -> None:
    """A forked worker drops the parent's handlers: SIGTERM (the pool's terminate) ends it at once,
    and SIGINT (Ctrl-C reaches the whole process group) is left to the parent, which stops the
    workers; so a worker never prints a KeyboardInterrupt traceback nor blocks the pool's stop."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})


def _run_batch(
    policy: Policy, core: PlumeCore, suite: Suite, rows: np.ndarray, record_paths: bool, salt: int | None = None
) -> dict:
    """Run the episodes ``rows`` of the suite together until all have ended.

    Rows whose episode has ended are masked; with the policy's ``select_rows(memory, keep)``
    (its memory for a subset of rows, in order) they are dropped from the batch once they are a
    quarter of it, so the work follows the episodes still running. With a
    ``salt``, the policy's ``rng`` is per-episode keyed draws for the batch (see the module)."""
    if salt is None:
        return _play(policy, core, suite, rows, record_paths, None)
    own = policy.rng
    try:
        return _play(policy, core, suite, rows, record_paths, EpisodeRandom(suite.noise_seeds[rows], salt))
    finally:
        policy.rng = own


class _Batch:
    """The episodes of one batch in play: the core's state of the rows still in it, the policy's
    memory, the keyed noise and the results so far (indexed by batch row)."""

    def __init__(self, policy, core: PlumeCore, suite: Suite, rows: np.ndarray, keyed: EpisodeRandom | None):
        E = len(rows)
        self.core, self.keyed = core, keyed
        self.seeds = suite.noise_seeds[rows]
        self.noise = EpisodeNoise(self.seeds)
        self.scratch = np.random.default_rng(0)  # the core draws nothing from it: readings and dropouts are keyed
        self.field_max = core.field_max[suite.map_ids[rows]]
        sensor = core.config.sensor
        self.state = core.reset(
            E,
            self.scratch,
            map_index=suite.map_ids[rows],
            starts=suite.starts[rows],
            noise_k=noise_levels(self.seeds, sensor.noise_low, sensor.noise_high),
            fail_steps=None if suite.fail_steps is None else suite.fail_steps[rows],
            sense=lambda s: _readings(core, s, self.field_max, self.noise.at(0)),
            puff_rngs=episode_puff_rngs(self.seeds) if core.moving else None,
        )
        self.memory = policy.initial_state(E)
        self.live = np.arange(E)  # batch row of each row of the (possibly compacted) state
        self.episode_start = np.ones(E, dtype=bool)
        self.done = np.zeros(E, dtype=bool)  # per row of the state
        self.flat = core.flat(self.state.positions)
        self.visited = np.zeros((E, core.n_cells), dtype=bool)
        _mark(self.visited, self.live, self.flat)
        self.results = {
            key: np.full(E, getattr(suite, start) if isinstance(start, str) else start, dtype=dtype)
            for key, dtype, start in OUTCOMES + DECLARE_OUTCOMES
        }
        self.counts = core.source_counts[suite.map_ids[rows]]  # per batch row

    def step(self, policy, t: int, dropout: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The policy's actions and the core's step ``t``; returns reward, terminated, truncated and
        which drones were flying before the step."""
        core, state = self.core, self.state
        if self.keyed is not None:
            policy.rng = self.keyed.at(t)
        actions, self.memory = policy.act(core.observation(state), self.memory, self.episode_start, state)
        self.episode_start = np.zeros(len(self.live), dtype=bool)
        flying = state.alive  # before the step: a pair with a drone flying collides, two wrecks do not
        self.noise.at(t + 1)
        dropped = episode_dropouts(self.noise, self.flat.shape, dropout) if dropout > 0 else None
        reward, terminated, truncated = core.step(
            state,
            np.asarray(actions, dtype=np.int64),
            self.scratch,
            dropped=dropped,
            sense=lambda s: _readings(core, s, self.field_max, self.noise),
        )
        return reward, terminated, truncated, flying

    def record(self, t: int, reward, terminated, truncated, flying) -> None:
        """Add step ``t``'s outcome to the rows still running; freeze the rows that ended in it."""
        res, state, live, done = self.results, self.state, self.live, self.done
        previous, self.flat = self.flat, self.core.flat(state.positions)
        active = np.flatnonzero(~done)
        rows_active = live[active]
        res["reward"][rows_active] += reward[active]
        res["moves"][rows_active] += moved_count(self.flat, previous)[active]
        res["collisions"][rows_active] += collision_pairs(self.flat, flying)[active]
        _mark(self.visited, rows_active, self.flat[active])
        ended = ~done & (terminated | truncated)
        res["steps"][live[ended]] = t + 1
        if self.core.declare:  # success: every source found and the search declared
            found = self.core.found_count(state)[ended]
            res["found"][live[ended]] = found
            res["declared"][live[ended]] = state.declared[ended]
            res["success"][live[ended]] = terminated[ended] & (found == self.counts[live[ended]])
        else:
            res["success"][live[ended]] = terminated[ended]
            res["found"][live[ended]] = (
                state.found[ended].sum(axis=1) if self.core.padding is None else self.core.found_count(state)[ended]
            )
        if state.alive is not None:
            res["alive"][live[ended]] = state.alive[ended].sum(axis=1)
        done |= ended

    def compact(self, select) -> None:
        """Drop the ended rows from the state, the policy's memory and the keyed draws."""
        keep = np.flatnonzero(~self.done)
        self.memory = select(self.memory, keep)
        self.state = _select_state(self.state, keep)
        if self.keyed is not None:
            self.keyed = self.keyed.select(keep)
        self.noise = EpisodeNoise(self.seeds[self.live[keep]])
        self.field_max, self.live, self.done = self.field_max[keep], self.live[keep], self.done[keep]
        self.episode_start, self.flat = self.episode_start[keep], self.flat[keep]


def _play(policy, core, suite, rows, record_paths, keyed) -> dict:
    """The batch's episodes from reset to the last one's end (or the suite's cap)."""
    batch = _Batch(policy, core, suite, rows, keyed)
    select = None if record_paths else policy.select_rows
    dropout = suite.faults.dropout_probability
    trail = [batch.state.positions.copy()] if record_paths else None
    for t in range(suite.max_steps):
        batch.record(t, *batch.step(policy, t, dropout))
        if trail is not None:
            trail.append(batch.state.positions.copy())
        if batch.done.all():
            break
        if select is not None and batch.done.sum() * 4 >= len(batch.done):
            batch.compact(select)
    res = batch.results
    res["visited_share"] = batch.visited.sum(axis=1) / batch.visited.shape[1]
    if trail is not None:
        stacked = np.stack(trail, axis=1)  # (E, T + 1, N, 3)
        res["paths"] = [stacked[i, : res["steps"][i] + 1] for i in range(len(rows))]
    return res


def _select_state(state: CoreState, keep: np.ndarray) -> CoreState:
    """The core state of a subset of rows (every per-row array field is indexed)."""
    n = state.n_envs
    values = {}
    for f in fields(state):
        v = getattr(state, f.name)
        if isinstance(v, PuffState):
            v = puff_select(v, keep)
        values[f.name] = v[keep] if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n else v
    return type(state)(**values)


def _readings(core: PlumeCore, state, field_max: np.ndarray, noise: EpisodeNoise) -> np.ndarray:
    conc = core.concentration(state)
    return episode_readings(core.config.sensor, conc, state.noise_k, field_max, noise)


def moved_count(flat: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """(E,) drones whose cell changed, from flat cells (E, N) after and before a step (a column
    loop: NumPy's reductions over a short last axis are slow)."""
    count = (flat[:, 0] != previous[:, 0]).astype(np.int64)
    for i in range(1, flat.shape[1]):
        count += flat[:, i] != previous[:, i]
    return count


def _mark(visited: np.ndarray, rows: np.ndarray, flat: np.ndarray) -> None:
    visited[np.repeat(rows, flat.shape[1]), flat.ravel()] = True
