"""The suite replay env (evaluation.replay) and evaluate_policy(env_fn=...): a user's own wrapper
stack around the suite's exact episodes scores as the runner does; wrappers evaluate_policy cannot
apply are refused in one line; actions of changing shape and batch_size < 1 are refused."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import FrameStackObservation, TimeAwareObservation, TimeLimit

from plumetrace.errors import PlumetraceError
from plumetrace.evaluation import evaluate_policy, make_suite, make_suite_policy, run_suite
from plumetrace.evaluation.replay import SuiteReplayEnv, SuiteReplayVectorEnv
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate
from plumetrace.wrappers import FeatureObservation

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
KEYS = ("success", "steps", "reward", "found", "visited_share", "moves", "collisions", "alive")


@pytest.fixture(scope="module")
def small(setup):
    """A short suite for the tests that run torch models (a predict call per step)."""
    return setup[0], make_suite(setup[0], n_episodes=8, max_steps=40, seed=2)


@pytest.fixture(scope="module")
def setup():
    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))
    suite = make_suite(dataset, n_episodes=30, max_steps=120, seed=1)
    return dataset, suite, reference(suite, dataset)


def reference(suite, dataset, name="greedy"):
    results = run_suite(make_suite_policy(name, suite, dataset), suite, dataset, progress=False)
    assert 0 < results.success.sum() < suite.n_episodes, "some episodes succeed: the comparison means something"
    return results


def assert_same(a, b):
    for key in KEYS:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def sweep(obs):
    """A memoryless deterministic searcher on the raw observation (drone 0: +x then +y; drone 1
    the opposite way)."""
    return [0 if obs[1] < 7 else 2, 1 if obs[5] > 0 else 3]


class SearcherModel:
    """A classical searcher (greedy reads the noisy readings) as an SB3-style model: predict with a
    recurrent state and episode_start, for one observation or a batch of one. ``view`` takes the
    raw observation out of what the wrapped env gives."""

    def __init__(self, suite, dataset, name="greedy", view=None):
        self.searcher = make_suite_policy(name, suite, dataset)
        self.view = view or (lambda obs: obs)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(self.view(np.asarray(observation)), dtype=np.float64)
        single = obs.ndim == 1
        start = np.asarray(episode_start, dtype=bool).reshape(1)
        if state is None or start[0]:
            state = self.searcher.initial_state(1)
        actions, state = self.searcher.act(obs.reshape(1, -1), state, start)
        return (actions[0] if single else actions), state


@pytest.mark.parametrize("sensor, faults, name", [("paper", "none", "greedy"), ("realistic", "harsh", "cast_surge")])
def test_replay_env_plays_the_runners_episodes(setup, sensor, faults, name):
    dataset = setup[0]
    suite = make_suite(dataset, n_episodes=30, max_steps=120, seed=1, sensor=sensor, faults=faults)
    expected = reference(suite, dataset, name)
    searcher = make_suite_policy(name, suite, dataset)
    env = SuiteReplayEnv(suite, dataset)
    for i in range(suite.n_episodes):
        obs, info = env.reset(seed=123)  # a seed changes nothing: the suite fixes every draw
        assert info["episode"] == i and info["map_id"] == suite.map_ids[i]
        np.testing.assert_array_equal(obs[1:4], suite.starts[i][0])
        memory, start, done = searcher.initial_state(1), np.ones(1, dtype=bool), False
        while not done:
            actions, memory = searcher.act(obs[None], memory, start)
            obs, _, terminated, truncated, info = env.step(actions[0])
            start, done = np.zeros(1, dtype=bool), terminated or truncated
        with pytest.raises(PlumetraceError, match="call reset"):
            env.step([0, 0])
    results = env.episode_results()
    assert_same(results, expected)
    np.testing.assert_array_equal(results.oracle_steps, expected.oracle_steps)
    assert env.reset()[1]["episode"] == 0, "after the last episode the suite starts over"


def test_replay_vector_env_rows_take_the_episodes_in_turn(setup):
    dataset, suite, expected = setup
    envs = SuiteReplayVectorEnv(suite, num_envs=4, dataset=dataset)
    obs, info = envs.reset()
    assert obs.shape == (4, 8) and info["episode"].tolist() == [0, 1, 2, 3]
    searcher = make_suite_policy("greedy", suite, dataset)
    memory = [searcher.initial_state(1) for _ in range(4)]
    start = np.ones(4, dtype=bool)
    while not envs.complete:
        actions = []
        for r in range(4):
            a, memory[r] = searcher.act(
                obs[r : r + 1], memory[r] if not start[r] else searcher.initial_state(1), start[r : r + 1]
            )
            actions.append(a[0])
        obs, _, terminated, truncated, info = envs.step(np.array(actions))
        start = np.asarray(info["steps"]) == 0  # the row's next episode has begun
    assert_same(envs.episode_results(), expected)


def test_unplayed_episodes_are_refused(setup):
    dataset, suite, _ = setup
    env = SuiteReplayEnv(suite, dataset)
    env.reset()
    with pytest.raises(PlumetraceError, match="30 of the suite's 30 episodes were not played"):
        env.episode_results()
    with pytest.raises(PlumetraceError, match="episode 99 must be an integer in 0..29"):
        env.reset(options={"episode": 99})


@pytest.mark.parametrize(
    "env_fn, view",
    [
        (lambda env: env, None),
        (lambda env: FrameStackObservation(env, 3), lambda obs: obs[-1]),
        (TimeAwareObservation, lambda obs: obs[:-1]),
        (lambda env: TimeAwareObservation(FrameStackObservation(env, 2)), lambda obs: obs[-9:-1]),
    ],
    ids=["plain", "frame-stack", "time-aware", "both"],
)
def test_env_fn_scores_through_the_users_wrappers_as_the_runner(setup, env_fn, view):
    dataset, suite, expected = setup
    model = SearcherModel(suite, dataset, view=view)
    metrics, results = evaluate_policy(model, suite, dataset, env_fn=env_fn, return_results=True)
    assert_same(results, expected)
    assert metrics["eval/success_rate"] == expected.success.mean()


def test_env_fn_takes_callables_too(setup):
    dataset, suite, _ = setup
    plain = evaluate_policy(sweep, suite, dataset, return_results=True)[1]
    assert plain.found.sum() > 0
    stacked = evaluate_policy(
        lambda obs: sweep(obs[-1]),
        suite,
        dataset,
        env_fn=lambda env: FrameStackObservation(env, 2),
        return_results=True,
    )[1]
    assert_same(stacked, plain)


def test_env_fn_with_an_sb3_vecnormalize(setup):
    """The observations go through VecNormalize (the model undoes its known statistics, so the
    scores equal the runner's only if they did), in an SB3 VecEnv of one replay env."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    dataset, suite, _ = setup
    # readings pass unchanged (mean 0, var 1, no epsilon, no clip), cells are shifted and scaled
    mean, var = np.tile([0.0, 3.5, 3.5, 3.5], 2), np.tile([1.0, 4.0, 4.0, 4.0], 2)

    def env_fn(env):
        venv = VecNormalize(DummyVecEnv([lambda: env]), False, norm_reward=False, clip_obs=np.inf, epsilon=0.0)
        venv.obs_rms.mean, venv.obs_rms.var = mean, var
        return venv

    def undo(obs):
        raw = obs * np.sqrt(var) + mean
        cells = np.arange(8) % 4 != 0
        raw[..., cells] = np.clip(np.rint(raw[..., cells]), 0, 7)  # on the grid even when not normalised
        return raw

    class Float32Greedy:  # VecNormalize hands out float32: the reference sees float32 readings too
        searcher = make_suite_policy("greedy", suite, dataset)
        initial_state, select_rows = searcher.initial_state, searcher.select_rows

        def act(self, observation, state, episode_start, env_state=None):
            rounded = observation.astype(np.float32).astype(np.float64)
            return self.searcher.act(rounded, state, episode_start)

    expected = run_suite(Float32Greedy(), suite, dataset, progress=False)
    model = SearcherModel(suite, dataset, view=undo)
    assert_same(evaluate_policy(model, suite, dataset, env_fn=env_fn, return_results=True)[1], expected)
    ignored = evaluate_policy(SearcherModel(suite, dataset, view=undo), suite, dataset, env_fn=lambda env: env)
    assert ignored["eval/success_rate"] != expected.success.mean(), "without it the model sees other values"
    with pytest.raises(PlumetraceError, match="VecNormalize is in training mode"):
        evaluate_policy(model, suite, dataset, env_fn=lambda env: VecNormalize(DummyVecEnv([lambda: env])))


@pytest.mark.parametrize("wrapper", ["FrameStackObservation", "TimeAwareObservation", "VecNormalize"])
def test_models_trained_behind_wrappers_are_refused_without_env_fn_and_score_with_it(small, wrapper):
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    dataset, suite = small
    stack = {
        "FrameStackObservation": lambda env: FrameStackObservation(FeatureObservation(env), 2),
        "TimeAwareObservation": lambda env: TimeAwareObservation(FeatureObservation(env)),
        "VecNormalize": FeatureObservation,
    }[wrapper]
    train = DummyVecEnv(
        [lambda: stack(gym.make("plumetrace/PlumeTrace-v0", dataset=dataset, max_steps=120, max_episode_steps=120))]
    )
    if wrapper == "VecNormalize":
        train = VecNormalize(train)
    model = PPO("MlpPolicy", train, n_steps=16, batch_size=16, device="cpu", seed=0)
    with pytest.raises(PlumetraceError, match=f"trained behind {wrapper}") as refused:
        evaluate_policy(model, suite, dataset)
    assert len(str(refused.value).splitlines()) == 1

    def env_fn(env):
        if wrapper != "VecNormalize":
            return stack(env)
        venv = VecNormalize(DummyVecEnv([lambda: FeatureObservation(env)]), training=False, norm_reward=False)
        venv.obs_rms = train.obs_rms
        return venv

    first = evaluate_policy(model, suite, dataset, env_fn=env_fn, return_results=True)[1]
    assert first.n_episodes == 8 and first.layout["replay"]
    assert_same(first, evaluate_policy(model, suite, dataset, env_fn=env_fn, return_results=True)[1])


def test_env_fn_refusals(setup):
    dataset, suite, _ = setup
    with pytest.raises(PlumetraceError, match="TimeLimit shorter than the suite's cap 120"):
        evaluate_policy(sweep, suite, dataset, env_fn=lambda env: TimeLimit(env, 5))
    other = gym.make("plumetrace/PlumeTrace-v0", dataset=dataset)
    with pytest.raises(PlumetraceError, match="must return the replay env it was given"):
        evaluate_policy(sweep, suite, dataset, env_fn=lambda env: other)
    with pytest.raises(PlumetraceError, match="observation 'features' does not apply with env_fn"):
        evaluate_policy(sweep, suite, dataset, env_fn=lambda env: env, observation="features")
    with pytest.raises(PlumetraceError, match="batch_size does not apply with env_fn"):
        evaluate_policy(sweep, suite, dataset, env_fn=lambda env: env, batch_size=10)
    with pytest.raises(PlumetraceError, match="num_envs 4 applies only with env_fn"):
        evaluate_policy(sweep, suite, dataset, num_envs=4)
    with pytest.raises(PlumetraceError, match="num_envs 0 must be an integer >= 1"):
        evaluate_policy(sweep, suite, dataset, env_fn=lambda env: env, num_envs=0)


@pytest.mark.parametrize("batch_size", [0, -1, 2.5, "10", True])
def test_batch_size_below_one_is_refused(setup, batch_size):
    dataset, suite, _ = setup
    with pytest.raises(PlumetraceError, match=f"batch_size {batch_size!r} must be an integer >= 1") as refused:
        evaluate_policy(sweep, suite, dataset, batch_size=batch_size)
    assert len(str(refused.value).splitlines()) == 1


def test_actions_that_change_shape_are_refused_naming_both_shapes(setup):
    dataset, suite, _ = setup

    def changing(obs):  # (2,) moves for most starts, (3,) for some
        return [0, 2, 1] if obs[1] > 3 else [0, 2]

    first = [0, 2, 1] if suite.starts[0][0][0] > 3 else [0, 2]
    assert any((s[0][0] > 3) != (first == [0, 2, 1]) for s in suite.starts), "both shapes occur"
    with pytest.raises(PlumetraceError, match=r"shape \((2|3),\) for observation \d+ but \((2|3),\) for observation 0"):
        evaluate_policy(changing, suite, dataset)
    with pytest.raises(PlumetraceError, match="every action must have the same shape: \\(2,\\) moves") as refused:
        evaluate_policy(changing, suite, dataset)
    assert len(str(refused.value).splitlines()) == 1
    with pytest.raises(PlumetraceError, match=r"different shapes \(\((2|3),\) and \((2|3),\)\); expected \(30, 2\)"):
        evaluate_policy(lambda obs: [changing(row) for row in obs], suite, dataset, batched=True)


class VisitModel:
    """An SB3-style model with an env (DummyVecEnv of FeatureObservation with the learner's
    options) and an exact rule over its features: per drone the first move to an unvisited cell,
    else the move after its previous one."""

    def __init__(self, dataset, options):
        from stable_baselines3.common.vec_env import DummyVecEnv

        env = FeatureObservation(gym.make("plumetrace/PlumeTrace-v0", dataset=dataset), **options)
        self.env = DummyVecEnv([lambda: env])
        self.observation_space, self.action_space = env.observation_space, env.action_space
        names = env.feature_names
        self.visit = [[names.index(f"a{i}.visit_near{m}") for m in range(6)] for i in range(2)]
        self.prev = [[names.index(f"a{i}.prev_action{m}") for m in range(6)] for i in range(2)]

    def get_env(self):
        return self.env

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(observation)
        moves = np.zeros((len(obs), 2), dtype=np.int64)
        for i in range(2):
            visited, prev = obs[:, self.visit[i]] > 0.5, obs[:, self.prev[i]]
            fresh = np.where(visited.all(axis=1), (prev.argmax(axis=1) + 1) % 6, (~visited).argmax(axis=1))
            moves[:, i] = fresh
        return (moves if np.ndim(observation) == 2 else moves[0]), state


@pytest.mark.parametrize("wind", [0.0, 90.0])
def test_learner_feature_options_in_the_runner_equal_the_replay_through_the_wrapper(wind):
    """FeatureObservation's learner options (visits, wind frame, previous action), read from the
    model's env, are built batched in the runner exactly as the wrapper builds them around the
    replay env: the same scores episode for episode (with the wind turned, the moves are in the
    wind frame)."""
    pytest.importorskip("stable_baselines3")
    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2, wind_direction=wind))
    suite = make_suite(dataset, n_episodes=30, max_steps=120, seed=1)
    options = {"visits": True, "wind_frame": True, "previous_action": True}
    model = VisitModel(dataset, options)
    runner = evaluate_policy(model, suite, dataset, return_results=True)[1]
    replay = evaluate_policy(
        model, suite, dataset, env_fn=lambda env: FeatureObservation(env, **options), return_results=True
    )[1]
    assert_same(runner, replay)
    assert runner.found.sum() > 0
    with pytest.raises(PlumetraceError, match=r"shape \(36,\); FeatureObservation\(visits=True\) gives \(24,\)"):
        evaluate_policy(model, suite, dataset, observation={"visits": True})  # options the model was not trained on
    given = evaluate_policy(model, suite, dataset, observation=options, return_results=True)[1]
    assert_same(given, runner)  # the options given, as for a loaded model that carries no env
    with pytest.raises(PlumetraceError, match=r"observation options \['visit'\] are not FeatureObservation's"):
        evaluate_policy(model, suite, dataset, observation={"visit": True})


