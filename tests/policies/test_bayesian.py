"""The Bayesian planner: the belief concentrates on the truth, zeros remove upwind hypotheses,
the planner finds the sources on fixed maps, and it is deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.physics import Source, sigmas
from plumetrace.policies import belief as B
from plumetrace.policies.base import TaskInfo
from plumetrace.policies.bayesian import BayesPolicy, finds_in_reward, move_towards
from plumetrace.policies.registry import make_policy
from plumetrace.scenarios import from_sources

SHAPE = (16, 16, 16)


def _flat(cell) -> int:
    return int(np.ravel_multi_index(tuple(cell), SHAPE))


def _core(sources, n_agents=1, max_steps=200):
    dataset = from_sources(sources)
    return dataset, PlumeCore(dataset, EnvConfig(n_agents=n_agents, max_steps=max_steps))


def _feed(policy, cells, readings):
    """Feed a sequence of single-agent (cell, reading) observations; returns the memory."""
    state = policy.initial_state(1)
    for t, (cell, y) in enumerate(zip(cells, readings)):
        obs = np.array([[y, *cell]], dtype=np.float64)
        _, state = policy.act(obs, state, np.array([t == 0]))
    return state


def test_unit_plume_table_matches_physics():
    table = B.unit_plume_table(SHAPE, 1.0, "briggs_rural", 0.0)
    # class D (index 3), offset (+4, -1) cells, receptor z=2, stack H=3
    got = table[3, 4 + 15, -1 + 15, 2, 3]
    sy, sz = sigmas(4.0, "D")
    want = (np.log(1 / (2 * np.pi * sy * sz)) - 1 / (2 * sy**2)
            + np.logaddexp(-(2 - 3) ** 2 / (2 * sz**2), -(2 + 3) ** 2 / (2 * sz**2)))
    assert got == pytest.approx(want, rel=1e-5)
    assert np.isneginf(table[3, 15, 15, 2, 3])  # the source's own plane: not downwind


def test_posterior_concentrates_on_the_source_from_axis_readings():
    src = Source(x=3, y=8, height=2, emission_rate=10, wind_speed=4, stability="D")
    dataset, core = _core([src])
    policy = BayesPolicy(TaskInfo.from_core(core))
    cells = [(x, 8, 2) for x in (6, 7, 8, 9, 10, 11)] + [(11, 9, 2), (11, 8, 3)]
    rng = np.random.default_rng(0)
    field = dataset.fields[0]
    readings = [field[c] * (1 + 0.07 * rng.standard_normal()) for c in cells]
    state = _feed(policy, cells, readings)
    post = policy.cell_posterior(state)[0]
    assert int(post.argmax()) == _flat((3, 8, 2))
    assert post[_flat((3, 8, 2))] > 0.9


def test_zero_readings_remove_upwind_hypotheses():
    dataset, core = _core([Source(x=0, y=0, height=0, emission_rate=1, wind_speed=5, stability="F")])
    policy = BayesPolicy(TaskInfo.from_core(core))
    state = _feed(policy, [(8, 8, 4)], [0.0])
    post = policy.cell_posterior(state)[0]
    upwind = post[_flat((5, 8, 4))]  # every class's plume reaches (8, 8, 4) from here
    downwind = post[_flat((12, 8, 4))]  # cannot reach it: untouched
    assert upwind < 1e-3 * downwind


@pytest.mark.parametrize("sources,starts", [
    ([(3, 4, 2, "C"), (5, 11, 6, "B")], [[12, 8, 8], [10, 2, 1]]),
    ([(2, 8, 3, "D"), (8, 3, 1, "A")], [[13, 13, 5], [14, 2, 9]]),
    ([(4, 12, 0, "B"), (9, 6, 4, "C")], [[15, 0, 0], [12, 14, 10]]),
])
def test_planner_finds_both_sources_on_fixed_maps(sources, starts):
    srcs = [Source(x=x, y=y, height=z, emission_rate=10, wind_speed=4, stability=s) for x, y, z, s in sources]
    _, core = _core(srcs, n_agents=2, max_steps=80)
    policy = BayesPolicy(TaskInfo.from_core(core))
    rng = np.random.default_rng(1)
    state = core.reset(1, rng, starts=np.array([starts]))
    memory = policy.initial_state(1)
    start = np.ones(1, bool)
    for t in range(80):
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
        actions, memory = policy.act(core.observation(state), memory, start, env_state,
                                     reward=reward if told == "reward" else None)
        start[:] = False
        trail.append(actions.copy())
        reward, _, _ = core.step(state, actions, rng)
    return np.stack(trail)


def test_deterministic_for_a_seed_and_reads_only_the_found_set():
    srcs = [Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C"),
            Source(x=6, y=11, height=5, emission_rate=5, wind_speed=2, stability="B")]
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
    srcs = [Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C"),
            Source(x=6, y=11, height=5, emission_rate=5, wind_speed=2, stability="B")]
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
    srcs = [Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C"),
            Source(x=6, y=11, height=5, emission_rate=5, wind_speed=2, stability="B")]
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
    np.testing.assert_array_equal(sub.stats.lo, memory.stats.lo[[2, 0]])
    np.testing.assert_array_equal(sub.hist_y, memory.hist_y[[2, 0]])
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
    runs = [run_suite(make_suite_policy("bayes", suite, dataset), suite, dataset, batch_size=b, workers=w,
                      progress=False) for b, w in ((12, 1), (5, 1), (5, 2))]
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
    true_hyp = np.array([[STABILITY_CLASSES.index(s.stability) * nc + _flat((int(s.x), int(s.y), int(s.height)))
                          for s in dataset.sources(int(m))] for m in suite.map_ids])
    true_lq = np.array([[np.log(s.emission_rate / s.wind_speed) for s in dataset.sources(int(m))]
                        for m in suite.map_ids])
    rng = np.random.default_rng(0)
    state = core.reset(E, rng, map_index=suite.map_ids, starts=suite.starts)
    memory, start = policy.initial_state(E), np.ones(E, bool)
    rows = np.arange(E)[:, None]
    checked = 0
    for _ in range(40):
        actions, memory = policy.act(core.observation(state), memory, start, state)
        start[:] = False
        bound = memory.stats.zb1[rows, true_hyp]  # (E, M): log g - log bound, largest
        unfound = ~state.found & ~memory.ended[:, None]
        assert (bound + true_lq <= 0)[unfound].all(), "a bound excludes a true source's q"
        checked += int(unfound.sum())
        core.step(state, actions, rng)
    assert checked > E  # unfound sources were checked over many steps
    assert state.found.any(axis=1).mean() > 0.5


def test_route_search_values_the_readings_on_the_way_by_hand():
    """``_best_route`` on a tiny belief (4 drawn hypotheses, 2 moves, goal at (+2, +1, 0)): a
    route's value is the union of what its readings reveal, the largest share per hypothesis
    (a reading reveals an upper interval of its q), plus the source probability of its cells."""
    from plumetrace.policies.bayesian import _best_route, _octant

    offs, lookup = _octant(2)
    C = len(offs)
    A, Bc, Cc, D, far = (lookup[1, 0, 0], lookup[2, 0, 0], lookup[0, 1, 0], lookup[1, 1, 0], lookup[0, 2, 0])
    det = np.zeros((1, C, 4), np.float32)
    det[0, A, 0] = 0.5
    det[0, Bc, 0], det[0, Bc, 1] = 0.75, 1.0
    det[0, Cc, 2] = 1.0
    det[0, D, 3] = 0.5
    det[0, far] = 1.0  # beyond the goal's y: outside the box, never on a route
    on_cell = np.zeros((1, C), np.float32)
    on_cell[0, Cc] = 0.07
    inside = (offs <= np.array([2, 1, 0])).all(-1)[None]
    unseen = np.ones((1, 4), np.float32)
    first, after = np.full(1, -1, np.int64), np.ones((1, 4), np.float32)
    _best_route(det, on_cell, unseen, offs, lookup, inside, 8, first, after)
    # +x +x reveals (0.5 + 0.25 + 1) / 4 = 0.4375 (a product rule would say (0.5 + 0.375 + 1) / 4 =
    # 0.469); +y +x reveals (1 + 0.5) / 4 + 0.07 = 0.445; +x +y 0.25
    assert first[0] == Cc
    np.testing.assert_allclose(after[0], [1.0, 1.0, 0.0, 0.5])
    on_cell[0, Cc] = 0.06  # now +x +x is worth more (0.4375 > 0.435)
    _best_route(det, on_cell, unseen, offs, lookup, inside, 8, first, after)
    assert first[0] == A
    np.testing.assert_allclose(after[0], [0.25, 0.0, 1.0, 1.0])


def test_routes_step_towards_the_probe_goal_and_find_both_sources():
    from dataclasses import replace

    from plumetrace.policies.bayesian import BayesConfig

    srcs = [Source(x=x, y=y, height=z, emission_rate=10, wind_speed=4, stability=c)
            for x, y, z, c in [(3, 4, 2, "C"), (5, 11, 6, "B")]]
    _, core = _core(srcs, n_agents=2, max_steps=80)
    policy = BayesPolicy(TaskInfo.from_core(core), config=replace(BayesConfig(), route_len=4))
    rng = np.random.default_rng(1)
    state = core.reset(1, rng, starts=np.array([[[12, 8, 8], [10, 2, 1]]]))
    memory, start = policy.initial_state(1), np.ones(1, bool)
    routed = 0
    for _ in range(80):
        actions, memory = policy.act(core.observation(state), memory, start, state)
        start[:] = False
        via, goal = memory.probe_via[0], memory.probe_goal[0]
        for a in np.flatnonzero((via >= 0).all(-1)):
            here = core.observation(state)[0].reshape(2, 4)[a, 1:].astype(int)
            assert np.abs(via[a] - here).sum() == 1  # the next cell
            assert np.abs(goal[a] - via[a]).sum() == np.abs(goal[a] - here).sum() - 1  # closer to the goal
            routed += 1
        _, terminated, _ = core.step(state, actions, rng)
        if terminated[0]:
            break
    assert terminated[0] and routed > 0


def test_pruned_support_keeps_the_scores_of_the_hypotheses_it_keeps():
    """``prune``: fed the same readings, the pruned belief scores every hypothesis of its
    support exactly as the full one, has dropped hypotheses (their score NEG), and only ones
    an exact zero rules out for every q of the prior."""
    from dataclasses import replace

    from plumetrace.policies.bayesian import BayesConfig

    src = Source(x=3, y=8, height=2, emission_rate=10, wind_speed=4, stability="D")
    dataset, core = _core([src])
    task = TaskInfo.from_core(core)
    cells = [(1, 8, 2), (2, 3, 9), (6, 8, 2), (0, 12, 5), (7, 8, 2), (9, 8, 3)]  # zeros upwind of x = 3
    field = dataset.fields[0]
    readings = [field[c] for c in cells]
    assert sum(y == 0 for y in readings) >= 2 and sum(y > 0 for y in readings) >= 2
    full = BayesPolicy(task)
    pruned = BayesPolicy(task, config=replace(BayesConfig(), prune=True))
    s_full, s_pruned = _feed(full, cells, readings), _feed(pruned, cells, readings)
    keep = np.zeros(full.lattice.n_hyp, bool)
    keep[s_pruned.support.idx[0, :s_pruned.support.n[0]]] = True
    assert 0 < keep.sum() < full.lattice.n_hyp - 500
    rows = np.array([0])
    a, _, _, _ = full._score(s_full, rows)
    b, _, _, _ = pruned._score(s_pruned, rows)
    np.testing.assert_array_equal(a[0, keep], b[0, keep])
    assert (b[0, ~keep] == B.NEG).all()
    # dropped: ruled out by a zero for every q of the prior (the bound is exact for them)
    q_min = full.config.belief.log_q_range[0]
    assert (s_full.stats.zb1[0, ~keep] + q_min > 0).all()
    true_hyp = 3 * full.lattice.n_cells + _flat((3, 8, 2))
    assert keep[true_hyp]


def test_routes_and_pruning_leave_the_batch_layout_irrelevant():
    """select_rows (the runner drops ended rows) carries the support and the routes' state."""
    from dataclasses import replace

    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.policies.bayesian import BayesConfig
    from plumetrace.scenarios import GeneratorConfig, GridConfig, generate

    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))
    suite = make_suite(dataset, n_episodes=12, max_steps=120, seed=5)
    config = replace(BayesConfig(), prune=True, route_len=4)
    runs = [run_suite(BayesPolicy(suite_task(suite, dataset), config=config), suite, dataset, batch_size=b,
                      progress=False) for b in (12, 5)]
    assert runs[0].success.mean() > 0.5
    for key in ("success", "steps", "found"):
        assert np.array_equal(getattr(runs[0], key), getattr(runs[1], key)), key


