"""The Bayesian planner: it finds the sources on fixed maps, is deterministic, reads only the
found set (or the reward), keeps its memory under row selection, and its floor and footprint
estimates never exclude a true source."""

from __future__ import annotations

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.physics import Source
from plumetrace.policies.base import TaskInfo
from plumetrace.policies.bayes import BayesPolicy, evidence
from plumetrace.policies.bayes.config import DELTA, NEG
from plumetrace.policies.bayes.confirm import finds_in_reward
from plumetrace.policies.bayes.goals import move_towards
from plumetrace.policies.registry import make_policy
from plumetrace.scenarios import from_sources

SHAPE = (16, 16, 16)


def _flat(cell) -> int:
    return int(np.ravel_multi_index(tuple(cell), SHAPE))


def _core(sources, n_agents=1, max_steps=200):
    dataset = from_sources(sources)
    return dataset, PlumeCore(dataset, EnvConfig(n_agents=n_agents, max_steps=max_steps))


@pytest.mark.parametrize(
    "sources,starts",
    [
        ([(3, 4, 2, "C"), (5, 11, 6, "B")], [[12, 8, 8], [10, 2, 1]]),
        ([(2, 8, 3, "D"), (8, 3, 1, "A")], [[13, 13, 5], [14, 2, 9]]),
        ([(4, 12, 0, "B"), (9, 6, 4, "C")], [[15, 0, 0], [12, 14, 10]]),
    ],
)
def test_planner_finds_both_sources_on_fixed_maps(sources, starts):
    srcs = [Source(x=x, y=y, height=z, emission_rate=10, wind_speed=4, stability=s) for x, y, z, s in sources]
    _, core = _core(srcs, n_agents=2, max_steps=80)
    policy = BayesPolicy(TaskInfo.from_core(core))
    rng = np.random.default_rng(1)
    state = core.reset(1, rng, starts=np.array([starts]))
    memory = policy.initial_state(1)
    start = np.ones(1, bool)
    for _ in range(80):
        # told the found set, as the evaluation runner tells it (what the reward says)
        actions, memory = policy.act(core.observation(state), memory, start, state)
        start[:] = False
        _, terminated, _ = core.step(state, actions, rng)
        if terminated[0]:
            break
    assert terminated[0], f"found {state.found[0].tolist()} after 80 steps"


def _episode(policy, core, seed, told, steps=25):
    """Actions (T, E, N) of ``steps`` steps. told: "state" passes the core state as env_state,
    "found" an object carrying only the found set, "reward" only the global reward of the last
    step (a plain Gymnasium loop), None nothing."""
    from types import SimpleNamespace

    rng = np.random.default_rng(seed)
    state = core.reset(3, rng)
    memory = policy.initial_state(3)
    start = np.ones(3, bool)
    reward = np.zeros(3)
    trail = []
    for _ in range(steps):
        env_state = {"state": state, "found": SimpleNamespace(found=state.found.copy())}.get(told)
        actions, memory = policy.act(
            core.observation(state), memory, start, env_state, reward=reward if told == "reward" else None
        )
        start[:] = False
        trail.append(actions.copy())
        reward, _, _ = core.step(state, actions, rng)
    return np.stack(trail)


def test_deterministic_for_a_seed_and_reads_only_the_found_set():
    srcs = [
        Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C"),
        Source(x=6, y=11, height=5, emission_rate=5, wind_speed=2, stability="B"),
    ]
    _, core = _core(srcs, n_agents=2)
    task = TaskInfo.from_core(core)
    a = _episode(make_policy("bayes", task, np.random.default_rng(0)), core, 7, "state")
    b = _episode(make_policy("bayes", task, np.random.default_rng(0)), core, 7, "state")
    c = _episode(make_policy("bayes", task, np.random.default_rng(0)), core, 7, "found")
    d = _episode(make_policy("bayes", task, np.random.default_rng(0)), core, 7, None)
    np.testing.assert_array_equal(a, b)
    # of the env state it uses the found set alone (what the reward tells), nothing privileged
    np.testing.assert_array_equal(a, c)
    assert d.shape == a.shape  # and it also runs untold (it then confirms sources from its belief)


def test_the_reward_alone_gives_the_decisions_of_env_state():
    """A plain loop's global reward says how many sources each step found: the same decisions
    as with env_state, through both finds (the episodes run past them: steps 60)."""
    srcs = [
        Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C"),
        Source(x=6, y=11, height=5, emission_rate=5, wind_speed=2, stability="B"),
    ]
    _, core = _core(srcs, n_agents=2)
    task = TaskInfo.from_core(core)
    with_state = _episode(BayesPolicy(task), core, 7, "state", steps=60)
    with_reward = _episode(BayesPolicy(task), core, 7, "reward", steps=60)
    rng = np.random.default_rng(7)  # every episode found both sources (else the test proves little)
    state = core.reset(3, rng)
    found = []
    for actions in with_state:
        core.step(state, actions, rng)
        found.append(state.found.sum(axis=1))
    assert (np.max(found, axis=0) == 2).all()
    np.testing.assert_array_equal(with_state, with_reward)


