"""plumetrace.wrappers: the learner's features for off-the-shelf policies, computed by
plumetrace.envs.features.FeatureSpec, plain and vector; and the spec itself."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import plumetrace  # noqa: F401
from plumetrace.envs.features import FeatureSpec, scale_observation
from plumetrace.errors import PlumetraceError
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
    delta = FeatureObservation(
        gym.make("plumetrace/PlumeTrace-v0", dataset=small_dataset, observe_found_count=True), delta=True
    )
    check_env(delta, skip_render_check=True)
    vec = FeatureObservationVector(
        gym.make_vec(
            "plumetrace/PlumeTrace-v0",
            num_envs=4,
            dataset=small_dataset,
            vectorization_mode="vector_entry_point",
            max_steps=5,
        ),
        delta=True,
    )
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (4, 16) and vec.observation_space.contains(obs)
    assert (obs[:, 12:] == 0).all(), "no deltas at the first step"
    for _ in range(7):
        obs, *_ = vec.step(vec.action_space.sample())
        assert vec.observation_space.contains(obs)
    with pytest.raises(PlumetraceError, match="not a plumetrace env"):
        FeatureObservation(gym.make("CartPole-v1"))


def test_the_feature_spec_names_sizes_bounds_and_round_trips_every_column():
    spec = FeatureSpec(
        found_count=True, delta=True, visits=True, visit_reach=3, visit_global=True, faults=True, wind_frame=True
    )
    names = spec.names(2)
    assert len(names) == len(set(names)) == spec.size(2) == 2 * (6 + 2 + 18 + 2) + 1
    assert names[-1] == "found" and "a1.visit_half5" in names and "a0.delta_fine" in names
    low, high = spec.bounds(2)
    assert low.dtype == high.dtype == np.float32 and low.shape == (spec.size(2),)
    assert (low[names.index("a1.fine")], high[names.index("a1.coarse")]) == (-1.0, 2.0)
    assert (low[names.index("a0.delta_coarse")], high[names.index("a0.delta_fine")]) == (-60.0, 4.0)
    assert FeatureSpec.from_dict(spec.to_dict()) == spec
    with pytest.raises(PlumetraceError, match=r"features FeatureSpec\(.*\): previous must be given exactly when"):
        FeatureSpec(delta=True).scale(np.zeros((1, 8)), 2, (3, 3, 3), 2)
    assert FeatureSpec().size(3) == 18 and FeatureSpec().names(1) == [
        "a0.zero",
        "a0.coarse",
        "a0.fine",
        "a0.x",
        "a0.y",
        "a0.z",
    ]
    with pytest.raises(PlumetraceError, match="unknown feature option 'colour'"):
        FeatureSpec.from_dict({"colour": True})
    with pytest.raises(PlumetraceError, match="visit_global=true needs visits"):
        FeatureSpec(visit_global=True)
    with pytest.raises(PlumetraceError, match="visit_reach"):
        FeatureSpec(visits=True, visit_reach=0)


def test_the_spec_scales_exactly_what_it_names():
    rng = np.random.default_rng(0)
    obs = np.concatenate([rng.random((3, 8)), np.full((3, 1), 1.0)], axis=1)  # 2 drones, found count 1
    spec = FeatureSpec(found_count=True, delta=True)
    out = spec.scale(obs, 2, (4, 4, 4), 2, found=obs[:, -1], previous=obs, first=np.ones(3, dtype=bool))
    assert out.shape == (3, spec.size(2)) and (out[:, -1] == 0.5).all()
    with pytest.raises(PlumetraceError, match="previous must be given"):
        spec.scale(obs, 2, (4, 4, 4), 2, found=obs[:, -1])
    with pytest.raises(PlumetraceError, match="found must be given"):
        FeatureSpec().scale(obs, 2, (4, 4, 4), 2, found=obs[:, -1])


def test_the_found_feature_is_the_found_count_with_faults_on(tiny_dataset):
    """With faults on, the found count is the raw observation's last entry (after the alive
    flags and message ages): the feature is 0 before any find and 1/M after one."""
    env = FeatureObservation(
        gym.make("plumetrace/PlumeTrace-v0", dataset=tiny_dataset, observe_found_count=True, faults="failures")
    )
    assert env.feature_spec.found_count and env.feature_spec.names(2)[-1] == "found"
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    assert info["found"] == 0 and obs[-1] == 0.0
    while info["found"] == 0:
        obs, _, terminated, truncated, info = env.step(rng.integers(6, size=2))
        if info["found"] == 0:
            assert obs[-1] == 0.0
        assert not truncated
    assert info["found"] == 1, "one source found at that step (seed chosen so)"
    assert obs[-1] == np.float32(1 / 2)
