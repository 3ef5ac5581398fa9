"""Small learning tests: every preset learns a tiny grid far better than chance."""

import numpy as np
import pytest

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.evaluation.runner import run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.learning.policy import load_policy
from plumetrace.policies.base import TaskInfo
from plumetrace.scenarios import load
from plumetrace.training import train
from plumetrace.training.config import run_config


def _solve(tmp_path, tiny_maps, algo, episodes, extra=()):
    config = run_config(
        algo,
        "tiny",
        n_agents=1,
        seed=0,
        overrides=[
            f'train.dataset="{tiny_maps}"',
            f"train.episodes={episodes}",
            "train.val_every=50",
            "train.val_episodes=32",
            "train.eps_decay=40.0",
            "train.n_envs=16",
            *extra,
        ],
    )
    result = train(config, tmp_path / algo, progress=False)
    ds = load(tiny_maps)
    suite = make_suite(ds, n_episodes=64, n_agents=1, max_steps=30, split="train", seed=5, dataset_label=tiny_maps)
    task = TaskInfo.from_core(PlumeCore(ds, EnvConfig(n_agents=1, max_steps=30)))
    policy = load_policy(tmp_path / algo / "best.pt", task, np.random.default_rng(0))
    res = run_suite(policy, suite, ds, progress=False)
    return result, res.success.mean(), res.steps.mean()


def test_addrqn_solves_tiny_grid(tmp_path, tiny_maps):
    _, success, steps = _solve(tmp_path, tiny_maps, "addrqn", 400)
    # a random walk on this grid: about 50% success within 30 steps and 20 mean steps
    assert success >= 0.95 and steps <= 6.0


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["dqn", "drqn", "ddrqn", "adrqn"])
def test_every_preset_solves_tiny_grid(tmp_path, tiny_maps, algo):
    # DQN has no memory and needs more episodes (400 was enough only by luck of the noise draws)
    _, success, steps = _solve(tmp_path, tiny_maps, algo, 600 if algo == "dqn" else 400)
    assert success >= 0.95 and steps <= 6.0
