"""The rollout collector through the loop: determinism, fresh map pools that never hold a test
map, training under faults, and a small learning test."""

import numpy as np
import pytest
from tests.training.test_training_loop import ROLLOUT, _config, _rows

from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, load
from plumetrace.training import train
from plumetrace.training.data import fresh_maps
from plumetrace.training.loop import Trainer


def test_fresh_maps_never_hold_a_test_split_map():
    ds = generate(GeneratorConfig(grid=GridConfig(4, 4, 1), n_sources=1, n_maps=2, n_train=1, seed=3))
    same_seed = fresh_maps(ds, 2, seed=3)  # the same generator and seed would redraw the test map
    assert same_seed.n_maps == 1 and np.array_equal(same_seed.cells[0], ds.cells[0])
    test = ds.split_ids("test")[0]
    for seed in range(20):
        pool = fresh_maps(ds, 50, seed)
        clash = (
            (pool.cells == ds.cells[test]).all(axis=(1, 2))
            & (pool.stabilities == ds.stabilities[test]).all(1)
            & (pool.emission_rates == ds.emission_rates[test]).all(1)
            & (pool.wind_speeds == ds.wind_speeds[test]).all(1)
        )
        assert not clash.any()


def test_rollout_path_is_deterministic(tmp_path, tiny_maps):
    # resume on the rollout path: test_training_loop.test_resume_continues_as_uninterrupted[rollout]
    full = train(_config(tiny_maps, **ROLLOUT), tmp_path / "full", progress=False)
    again = train(_config(tiny_maps, **ROLLOUT), tmp_path / "again", progress=False)
    assert full.updates > 20 and again.updates == full.updates
    assert _rows(tmp_path / "full") == _rows(tmp_path / "again")


def test_fresh_map_training_never_plays_a_test_map(tmp_path, tiny_maps):
    ds = load(tiny_maps)
    test = ds.split_ids("test")[0]
    trainer = Trainer(_config(tiny_maps, **ROLLOUT), tmp_path / "run", progress=False)
    state, episodes = trainer.state, trainer.episodes
    seeds, step = [state.map_seed], episodes.step

    def checked_step(state):  # every joint step the loop takes, on the pool in use then
        pool, rows = episodes.core.dataset, state.env.map_index
        played = pool.cells[episodes.core.map_ids[rows]]  # (E, M, 3)
        assert not (
            (played == ds.cells[test]).all(axis=(1, 2))
            & (pool.stabilities[rows] == ds.stabilities[test]).all(1)
            & (pool.emission_rates[rows] == ds.emission_rates[test]).all(1)
        ).any()
        if state.map_seed != seeds[-1]:
            seeds.append(state.map_seed)
        return step(state)

    episodes.step = checked_step
    trainer.run(stop_after_updates=48)  # through several pool renewals (fresh_every = 5 rollouts)
    if state.map_seed != seeds[-1]:  # a renewal after the last rollout
        seeds.append(state.map_seed)
    assert state.iterations >= 11 and None not in seeds
    assert len(seeds) - 1 == state.iterations // 5  # a fresh pool after every 5th rollout


@pytest.mark.parametrize(
    "algo",
    [
        "addrqn",
        pytest.param("dqn", marks=pytest.mark.slow),
        pytest.param("drqn", marks=pytest.mark.slow),
        pytest.param("ddrqn", marks=pytest.mark.slow),
        pytest.param("adrqn", marks=pytest.mark.slow),
    ],
)
def test_rollout_path_solves_the_tiny_grid(tmp_path, tiny_maps, algo):
    from tests.training.test_training_solves import _solve

    sets = [
        'train.experience="rollout"',
        "train.rollout_len=8",
        "train.minibatches=2",
        "learner.shared=true",
        "learner.layer_norm=true",
        "learner.reward_scale=0.1",
        "train.n_envs=64",
        "train.episodes=3000",
        "train.eps_decay=200.0",
    ]
    _, success, steps = _solve(tmp_path, tiny_maps, algo, 3000, extra=sets)
    assert success >= 0.95 and steps <= 6.0


def test_training_under_failures_with_fault_features(tmp_path, tiny_maps):
    from plumetrace.learning.policy import load_policy

    sets = {**ROLLOUT, "train.faults": '"failures"', "learner.fault_features": "true"}
    trainer = Trainer(_config(tiny_maps, **sets), tmp_path / "run", progress=False)
    assert trainer.val_suite.fail_steps is not None and (trainer.val_suite.fail_steps > 0).sum(axis=1).max() == 1
    run, actor = trainer.state, trainer.episodes.actor
    for _ in range(3):
        trainer.collector.learn(run, trainer.collector.collect(run))
    state = run.env
    feats, _ = actor.inputs(trainer.episodes.core.observation(state), run.memory, run.episode_start, state)
    n_feats = feats.shape[1]
    alive = feats[:, n_feats - 1 - 4 : n_feats - 1 - 2]  # the alive flags sit before the ages and the found count
    assert np.array_equal(alive, state.alive.astype(np.float32))
    result = train(_config(tiny_maps, **sets), tmp_path / "full", progress=False)
    policy = load_policy(result.out / "best.pt", trainer.task)
    assert policy.features.faults and result.updates > 0