def test_probe_lattice_reaches_the_far_faces_and_refuses_bad_strides():
    from dataclasses import replace

    from plumetrace.errors import PlumetraceError
    from plumetrace.policies.bayesian import BayesConfig

    _, core = _core([Source(x=3, y=5, height=2, emission_rate=10, wind_speed=4, stability="C")], n_agents=2)
    task = TaskInfo.from_core(core)
    assert BayesPolicy(task, sensor="realistic")._lattice is None  # off by default
    lattice = BayesPolicy(task, config=replace(BayesConfig(), probe_lattice=3))._lattice
    assert lattice.shape == (216, 3) and set(np.unique(lattice)) == {0, 3, 6, 9, 12, 15}
    assert len(BayesPolicy(task, config=replace(BayesConfig(), probe_lattice=5))._lattice) == 64
    with pytest.raises(PlumetraceError, match="probe_lattice"):
        BayesPolicy(task, config=replace(BayesConfig(), probe_lattice=-1))


@pytest.mark.parametrize("stride", [0, 3])
def test_realistic_sensor_finds_sources_and_the_batch_layout_is_irrelevant(stride):
    """The realistic sensor's planner (soft zeros, floor estimate; with and without the probe
    lattice): it finds the sources, and batches and workers leave every episode unchanged."""
    from dataclasses import replace

    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.policies.bayesian import BayesConfig
    from plumetrace.scenarios import GeneratorConfig, GridConfig, generate

    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))
    suite = make_suite(dataset, n_episodes=10, max_steps=150, seed=3, sensor="realistic")

    def planner():
        return BayesPolicy(suite_task(suite, dataset), config=replace(BayesConfig(), probe_lattice=stride))

    assert planner().soft_zeros
    runs = [run_suite(planner(), suite, dataset, batch_size=b, workers=w, progress=False)
            for b, w in ((10, 1), (4, 1), (4, 2))]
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

    from plumetrace.policies.bayesian import SOURCE_FLOOR_MARGIN, BayesConfig

    strong = Source(x=3, y=4, height=2, emission_rate=20, wind_speed=2, stability="D")
    weak = Source(x=9, y=12, height=6, emission_rate=5, wind_speed=8, stability="B")
    dataset, core = _core([strong, weak])
    task = TaskInfo.from_core(core)
    zero_cell = np.array([[[12, 12, 6]]])  # in the weak source's plume
    bounds = []
    for on in (True, False):
        policy = BayesPolicy(task, config=replace(BayesConfig(), floor_from_sources=on), sensor="realistic")
        state = policy.initial_state(1)
        state.conf_hyp[0, 0] = 3 * policy.lattice.n_cells + _flat((3, 4, 2))  # class D at the strong cell
        state.conf_lq[0, 0] = np.log(20 / 2)
        policy._rebuild(state, 0)
        if on:
            assert state.source_floor[0] == pytest.approx(np.log(1e-3 * dataset.fields[0].max()), abs=1e-4)
        else:
            assert np.isinf(state.source_floor[0])
        policy._observe(state, np.array([0]), np.zeros((1, 1)), zero_cell)
        bounds.append(state.stats.zb1[0].copy())
    weak_hyp = 1 * policy.lattice.n_cells + _flat((9, 12, 6))
    log_g = policy.lattice.log_g_at(zero_cell[0, 0], np.array(weak_hyp))
    floor = np.log(1e-3 * dataset.fields[0].max()) + SOURCE_FLOOR_MARGIN
    assert bounds[0][weak_hyp] == pytest.approx(log_g - floor, abs=1e-3)
    assert floor - log_g < policy.config.belief.log_q_range[1]  # it rules out part of the prior's q range
    assert (bounds[1] == B.NEG).all()  # off: a zero before any positive reading is unused
    # a source confirmed without a reading that pins its q (the prior's lower end) leaves the floor unknown
    policy = BayesPolicy(task, sensor="realistic")
    state = policy.initial_state(1)
    state.conf_hyp[0, 0] = 3 * policy.lattice.n_cells + _flat((3, 4, 2))
    state.conf_lq[0, 0] = policy.config.belief.log_q_range[0]
    policy._rebuild(state, 0)
    assert np.isinf(state.source_floor[0])
    # an absolute floor above the implied one is the floor
    from plumetrace.envs.sensors import SensorConfig

    policy = BayesPolicy(task, sensor=SensorConfig(relative_floor=1e-3, detection_floor=5.0))
    state = policy.initial_state(1)
    state.conf_hyp[0, 0] = 3 * policy.lattice.n_cells + _flat((3, 4, 2))
    state.conf_lq[0, 0] = np.log(20 / 2)
    policy._rebuild(state, 0)
    assert state.source_floor[0] == pytest.approx(np.log(5.0))


