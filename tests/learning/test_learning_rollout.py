"""The rollout path's learner: Q(lambda) arithmetic, shared networks, the wind frame, visit and
fault features (the rollout collector itself: tests/training/test_training_rollout.py)."""

import numpy as np
import pytest
import torch

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.features import FeatureSpec
from plumetrace.learning.frame import WindFrame
from plumetrace.learning.networks import QNetwork
from plumetrace.learning.policy import QPolicy
from plumetrace.learning.targets import lambda_returns
from plumetrace.physics import Source
from plumetrace.policies.base import TaskInfo
from plumetrace.scenarios import GridConfig
from plumetrace.scenarios.dataset import from_sources

R = torch.tensor([1.0, 2.0, 3.0, 4.0])
V = torch.tensor([10.0, 20.0, 30.0, 40.0])
NO = torch.zeros(4, dtype=torch.bool)


def _flags(*at):
    out = NO.clone()
    out[list(at)] = True
    return out


def test_lambda_returns_by_hand():
    # gamma 0.5, lambda 0.5, no episode end: G3 = 4 + .5 * 40; G2 = 3 + .5 (.5 G3 + .5 * 30) ...
    g = lambda_returns(R, NO, NO, V, gamma=0.5, lam=0.5)
    assert torch.allclose(g, torch.tensor([6.28125, 11.125, 16.5, 24.0]))
    # lambda 0: one-step targets; lambda 1: discounted return bootstrapped at the rollout's end
    assert torch.allclose(lambda_returns(R, NO, NO, V, 0.5, 0.0), R + 0.5 * V)
    assert torch.allclose(lambda_returns(R, NO, NO, V, 0.5, 1.0)[0], torch.tensor(1 + 1 + 0.75 + 0.5 + 2.5))


def test_lambda_returns_terminal_and_truncated_inside_a_rollout():
    term = lambda_returns(R, _flags(1), _flags(1), V, 0.5, 0.5)  # terminated at step 1: G1 = r1
    assert torch.allclose(term, torch.tensor([1 + 0.5 * (0.5 * 2 + 0.5 * 10), 2.0, 16.5, 24.0]))
    cut = lambda_returns(R, NO, _flags(1), V, 0.5, 0.5)  # truncated at 1: G1 = r1 + gamma V1
    assert torch.allclose(cut, torch.tensor([1 + 0.5 * (0.5 * 12 + 0.5 * 10), 12.0, 16.5, 24.0]))
    # batch axes broadcast: two rows at once give each row's own returns
    both = lambda_returns(
        torch.stack([R, R]),
        torch.stack([_flags(1), NO]),
        torch.stack([_flags(1), _flags(1)]),
        torch.stack([V, V]),
        0.5,
        0.5,
    )
    assert torch.allclose(both, torch.stack([term, cut]))


def test_shared_and_per_agent_networks_agree_when_weights_are_tied():
    for recurrent in (True, False):
        shared = QNetwork(
            3,
            7,
            hidden=8,
            embed=6,
            action_embed=4,
            recurrent=recurrent,
            action_input=True,
            seed=1,
            shared=True,
            layer_norm=True,
        )
        with torch.no_grad():
            shared.agent_emb.normal_()
        per = QNetwork(
            3, 7, hidden=8, embed=6, action_embed=4, recurrent=recurrent, action_input=True, seed=2, layer_norm=True
        )
        with torch.no_grad():  # tie: every agent gets the shared weights; the agent index lives in the bias
            for name, p in per.named_parameters():
                if name == "obs_b":
                    p.copy_(shared.obs_b + shared.agent_emb)
                elif name.startswith("lstms."):
                    p.copy_(dict(shared.named_parameters())["lstms.0." + name.split(".", 2)[2]])
                else:
                    p.copy_(dict(shared.named_parameters())[name].expand_as(p))
        x = torch.randn(3, 5, 4, 7)
        a = torch.randint(0, 7, (3, 5, 4))
        q_shared, _ = shared(x, a)
        q_per, _ = per(x, a)
        assert torch.allclose(q_shared, q_per, atol=1e-5)
        assert not torch.allclose(q_shared[0], q_shared[1])  # the agent index tells agents apart
        start = torch.zeros(5, 4, dtype=torch.bool)
        q_unroll, _ = shared.unroll(x, a, start, shared.initial_state(5))
        assert torch.allclose(q_unroll, q_shared, atol=1e-5)


