"""Sequence replay sampling and the Q-network's inputs."""

import numpy as np
import torch

from plumetrace.learning.networks import NO_ACTION, QNetwork
from plumetrace.training.replay import SequenceReplay


def _filled_replay(E=3, C=20, N=2, F=4, steps=30, seed=0):
    rng = np.random.default_rng(seed)
    rep = SequenceReplay(E, C, N, F)
    t = np.zeros(E, dtype=np.int32)
    episode = np.zeros(E)
    for step in range(steps):
        end = rng.random(E) < 0.2
        obs = np.stack([np.full(F, 1000 * e + step, dtype=np.float32) for e in range(E)])
        obs[:, 1] = episode  # column 1: episode number of the row
        obs[:, 2] = t  # column 2: step within the episode
        nxt = obs + 0.5
        rep.add(
            obs,
            np.full((E, N), NO_ACTION),
            rng.integers(6, size=(E, N)),
            -np.ones(E),
            end & (rng.random(E) < 0.5),
            end,
            nxt,
            np.ones((E, N, 6), bool),
            t,
        )
        t = np.where(end, 0, t + 1)
        episode = episode + end
    return rep


def test_shapes_and_no_unmasked_boundary_crossing():
    rep = _filled_replay()
    b = rep.sample(batch=64, seq_len=6, burn_in=2, rng=np.random.default_rng(1))
    N, B, L = 2, 64, 8
    assert b.obs.shape == (N, B, L + 1, 4)
    assert b.prev_action.shape == (N, B, L + 1)
    for t in (b.action, b.reward, b.terminated, b.end, b.valid, b.loss_mask):
        assert t.shape == (N, B, L)
    assert b.next_mask.shape == (N, B, L, 6)
    ep = b.obs[..., 1].numpy()
    valid = b.valid.numpy()
    for a in range(N):
        for i in range(B):
            v = valid[a, i]
            assert v[0]
            k = np.flatnonzero(v)
            assert (np.diff(k) == 1).all()  # valid steps are a prefix
            assert (ep[a, i, k] == ep[a, i, 0]).all()  # all from one episode
            # ends only at the last valid step; time stamps consecutive (no ring wrap inside)
            assert not b.end[a, i, k[:-1]].any()
            stamp = b.obs[a, i, k, 0].numpy() % 1000
            assert (np.diff(stamp) == 1).all()
            # the input after the last valid step is that transition's stored next observation
            assert b.obs[a, i, k[-1] + 1, 0].item() % 1000 == stamp[-1] + 0.5
    assert (b.loss_mask.numpy() <= valid).all()


def test_burn_in_masks_leading_steps_unless_window_starts_an_episode():
    rep = _filled_replay(steps=60)
    b = rep.sample(batch=256, seq_len=4, burn_in=3, rng=np.random.default_rng(2))
    lm, v = b.loss_mask.numpy(), b.valid.numpy()
    starts_episode = b.obs[..., 0, 2].numpy() == 0
    assert (lm[~starts_episode][:, :3] == False).all()  # noqa: E712
    assert (lm[starts_episode] == v[starts_episode]).all()


def _net(action_input, recurrent=True):
    return QNetwork(2, 5, hidden=8, embed=6, action_embed=4, recurrent=recurrent, action_input=action_input, seed=0)


def test_action_input_flag_changes_the_input():
    x = torch.randn(2, 3, 4, 5)
    a1 = torch.zeros(2, 3, 4, dtype=torch.long)
    a2 = torch.full((2, 3, 4), 3, dtype=torch.long)
    with_a = _net(True)
    assert with_a.embed(x, a1).shape[-1] == 6 + 4
    assert not torch.allclose(with_a(x, a1)[0], with_a(x, a2)[0])
    without = _net(False)
    assert without.embed(x, a1).shape[-1] == 6
    assert torch.equal(without(x, a1)[0], without(x, a2)[0])


def test_step_by_step_equals_sequence_and_agents_are_separate():
    for recurrent, batch in ((True, 3), (True, 600), (False, 3)):
        net = _net(True, recurrent)
        x = torch.randn(2, batch, 5, 5)
        a = torch.randint(0, 7, (2, batch, 5))
        q_seq, _ = net(x, a)
        state = net.initial_state(batch)
        steps = []
        for t in range(5):
            q, state = net.step(x[:, :, t], a[:, :, t], state)
            steps.append(q)
        assert torch.allclose(torch.stack(steps, 2), q_seq, atol=1e-5)
    net = _net(True)
    x = torch.randn(2, 1, 3, 5)
    a = torch.zeros(2, 1, 3, dtype=torch.long)
    q0, _ = net(x, a)
    x2 = x.clone()
    x2[1] += 1.0  # change agent 1's input only
    q1, _ = net(x2, a)
    assert torch.equal(q0[0], q1[0]) and not torch.equal(q0[1], q1[1])