def test_maskable_ppo_gets_the_wrappers_masks_through_env_fn(small):
    pytest.importorskip("stable_baselines3")
    contrib = pytest.importorskip("sb3_contrib")
    import torch

    torch.set_num_threads(1)
    dataset, suite = small
    options = {"visits": True, "wind_frame": True, "previous_action": True}
    env = FeatureObservation(
        gym.make("plumetrace/PlumeTrace-v0", dataset=dataset, action_mode="joint", max_steps=40), **options
    )
    model = contrib.MaskablePPO("MlpPolicy", env, n_steps=16, batch_size=16, device="cpu", seed=0)
    assert evaluate_policy(model, suite, dataset)["eval/episodes"] == 8, "the options come from the model's env"
    seen = []
    predict = model.predict
    wrapped = {}

    def spy(observation, state=None, episode_start=None, deterministic=False, action_masks=None):
        seen.append((action_masks, wrapped["env"].action_masks()))
        return predict(observation, state, episode_start, deterministic, action_masks=action_masks)

    model.predict = spy

    def env_fn(replay):
        wrapped["env"] = FeatureObservation(replay, **options)
        return wrapped["env"]

    first = evaluate_policy(model, suite, dataset, env_fn=env_fn, return_results=True)[1]
    assert seen[0][0].shape == (36,) and seen[0][0].dtype == bool and not all(m.all() for m, _ in seen)
    for given, wrapper in seen:
        np.testing.assert_array_equal(given, wrapper)
    assert_same(first, evaluate_policy(model, suite, dataset, env_fn=env_fn, return_results=True)[1])