def test_finds_in_reward():
    np.testing.assert_array_equal(finds_in_reward(np.array([-1.0, 10.0, 20.0, 0.0])), [0, 1, 2, 0])


def test_told_found_count_rules_out_visited_cells():
    srcs = [Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C")]
    _, core = _core(srcs)
    task = TaskInfo.from_core(core)
    policy = make_policy("bayes", task, np.random.default_rng(0))
    rng = np.random.default_rng(3)
    state = core.reset(1, rng)
    memory = policy.initial_state(1)
    start = np.ones(1, bool)
    for _ in range(6):
        actions, memory = policy.act(core.observation(state), memory, start, state)
        start[:] = False
        core.step(state, actions, rng)
        if state.found.all():
            break
    policy.act(core.observation(state), memory, start, state)
    post = policy.cell_posterior(memory)[0]
    visited = memory.visited[0]
    assert visited.any()
    np.testing.assert_array_equal(post[visited], 0.0)
    assert post.sum() == pytest.approx(1.0)


def test_move_towards_shrinks_the_largest_gap_and_steps_off_the_edge_at_the_goal():
    grid = np.array(SHAPE)
    pos = np.array([[2, 2, 2], [5, 5, 5], [0, 4, 4], [4, 4, 4]])
    goal = np.array([[2, 7, 3], [1, 5, 5], [0, 4, 4], [4, 4, 4]])
    acts = move_towards(pos, goal, grid)
    assert acts.tolist()[:3] == [2, 1, 1]  # +y; -x; at the goal on the x=0 edge: -x (stays put)
    assert 0 <= acts[3] < 6


def test_belief_figure_writes_a_png(tmp_path):
    from plumetrace.reports.belief import belief_figure, moments

    srcs = [Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C")]
    dataset, core = _core(srcs)
    path = np.zeros((6, 1, 3), dtype=np.int64)
    history = [np.full(4096, 1 / 4096) for _ in range(6)]
    out = belief_figure(dataset, 0, path, history, out=tmp_path / "b.png")
    assert out.is_file() and out.stat().st_size > 1000
    assert moments(6, 4) == [0, 2, 3, 5]


def test_select_rows_keeps_the_chosen_episodes_memory():
    srcs = [
        Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C"),
        Source(x=6, y=11, height=5, emission_rate=5, wind_speed=2, stability="B"),
    ]
    _, core = _core(srcs, n_agents=2)
    policy = BayesPolicy(TaskInfo.from_core(core))
    rng = np.random.default_rng(3)
    state = core.reset(3, rng)
    memory = policy.initial_state(3)
    start = np.ones(3, bool)
    for _ in range(4):
        actions, memory = policy.act(core.observation(state), memory, start)
        start[:] = False
        core.step(state, actions, rng)
    sub = policy.select_rows(memory, np.array([2, 0]))
    np.testing.assert_array_equal(sub.belief.stats.lo, memory.belief.stats.lo[[2, 0]])
    np.testing.assert_array_equal(sub.history.y, memory.history.y[[2, 0]])
    obs = core.observation(state)
    full, _ = policy.act(obs, memory, np.zeros(3, bool))
    part, _ = policy.act(obs[[2, 0]], sub, np.zeros(2, bool))
    np.testing.assert_array_equal(part, full[[2, 0]])


def test_plain_gymnasium_loop_with_the_reward_finds_both_sources():
    """The docs' plain-loop example (docs/bayesian.md): observations and the reward only."""
    import gymnasium as gym

    import plumetrace  # noqa: F401  (registers the env)

    env = gym.make("plumetrace/PlumeTrace-v0", n_agents=2, split="test", max_steps=300)
    policy = BayesPolicy(TaskInfo.from_core(env.unwrapped.core))
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        memory = policy.initial_state(1)
        start, reward = np.ones(1, bool), 0.0
        for _ in range(300):
            actions, memory = policy.act(obs[None], memory, start, reward=np.array([reward]))
            obs, reward, terminated, truncated, _ = env.step(actions[0])
            start[:] = False
            if terminated or truncated:
                break
        assert terminated, f"seed {seed}: not both sources within 300 steps"


def test_batch_layout_and_workers_leave_the_results_unchanged():
    """select_rows (the runner drops ended rows) carries the next-source belief too."""
    from plumetrace.evaluation.runner import make_suite_policy, run_suite
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.scenarios import GeneratorConfig, GridConfig, generate

    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))
    suite = make_suite(dataset, n_episodes=12, max_steps=120, seed=5)
    runs = [
        run_suite(make_suite_policy("bayes", suite, dataset), suite, dataset, batch_size=b, workers=w, progress=False)
        for b, w in ((12, 1), (5, 1), (5, 2))
    ]
    assert runs[0].success.mean() > 0.5  # the episodes get somewhere (else equal by emptiness)
    for other in runs[1:]:
        for key in ("success", "steps", "reward", "found", "visited_share"):
            assert np.array_equal(getattr(runs[0], key), getattr(other, key)), key