def test_unroll_resets_the_state_at_episode_starts():
    net = QNetwork(2, 5, hidden=8, embed=6, action_embed=4, recurrent=True, action_input=True, seed=0, shared=True)
    x, a = torch.randn(2, 3, 6, 5), torch.randint(0, 7, (2, 3, 6))
    start = torch.zeros(3, 6, dtype=torch.bool)
    start[:, 3] = True
    q, _ = net.unroll(x, a, start, net.initial_state(3))
    q_tail, _ = net(x[:, :, 3:], a[:, :, 3:])  # a fresh sequence from step 3
    assert torch.allclose(q[:, :, 3:], q_tail, atol=1e-5)


def _scene(turns: int, n: int = 8):
    """Two sources, and starts, on an n^3 grid; everything turned by ``turns`` quarter turns."""
    cells = np.array([[1, 2, 1], [5, 6, 0]])
    starts = np.array([[[0, 7, 2], [6, 1, 3]]])

    def turn(c):
        c = c.copy()
        for _ in range(turns):
            c[..., 0], c[..., 1] = (n - 1) - c[..., 1], c[..., 0].copy()
        return c

    cells, starts = turn(cells), turn(starts)
    sources = [
        Source(x=float(c[0]), y=float(c[1]), height=float(c[2]), emission_rate=10.0, wind_speed=4.0, stability=s)
        for c, s in zip(cells, "BD")
    ]
    return from_sources(sources, GridConfig(n, n, n), wind_direction=90.0 * turns), starts


def test_wind_frame_makes_a_turned_map_look_the_same():
    runs = []
    for turns in range(4):
        ds, starts = _scene(turns)
        core = PlumeCore(ds, EnvConfig(n_agents=2, max_steps=50))
        task = TaskInfo.from_core(core)
        net = QNetwork(2, 28, hidden=8, embed=6, action_embed=4, recurrent=True, action_input=True, seed=0, shared=True)
        policy = QPolicy(
            net,
            task,
            FeatureSpec(wind_frame=True, delta=True, visits=True),
            mask_invalid=True,
            epsilon=0.3,
            rng=np.random.default_rng(1),
        )
        rng = np.random.default_rng(0)
        state = core.reset(1, rng, starts=starts)
        memory, start, feats, world = policy.initial_state(1), np.ones(1, dtype=bool), [], []
        for _ in range(12):
            obs = core.observation(state)
            f, _ = policy.inputs(obs, memory, start, state)
            actions, memory = policy.act(obs, memory, start)
            feats.append(f)
            world.append(actions)
            core.step(state, actions, rng)
            start = np.zeros(1, dtype=bool)
        runs.append((np.concatenate(feats), np.concatenate(world)))
    for turns in range(1, 4):
        assert np.array_equal(runs[turns][0], runs[0][0])  # every learner input, step by step
        frame = WindFrame(90.0 * turns, (8, 8, 8))
        assert np.array_equal(runs[turns][1], frame.world_action[runs[0][1]])  # its moves, turned
    assert not np.array_equal(runs[1][1], runs[0][1])


def test_wind_frame_turns_cells_and_moves_consistently():
    for heading in (0, 90, 180, 270, 100):
        frame = WindFrame(heading, (6, 4, 3))
        cells = np.stack(np.meshgrid(range(6), range(4), range(3), indexing="ij"), -1).reshape(-1, 3)
        turned = frame.cells(cells)
        assert (turned >= 0).all() and (turned < np.array(frame.grid_shape)).all()
        assert len(np.unique(turned, axis=0)) == len(cells)  # a bijection onto the frame's grid
        from plumetrace.envs.core import MOVES

        for a in range(6):  # a world move seen in the frame is the frame move it came from
            start, end = np.array([[2, 1, 1]]), np.array([[2, 1, 1]]) + MOVES[frame.world_action[a]]
            assert np.array_equal(frame.cells(end) - frame.cells(start), MOVES[a][None])
        moves = np.arange(6)
        assert np.array_equal(frame.to_frame(frame.to_world(moves)), moves)  # a teacher's moves map back


