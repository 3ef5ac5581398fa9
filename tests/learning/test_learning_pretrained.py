"""The committed pretrained model loads and plays the evaluation protocol (fresh-clone check)."""

from pathlib import Path

import numpy as np
import pytest

from plumetrace.envs.features import FeatureSpec
from plumetrace.evaluation.runner import run_suite, suite_task
from plumetrace.evaluation.suite import make_suite
from plumetrace.learning.checkpoint import load_model, save_model
from plumetrace.learning.policy import load_policy
from plumetrace.learning.qlearner import saved_features
from plumetrace.scenarios import default_dataset

MODEL = Path(__file__).resolve().parents[2] / "models" / "addrqn-fast-n2" / "model.pt"


@pytest.mark.skipif(not MODEL.is_file(), reason="no pretrained model in this checkout")
def test_pretrained_addrqn_plays_a_suite():
    assert MODEL.stat().st_size < 5 * 2**20
    model = load_model(MODEL)
    assert (
        model["n_agents"] == 2
        and model["learner"]["recurrent"]
        and model["learner"]["double"]
        and model["learner"]["action_input"]
    )
    dataset = default_dataset()
    suite = make_suite(dataset, n_episodes=6, n_agents=2, max_steps=20, seed=1)
    policy = load_policy(MODEL, suite_task(suite, dataset), np.random.default_rng(0))
    res = run_suite(policy, suite, dataset, progress=False)
    assert res.n_episodes == 6 and (res.steps <= 20).all()


@pytest.mark.skipif(not MODEL.is_file(), reason="no pretrained model in this checkout")
def test_a_packaged_model_implies_its_feature_spec_and_a_new_file_stores_it(tmp_path):
    """The packaged models were written before model files stored their FeatureSpec: their learner
    settings imply it. A file that stores it plays exactly the same."""
    model = load_model(MODEL)
    assert "features" not in model
    spec = saved_features(model)
    assert spec == FeatureSpec(found_count=True, delta=True, visits=True, visit_reach=4, wind_frame=True)
    assert spec.size(model["n_agents"]) == model["n_features"]
    path = save_model(
        tmp_path / "model.pt",
        model["state_dict"],
        model["learner"],
        model["n_agents"],
        model["n_features"],
        model["found_count"],
        model["grid_shape"],
        features=spec,
    )
    assert load_model(path)["features"] == spec.to_dict() and saved_features(load_model(path)) == spec
    dataset = default_dataset()
    suite = make_suite(dataset, n_episodes=8, n_agents=2, max_steps=40, seed=4)
    task = suite_task(suite, dataset)
    old, new = (run_suite(load_policy(file, task), suite, dataset, progress=False) for file in (MODEL, path))
    assert np.array_equal(old.steps, new.steps) and np.array_equal(old.visited_share, new.visited_share)


@pytest.mark.skipif(not MODEL.is_file(), reason="no pretrained model in this checkout")
def test_epsilon_greedy_evaluation_does_not_depend_on_the_batch_layout():
    """`evaluate --epsilon`: the random moves are keyed per episode, so batches and workers leave
    the results as they are, while the policy seed and epsilon still matter."""
    dataset = default_dataset()
    suite = make_suite(dataset, n_episodes=12, n_agents=2, max_steps=60, seed=2)
    task = suite_task(suite, dataset)

    def play(epsilon, seed=0, batch_size=12, workers=1):
        policy = load_policy(MODEL, task, np.random.default_rng(seed), epsilon=epsilon)
        return run_suite(policy, suite, dataset, batch_size=batch_size, workers=workers, progress=False)

    first = play(0.2)
    assert first.layout["keyed_policy_draws"] and not play(0.0).layout["keyed_policy_draws"]
    for other in (play(0.2, batch_size=5), play(0.2, batch_size=4, workers=2)):
        assert np.array_equal(first.steps, other.steps) and np.array_equal(first.visited_share, other.visited_share)
    assert not np.array_equal(first.visited_share, play(0.2, seed=1).visited_share)
    assert not np.array_equal(first.visited_share, play(0.0).visited_share)


def test_the_novelty_rule_by_hand():
    from plumetrace.learning.policy import novel_greedy

    q = np.array([[[1.0, 0.95, 0.5, 0.9, 0.0, 0.0], [1.0, 0.95, 0.5, 0.9, 0.0, 0.0]]])  # (E=1, N=2, 6)
    seen = np.zeros((1, 2, 6), dtype=bool)
    seen[0, 0, [0]] = True  # drone 0: the best move leads to a visited cell
    seen[0, 1, [0, 1, 3]] = True  # drone 1: every near-best move does
    legal = np.ones((1, 2, 6), dtype=bool)
    assert novel_greedy(q, seen, legal, 0.1).tolist() == [[1, 0]]  # the best unvisited near-best; else greedy
    assert novel_greedy(q, seen, legal, 0.6).tolist() == [[1, 2]]
    assert novel_greedy(q, seen, legal, 0.0).tolist() == [[0, 0]]
    legal[0, 0, 1] = False
    assert novel_greedy(q, seen, legal, 0.1).tolist() == [[3, 0]]


@pytest.mark.skipif(not MODEL.is_file(), reason="no pretrained model in this checkout")
def test_novelty_acting_is_deterministic_and_changes_the_search():
    dataset = default_dataset()
    suite = make_suite(dataset, n_episodes=12, n_agents=2, max_steps=60, seed=2)
    task = suite_task(suite, dataset)

    def play(novelty, batch_size=12):
        policy = load_policy(MODEL, task, np.random.default_rng(0), novelty=novelty)
        return run_suite(policy, suite, dataset, batch_size=batch_size, progress=False)

    first = play(0.2)
    assert np.array_equal(first.visited_share, play(0.2, batch_size=5).visited_share)
    assert not np.array_equal(first.visited_share, play(0.0).visited_share)