def test_a_zero_that_a_miss_explains_costs_a_hypothesis_the_miss_probability():
    """Soft zeros with misses (``belief.scores(miss=...)``): a hypothesis that explains no reading
    and would read far above a zero keeps the miss probability of its q range (two tracked
    bounds), not 1e-3 of the range; without misses it keeps the 1e-3."""
    cfg = B.BeliefConfig()
    q_lo, q_hi = cfg.log_q_range
    inside = q_lo + 2.0  # a bound on log q inside the prior's range
    st = B.Stats.empty(1, 4)
    st.zb1[0] = [B.NEG, -inside, 100.0, 100.0]  # no bound; one inside; one far below the prior; two far below
    st.zb2[0] = [B.NEG, B.NEG, B.NEG, 90.0]
    args = (st, np.array([0]), np.zeros(1), np.zeros(1), cfg, np.log(0.05))
    with_miss, _ = B.scores(*args, miss=0.05)
    without, _ = B.scores(*args)
    width = q_hi - q_lo
    assert with_miss[0, 0] == pytest.approx(np.log(width)) and without[0, 0] == pytest.approx(np.log(width))
    assert without[0, 1] == pytest.approx(np.log(inside - q_lo))
    assert with_miss[0, 1] == pytest.approx(np.log(inside - q_lo + 0.05 * (q_hi - inside)), rel=1e-5)
    assert with_miss[0, 2] == pytest.approx(np.log(0.05 * width), rel=1e-5)
    assert with_miss[0, 3] == pytest.approx(np.log(0.05 ** 2 * width), rel=1e-5)
    assert without[0, 2] == pytest.approx(np.log(1e-3)) and without[0, 3] == pytest.approx(np.log(1e-3))