def test_visit_features_mark_moves_into_visited_or_off_grid_cells():
    from plumetrace.envs.features import mark_visited, neighbour_visits

    visited = mark_visited(np.zeros((1, 27), dtype=bool), np.array([[[1, 1, 1], [2, 1, 1]]]), (3, 3, 3))
    v = neighbour_visits(visited, np.array([[[1, 1, 1], [0, 0, 0]]]), (3, 3, 3)).reshape(2, 6)
    assert v[0].tolist() == [1, 0, 0, 0, 0, 0]  # agent 0: only +x leads to a visited cell (agent 1's)
    assert v[1].tolist() == [0, 1, 0, 1, 0, 1]  # agent 1 in a corner: -x, -y, -z leave the grid
    turned = neighbour_visits(visited, np.array([[[1, 1, 1], [0, 0, 0]]]), (3, 3, 3), move_order=[2, 3, 1, 0, 4, 5])
    assert turned.reshape(2, 6)[0].tolist() == [0, 0, 0, 1, 0, 0]  # in a frame where move 3 is world +x


def test_visit_reach_reports_the_searched_share_of_the_corridor_ahead():
    from plumetrace.envs.features import mark_visited, neighbour_visits

    visited = mark_visited(np.zeros((1, 125), dtype=bool), np.array([[[2, 2, 2], [4, 2, 2]]]), (5, 5, 5))
    v = neighbour_visits(visited, np.array([[[1, 2, 2]]]), (5, 5, 5), reach=3).reshape(12)
    assert v[:6].tolist() == [1, 0, 0, 0, 0, 0]  # +x neighbour (2,2,2) visited
    assert v[6] == 0.5  # +x at 2 and 3 cells: (3,2,2) no, (4,2,2) yes
    assert v[7] == 1.0  # -x at 2 and 3 cells: both off the grid
    assert FeatureSpec(found_count=True, delta=True, visits=True, visit_reach=3).size(2) == 2 * (6 + 2 + 12) + 1


def test_visit_global_reports_the_searched_share_of_each_half_grid():
    from plumetrace.envs.core import MOVES
    from plumetrace.envs.features import neighbour_visits

    rng = np.random.default_rng(5)
    grid = (4, 5, 3)
    visited = rng.random((2, 60)) < 0.4
    cells = np.array([[[0, 2, 1], [3, 4, 0]], [[1, 1, 2], [2, 0, 1]]])
    half = neighbour_visits(visited, cells, grid, reach=2, half=True).reshape(2, 2, 18)[..., 12:]
    cube, coords = visited.reshape((2,) + grid), np.indices(grid)
    for e in range(2):
        for i in range(2):
            for m, move in enumerate(MOVES):
                axis = int(np.flatnonzero(move)[0])
                beyond = (coords[axis] - cells[e, i, axis]) * move[axis] > 0  # the cells past the drone's plane
                expected = cube[e][beyond].mean() if beyond.any() else 1.0
                assert half[e, i, m] == pytest.approx(expected), (e, i, m)
    assert "a1.visit_half5" in FeatureSpec(visits=True, visit_reach=4, visit_global=True).names(2)


def test_fault_features_read_alive_flags_and_ages_and_default_to_all_well():
    from plumetrace.envs.features import AGE_HORIZON, fault_features

    n = 2
    plain = np.zeros((1, 4 * n + 1))
    assert np.array_equal(fault_features(plain, n), [[1, 1, 0, 0]])
    faulty = np.zeros((1, 6 * n + 1))
    faulty[0, 8:12] = [1, 0, 3, 40]  # drone 1 failed; drone 0's message is 3 steps old, drone 1's 40
    assert np.allclose(fault_features(faulty, n), [[1, 0, 3 / AGE_HORIZON, 1.0]])
    assert FeatureSpec(found_count=True, faults=True).size(n) == FeatureSpec(found_count=True).size(n) + 4
