"""The source head (learner.source_head): its loss by hand, that it leaves the other weights as
they were, and that training lowers it where the sources are learnable."""

import csv

import numpy as np
import pytest
import torch
from tests.training.test_training_loop import ROLLOUT, _config

from plumetrace.errors import PlumetraceError
from plumetrace.learning.config import LearnerConfig
from plumetrace.learning.networks import QNetwork
from plumetrace.learning.qlearner import source_cross_entropy
from plumetrace.training import train


def _net(axes=()):
    return QNetwork(
        2, 5, hidden=4, embed=3, action_embed=2, recurrent=True, action_input=True, shared=True, source_axes=axes
    )


def test_the_head_leaves_the_other_weights_as_they_were():
    plain, headed = _net().state_dict(), _net((3, 2, 2)).state_dict()
    assert set(headed) - set(plain) == {"src_w", "src_b"} and headed["src_w"].shape == (1, 4, 7)
    assert all(torch.equal(plain[k], headed[k]) for k in plain)


def test_source_loss_by_hand():
    net = _net((3, 2, 2))
    y = torch.randn(2, 1, 2, 4)  # N, B, T, H
    sources = torch.tensor([[[[2, 1, 0], [0, 0, 1]], [[-1, -1, -1], [1, 0, 0]]]])  # (B, T, M, 3)
    logits = net.source_logits(y)
    expected = []
    for t, unfound in ((0, [0, 1]), (1, [1])):
        for axis, (lo, hi) in enumerate(((0, 3), (3, 5), (5, 7))):
            logp = torch.log_softmax(logits[:, 0, t, lo:hi], dim=-1)  # (N, size)
            ce = -torch.stack([logp[:, sources[0, t, m, axis]] for m in unfound]).mean(dim=0)  # per agent
            expected.append(ce.mean())
    assert torch.allclose(source_cross_entropy(net, y, sources), torch.stack(expected).mean())
    found = torch.full_like(sources, -1)  # nothing left to find: no loss
    assert float(source_cross_entropy(net, y, found).detach()) == 0.0


def test_source_head_needs_the_lstm_and_the_rollout_path(tmp_path, tiny_maps):
    with pytest.raises(PlumetraceError, match="source_head"):
        LearnerConfig(recurrent=False, source_head=1.0)
    with pytest.raises(PlumetraceError, match="rollout"):
        train(_config(tiny_maps, **{"learner.source_head": 1.0}), tmp_path / "replay", progress=False)


def test_training_lowers_the_source_loss(tmp_path, tiny_maps):
    # the tiny dataset's one training map: the source sits in the same cell in every episode
    sets = {**ROLLOUT, "train.fresh_maps": 0, "learner.source_head": 1.0, "train.log_every": 2, "learner.lr": 0.01}
    sets["train.episodes"] = 400
    train(_config(tiny_maps, **sets), tmp_path / "run", progress=False)
    with open(tmp_path / "run" / "metrics.csv") as f:
        losses = [float(r["train/source_loss"]) for r in csv.DictReader(f) if r.get("train/source_loss")]
    assert len(losses) >= 6
    assert np.mean(losses[-3:]) < 0.5 * np.mean(losses[:2])