def test_zero_readings_never_rule_out_the_true_sources_on_the_test_maps():
    """Paper sensor, one episode per test map, 40 steps: no bound (zero readings; readings the
    confirmed source explains) puts the true q of an unfound source's true (class, cell)
    hypothesis out of reach, and the belief keeps it in the prior's range."""
    from plumetrace.evaluation.runner import suite_core
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.physics import STABILITY_CLASSES
    from plumetrace.scenarios import default_dataset

    dataset = default_dataset()
    test_maps = dataset.split_ids("test")
    suite = make_suite(dataset, n_episodes=len(test_maps), seed=3)
    core = suite_core(suite, dataset)
    policy = BayesPolicy(TaskInfo.from_core(core))
    E, nc = suite.n_episodes, policy.lattice.n_cells
    true_hyp = np.array(
        [
            [
                STABILITY_CLASSES.index(s.stability) * nc + _flat((int(s.x), int(s.y), int(s.height)))
                for s in dataset.sources(int(m))
            ]
            for m in suite.map_ids
        ]
    )
    true_lq = np.array(
        [[np.log(s.emission_rate / s.wind_speed) for s in dataset.sources(int(m))] for m in suite.map_ids]
    )
    rng = np.random.default_rng(0)
    state = core.reset(E, rng, map_index=suite.map_ids, starts=suite.starts)
    memory, start = policy.initial_state(E), np.ones(E, bool)
    rows = np.arange(E)[:, None]
    checked = 0
    for _ in range(40):
        actions, memory = policy.act(core.observation(state), memory, start, state)
        start[:] = False
        bound = memory.belief.stats.zb1[rows, true_hyp]  # (E, M): log g - log bound, largest
        unfound = ~state.found & ~memory.ended[:, None]
        assert (bound + true_lq <= 0)[unfound].all(), "a bound excludes a true source's q"
        checked += int(unfound.sum())
        core.step(state, actions, rng)
    assert checked > E  # unfound sources were checked over many steps
    assert state.found.any(axis=1).mean() > 0.5


def test_realistic_sensor_finds_sources_and_the_batch_layout_is_irrelevant():
    """The realistic sensor's planner (soft zeros, floor estimate): it finds the sources, and
    batches and workers leave every episode unchanged."""
    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.scenarios import GeneratorConfig, GridConfig, generate

    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))
    suite = make_suite(dataset, n_episodes=10, max_steps=150, seed=3, sensor="realistic")

    def planner():
        return BayesPolicy(suite_task(suite, dataset))

    assert planner().model.soft_zeros
    runs = [
        run_suite(planner(), suite, dataset, batch_size=b, workers=w, progress=False)
        for b, w in ((10, 1), (4, 1), (4, 2))
    ]
    assert runs[0].success.mean() >= 0.5
    for other in runs[1:]:
        for key in ("success", "steps", "reward", "found", "visited_share"):
            assert np.array_equal(getattr(runs[0], key), getattr(other, key)), key