def featured_sweep(f):
    """sweep() on FeatureObservation's columns (a drone's x is its 4th feature, scaled to [0, 1])."""
    x0, x1 = np.rint(np.asarray(f)[[3, 9]] * 7)
    return [0 if x0 < 7 else 2, 1 if x1 > 0 else 3]


def test_env_fn_with_a_vector_replay_env(setup):
    from plumetrace.wrappers import FeatureObservationVector

    dataset, suite, _ = setup
    plain = evaluate_policy(sweep, suite, dataset, return_results=True)[1]
    options = {"visits": True, "previous_action": True}
    single = evaluate_policy(
        featured_sweep, suite, dataset, env_fn=lambda env: FeatureObservation(env, **options), return_results=True
    )[1]
    vector = evaluate_policy(
        lambda f: np.array([featured_sweep(row) for row in f]),
        suite,
        dataset,
        env_fn=lambda envs: FeatureObservationVector(envs, **options),
        num_envs=4,
        batched=True,
        return_results=True,
    )[1]
    assert_same(single, plain)
    assert_same(vector, plain)
    assert vector.layout["batch_size"] == 4
    with pytest.raises(PlumetraceError, match="num_envs > 1 needs batched=True"):
        evaluate_policy(sweep, suite, dataset, env_fn=lambda envs: envs, num_envs=4)
    with pytest.raises(PlumetraceError, match="with num_envs it must return the replay vector env"):
        evaluate_policy(sweep, suite, dataset, env_fn=lambda envs: envs.envs[0], num_envs=2, batched=True)


def test_env_fn_with_an_sb3_vecenv_of_several_replay_envs(setup):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    dataset, suite, _ = setup
    plain = evaluate_policy(sweep, suite, dataset, return_results=True)[1]

    def env_fn(envs):
        return DummyVecEnv([lambda e=e: FeatureObservation(e) for e in envs.envs])

    batched = lambda f: np.array([featured_sweep(row) for row in f])  # noqa: E731
    results = evaluate_policy(batched, suite, dataset, env_fn=env_fn, num_envs=3, batched=True, return_results=True)
    assert_same(results[1], plain)
    with pytest.raises(PlumetraceError, match="it must hold the 3 replay env"):
        evaluate_policy(
            batched,
            suite,
            dataset,
            env_fn=lambda envs: env_fn(envs).envs[0] and DummyVecEnv([lambda: envs.envs[0]]),
            num_envs=3,
            batched=True,
        )
