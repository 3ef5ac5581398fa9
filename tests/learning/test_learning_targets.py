"""Q-target arithmetic on hand-built tensors, and the epsilon schedule."""

import math

import pytest
import torch

from plumetrace.learning.qlearner import epsilon_at
from plumetrace.learning.targets import bootstrap_values, n_step_targets


def test_double_takes_target_value_of_online_argmax():
    online = torch.tensor([[1.0, 5.0, 2.0]])
    target = torch.tensor([[9.0, 3.0, 4.0]])
    assert bootstrap_values(online, target, double=True).item() == 3.0  # online picks a=1
    assert bootstrap_values(online, target, double=False).item() == 9.0  # max of target


def test_mask_excludes_illegal_moves_from_both():
    online = torch.tensor([[1.0, 5.0, 2.0]])
    target = torch.tensor([[9.0, 3.0, 4.0]])
    mask = torch.tensor([[False, False, True]])
    assert bootstrap_values(online, target, True, mask).item() == 4.0
    assert bootstrap_values(online, target, False, mask).item() == 4.0


def test_terminal_not_bootstrapped_truncated_bootstrapped():
    r = torch.tensor([[-1.0, -1.0, 10.0]])
    v = torch.tensor([[2.0, 3.0, 100.0]])
    valid = torch.ones(1, 3, dtype=torch.bool)
    term = torch.tensor([[False, False, True]])
    y = n_step_targets(r, term, term, valid, v, gamma=0.5, n=1)
    assert torch.allclose(y, torch.tensor([[-1.0 + 0.5 * 2.0, -1.0 + 0.5 * 3.0, 10.0]]))
    # the same last step truncated (cap) instead: bootstrapped from its next state
    trunc_end = torch.tensor([[False, False, True]])
    y = n_step_targets(r, torch.zeros_like(term), trunc_end, valid, v, gamma=0.5, n=1)
    assert y[0, 2].item() == pytest.approx(10.0 + 0.5 * 100.0)


def test_n_step_sums_and_stops_at_episode_end():
    r = torch.tensor([[1.0, 2.0, 4.0, 8.0]])
    v = torch.tensor([[10.0, 20.0, 30.0, 40.0]])
    term = torch.tensor([[False, False, True, False]])
    valid = torch.tensor([[True, True, True, False]])
    g = 0.5
    y = n_step_targets(r, term, term, valid, v, gamma=g, n=2)
    assert y[0, 0].item() == pytest.approx(1 + g * 2 + g * g * 20.0)  # two rewards, then V after step 1
    assert y[0, 1].item() == pytest.approx(2 + g * 4)  # step 2 terminates: no bootstrap
    assert y[0, 2].item() == pytest.approx(4)
    assert y[0, 3].item() == 0.0  # invalid position


def test_n_step_bootstraps_at_window_end():
    r = torch.tensor([[1.0, 1.0]])
    v = torch.tensor([[5.0, 7.0]])
    f = torch.zeros(1, 2, dtype=torch.bool)
    y = n_step_targets(r, f, f, torch.ones(1, 2, dtype=torch.bool), v, gamma=0.5, n=3)
    assert y[0, 0].item() == pytest.approx(1 + 0.5 * 1 + 0.25 * 7.0)
    assert y[0, 1].item() == pytest.approx(1 + 0.5 * 7.0)


def test_epsilon_schedule():
    assert epsilon_at(0, 10, 1.0, 0.05, 100.0) == 1.0
    assert epsilon_at(9, 10, 1.0, 0.05, 100.0) == 1.0
    assert epsilon_at(10, 10, 1.0, 0.05, 100.0) == pytest.approx(1.0)
    assert epsilon_at(110, 10, 1.0, 0.05, 100.0) == pytest.approx(0.05 + 0.95 * math.exp(-1))
    assert epsilon_at(10**6, 10, 1.0, 0.05, 100.0) == pytest.approx(0.05)