def test_confirmed_sources_give_the_relative_floor_and_zeros_are_bounded_by_it():
    """Realistic sensor (``floor_from_sources``): once the map's strong source is confirmed, the
    floor it implies is the sensor's (1e-3 of the map's largest concentration), and a zero
    reading bounds every other hypothesis by it, before any positive reading; off, that zero
    says nothing (no floor estimate yet)."""
    from dataclasses import replace

    from plumetrace.policies.bayes import BayesConfig
    from plumetrace.policies.bayes.config import SOURCE_FLOOR_MARGIN

    strong = Source(x=3, y=4, height=2, emission_rate=20, wind_speed=2, stability="D")
    weak = Source(x=9, y=12, height=6, emission_rate=5, wind_speed=8, stability="B")
    dataset, core = _core([strong, weak])
    task = TaskInfo.from_core(core)
    zero_cell = np.array([[[12, 12, 6]]])  # in the weak source's plume
    bounds = []
    for on in (True, False):
        policy = BayesPolicy(task, config=replace(BayesConfig(), floor_from_sources=on), sensor="realistic")
        state = policy.initial_state(1)
        state.belief.conf_hyp[0, 0] = 3 * policy.lattice.n_cells + _flat((3, 4, 2))  # class D at the strong cell
        state.belief.conf_lq[0, 0] = np.log(20 / 2)
        evidence.rebuild_row(policy.model, state.belief, state.history, 0)
        if on:
            assert state.belief.source_floor[0] == pytest.approx(np.log(1e-3 * dataset.fields[0].max()), abs=1e-4)
        else:
            assert np.isinf(state.belief.source_floor[0])
        evidence.observe(policy.model, state.belief, state.history, np.array([0]), np.zeros((1, 1)), zero_cell)
        bounds.append(state.belief.stats.zb1[0].copy())
    weak_hyp = 1 * policy.lattice.n_cells + _flat((9, 12, 6))
    log_g = policy.lattice.log_g_at(zero_cell[0, 0], np.array(weak_hyp))
    floor = np.log(1e-3 * dataset.fields[0].max()) + SOURCE_FLOOR_MARGIN
    assert bounds[0][weak_hyp] == pytest.approx(log_g - floor, abs=1e-3)
    assert floor - log_g < policy.config.belief.log_q_range[1]  # it rules out part of the prior's q range
    assert (bounds[1] == NEG).all()  # off: a zero before any positive reading is unused
    # a source confirmed without a reading that pins its q (the prior's lower end) leaves the floor unknown
    policy = BayesPolicy(task, sensor="realistic")
    state = policy.initial_state(1)
    state.belief.conf_hyp[0, 0] = 3 * policy.lattice.n_cells + _flat((3, 4, 2))
    state.belief.conf_lq[0, 0] = policy.config.belief.log_q_range[0]
    evidence.rebuild_row(policy.model, state.belief, state.history, 0)
    assert np.isinf(state.belief.source_floor[0])
    # an absolute floor above the implied one is the floor
    from plumetrace.envs.sensors import SensorConfig

    policy = BayesPolicy(task, sensor=SensorConfig(relative_floor=1e-3, detection_floor=5.0))
    state = policy.initial_state(1)
    state.belief.conf_hyp[0, 0] = 3 * policy.lattice.n_cells + _flat((3, 4, 2))
    state.belief.conf_lq[0, 0] = np.log(20 / 2)
    evidence.rebuild_row(policy.model, state.belief, state.history, 0)
    assert state.belief.source_floor[0] == pytest.approx(np.log(5.0))


def test_the_own_footprint_gate_keeps_every_reading_a_true_source_explains_on_the_test_maps():
    """Realistic sensor (``own_footprint``): wherever a reading of a test map can be positive
    (its concentration times the largest noise factor reaches the floor) and a source makes
    enough of it to be the one that explains it (e^-DELTA: the residual cluster's width), that
    source's true hypothesis lies within the gate's reach of its own peak. So the gate never
    takes a true source's own readings from it."""
    from plumetrace.envs.sensors import Z_BOUND, SensorConfig
    from plumetrace.physics import STABILITY_CLASSES
    from plumetrace.physics.plume import single_plume
    from plumetrace.scenarios import default_dataset

    dataset = default_dataset()
    sensor = SensorConfig.named("realistic")
    policy = BayesPolicy(TaskInfo.from_core(PlumeCore(dataset, EnvConfig(n_agents=2))), sensor=sensor)
    lattice, nc = policy.lattice, policy.lattice.n_cells
    state = policy.initial_state(1)
    state.history.floor_log[0] = 0.0
    # a reading at the smallest positive one
    reach = evidence.footprint_reach(policy.model, state.history, np.array([0]), np.array([0.0]))[0]
    assert reach == pytest.approx(np.log(1e-3) - np.log1p(float(Z_BOUND) * 0.10) - DELTA)
    x, y, z = dataset.grid.points()
    checked, tightest = 0, np.inf
    for m in dataset.split_ids("test"):
        sources = dataset.sources(int(m))
        fields = [
            single_plume(s, x, y, z, dataset.config.scheme, dataset.config.wind_direction).ravel() for s in sources
        ]
        total = np.sum(fields, axis=0)
        readable = total * (1 + float(Z_BOUND) * sensor.noise_high) >= sensor.relative_floor * total.max()
        for s, field in zip(sources, fields):
            h = STABILITY_CLASSES.index(s.stability) * nc + _flat((int(s.x), int(s.y), int(s.height)))
            cells = np.flatnonzero(readable & (field >= np.exp(-DELTA) * total))
            log_g = lattice.log_g_at(lattice.coords[cells], np.full(len(cells), h))
            margin = log_g - (lattice.peak()[h] + reach)
            assert (margin >= -1e-4).all(), f"map {m}"
            checked, tightest = checked + len(cells), min([tightest, *margin.tolist()])
    assert checked > 500
    assert tightest < 2.0  # the gate is not vacuous: some true readings lie near its edge