def test_peak_is_each_hypothesis_largest_log_g_over_the_grid():
    """``PlumeLattice.peak``: the largest log g of every hypothesis over the grid's cells (a
    small grid, brute force), -inf where its plume never enters the grid (the last downwind
    plane)."""
    shape = (6, 5, 4)
    lattice = B.PlumeLattice(shape, 1.0, "briggs_rural", 0.0)
    every = lattice.table.take(lattice.base(lattice.coords)[:, None] + lattice.offsets[None, :])  # (cells, hyp)
    assert np.array_equal(lattice.peak(), every.max(axis=0))
    last_plane = lattice.coords[np.arange(lattice.n_hyp) % lattice.n_cells][:, 0] == shape[0] - 1
    assert np.isneginf(lattice.peak()[last_plane]).all() and np.isfinite(lattice.peak()[~last_plane]).all()


def test_a_positive_reading_outside_a_hypothesis_own_footprint_is_not_explained_by_it():
    """``fold_positive(reach=...)``: a reading where a hypothesis's log g lies further below its
    own peak than the reach counts as not reaching it (no residual cluster); inside the reach it
    folds as without one."""
    lattice = B.PlumeLattice(SHAPE, 1.0, "briggs_rural", 0.0)
    h = 3 * lattice.n_cells + _flat((2, 8, 1))  # class D, near the upwind edge, 1 m up
    near, far = np.array([[3, 8, 1]]), np.array([[15, 8, 1]])
    drop = lattice.peak()[h] - lattice.log_g_at(far[0], np.array(h))
    assert drop > 2.0 and lattice.peak()[h] - lattice.log_g_at(near[0], np.array(h)) < 1.0
    reach = -np.array([float(drop) - 1.0], np.float32)  # excludes the far cell, keeps the near one
    for cell, explained in ((near, True), (far, False)):
        gated, plain = B.Stats.empty(1, lattice.n_hyp), B.Stats.empty(1, lattice.n_hyp)
        B.fold_positive(lattice, gated, np.array([0]), cell, np.array([0.0], np.float32), reach=reach)
        B.fold_positive(lattice, plain, np.array([0]), cell, np.array([0.0], np.float32))
        assert np.isfinite(plain.lo[0, h])
        assert np.isfinite(gated.lo[0, h]) == explained
        if explained:
            assert gated.lo[0, h] == plain.lo[0, h] and gated.n[0, h] == plain.n[0, h] == 1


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
    state.floor_log[0] = 0.0
    reach = policy._footprint_reach(state, np.array([0]), np.array([0.0]))[0]  # a reading at the smallest positive one
    assert reach == pytest.approx(np.log(1e-3) - np.log1p(float(Z_BOUND) * 0.10) - B.DELTA)
    x, y, z = dataset.grid.points()
    checked, tightest = 0, np.inf
    for m in dataset.split_ids("test"):
        sources = dataset.sources(int(m))
        fields = [single_plume(s, x, y, z, dataset.config.scheme, dataset.config.wind_direction).ravel()
                  for s in sources]
        total = np.sum(fields, axis=0)
        readable = total * (1 + float(Z_BOUND) * sensor.noise_high) >= sensor.relative_floor * total.max()
        for s, field in zip(sources, fields):
            h = STABILITY_CLASSES.index(s.stability) * nc + _flat((int(s.x), int(s.y), int(s.height)))
            cells = np.flatnonzero(readable & (field >= np.exp(-B.DELTA) * total))
            log_g = lattice.log_g_at(lattice.coords[cells], np.full(len(cells), h))
            margin = log_g - (lattice.peak()[h] + reach)
            assert (margin >= -1e-4).all(), f"map {m}"
            checked, tightest = checked + len(cells), min([tightest, *margin.tolist()])
    assert checked > 500
    assert tightest < 2.0  # the gate is not vacuous: some true readings lie near its edge
