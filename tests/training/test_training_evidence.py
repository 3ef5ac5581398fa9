"""Evidence features through the trainer: the features the training actor fed the network are the
ones a fresh policy computes from the same observations (the evaluation's path), and a model file
trained with them plays a suite."""

import numpy as np
from tests.training.test_training_loop import ROLLOUT, _config

from plumetrace.evaluation.runner import run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.learning.policy import QPolicy, load_policy
from plumetrace.scenarios import load
from plumetrace.training.loop import Trainer

EVIDENCE = {**ROLLOUT, "learner.evidence_top": 2, "train.val_every": 0}


def test_training_and_evaluation_compute_the_same_features(tmp_path, tiny_maps):
    trainer = Trainer(_config(tiny_maps, **EVIDENCE), tmp_path / "run", progress=False)
    episodes, records = trainer.episodes, []
    step = episodes.step

    def recording(state):
        observation, start = episodes.core.observation(state.env), state.episode_start.copy()
        out = step(state)
        records.append((observation, start, out.feats.copy()))
        return out

    episodes.step = recording
    result = trainer.run(stop_after_updates=8)  # through a fresh map pool and episode ends
    assert result.updates >= 8 and any(start.any() and not start.all() for _, start, _ in records)
    policy = QPolicy(trainer.learner.policy_network, trainer.task, trainer.features, mask_invalid=True)
    memory = policy.initial_state(len(records[0][0]))
    for observation, start, feats in records:
        got, masks = policy.inputs(observation, memory, start)
        assert np.array_equal(got, feats)
        _, memory = policy.act_features(got, masks, memory, start, observation)
    names = trainer.features.names(2)
    assert names.count("a0.ev1_dz") == 1 and trainer.n_features == len(names)


def test_a_model_with_evidence_features_plays_a_suite(tmp_path, tiny_maps):
    trainer = Trainer(_config(tiny_maps, **EVIDENCE), tmp_path / "run", progress=False)
    trainer.run(stop_after_updates=4)
    dataset = load(tiny_maps)
    suite = make_suite(dataset, n_episodes=6, n_agents=2, max_steps=20, seed=0)
    policy = load_policy(tmp_path / "run" / "final.pt", trainer.task)
    assert policy.features.evidence_top == 2
    result = run_suite(policy, suite, dataset, batch_size=4, progress=False)
    assert len(result.success) == 6
