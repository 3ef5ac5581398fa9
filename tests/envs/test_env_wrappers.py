"""plumetrace.wrappers (issue 14): the learner's features for off-the-shelf policies, computed by
plumetrace.envs.features.scale_observation, plain and vector."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import plumetrace  # noqa: F401
from plumetrace.errors import PlumetraceError
from plumetrace.envs.features import scale_observation
from plumetrace.wrappers import FeatureObservation, FeatureObservationVector

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def test_feature_wrappers_call_the_learners_features(small_dataset):
    env = FeatureObservation(gym.make("plumetrace/PlumeTrace-v0", dataset=small_dataset, action_mode="joint"))
    check_env(env, skip_render_check=True)
    raw = gym.make("plumetrace/PlumeTrace-v0", dataset=small_dataset)
    obs, _ = env.reset(seed=3)
    ref, _ = raw.reset(seed=3)
    np.testing.assert_array_equal(obs, scale_observation(ref[None], 2, (8, 7, 6), 2)[0])
    assert env.observation_space.contains(obs)
    delta = FeatureObservation(gym.make("plumetrace/PlumeTrace-v0", dataset=small_dataset, observe_found_count=True),
                               delta=True)
    check_env(delta, skip_render_check=True)
    vec = FeatureObservationVector(gym.make_vec("plumetrace/PlumeTrace-v0", num_envs=4, dataset=small_dataset,
                                                vectorization_mode="vector_entry_point", max_steps=5), delta=True)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (4, 16) and vec.observation_space.contains(obs)
    assert (obs[:, 12:] == 0).all(), "no deltas at the first step"
    for _ in range(7):
        obs, *_ = vec.step(vec.action_space.sample())
        assert vec.observation_space.contains(obs)
    with pytest.raises(PlumetraceError, match="not a plumetrace env"):
        FeatureObservation(gym.make("CartPole-v1"))
