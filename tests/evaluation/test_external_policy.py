"""Scoring any policy: evaluate_policy for callables and SB3-style models, the
features wrappers, `evaluate --callable`, `simulate --checkpoint/--callable` (the examples: tests/test_examples.py)."""

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from plumetrace.cli import main
from plumetrace.envs.features import scale_observation
from plumetrace.errors import PlumetraceError
from plumetrace.evaluation import evaluate_policy, make_suite, run_suite
from plumetrace.evaluation.external import ExternalPolicy
from plumetrace.policies.base import TaskInfo
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, save
from plumetrace.wrappers import FeatureObservation

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def setup():
    dataset = generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=6, n_train=2))
    return dataset, make_suite(dataset, n_episodes=40, max_steps=120, seed=1)


def sweep(obs):
    """A memoryless deterministic searcher: drone 0 sweeps +x then +y, drone 1 the opposite way."""
    return [0 if obs[1] < 7 else 2, 1 if obs[5] > 0 else 3]


class SweepPolicy:
    """The same searcher written to the batched Policy protocol."""

    def initial_state(self, n):
        return None

    def act(self, observation, state, episode_start, env_state=None):
        return np.array([sweep(row) for row in observation], dtype=np.int64), state

    def select_rows(self, state, rows):
        return state


def same_results(a, b):
    for key in ("success", "steps", "reward", "found", "visited_share"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


def test_callable_plays_the_suites_exact_episodes(setup):
    dataset, suite = setup
    reference = run_suite(SweepPolicy(), suite, dataset, progress=False)
    metrics, results = evaluate_policy(sweep, suite, dataset, return_results=True)
    same_results(results, reference)
    assert results.found.sum() > 0, "the sweep finds something, so the comparison means something"
    assert metrics["eval/episodes"] == 40 and metrics["eval/steps_mean"] == reference.steps.mean()
    batched = evaluate_policy(
        lambda obs: np.array([sweep(r) for r in obs]), suite, dataset, batched=True, return_results=True
    )[1]
    same_results(batched, reference)


def test_joint_actions_are_decoded(setup):
    dataset, suite = setup
    reference = run_suite(SweepPolicy(), suite, dataset, progress=False)
    joint = evaluate_policy(
        lambda obs: np.int64(sweep(obs)[0] + 6 * sweep(obs)[1]), suite, dataset, return_results=True
    )[1]
    same_results(joint, reference)


class FakeModel:
    """An SB3-style model: .predict(obs, state, episode_start, deterministic) and spaces."""

    def __init__(self, obs_size, n_agents=2, joint=False):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_size,), np.float32)
        self.action_space = gym.spaces.Discrete(6**n_agents) if joint else gym.spaces.MultiDiscrete([6] * n_agents)
        self.seen = []
        self.starts = []

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        self.seen.append(np.array(observation))
        self.starts.append(np.array(episode_start))
        assert deterministic
        return np.zeros((len(observation), 2), dtype=np.int64), state


def test_sb3_style_model_gets_the_features_its_space_asks_for(setup):
    dataset, suite = setup
    model = FakeModel(12)  # 2 drones x 6 features
    evaluate_policy(model, suite, dataset)
    first = model.seen[0]
    assert first.shape == (40, 12) and first.dtype == np.float32
    assert model.starts[0].all() and not model.starts[1].any()
    raw_model = FakeModel(8)
    evaluate_policy(raw_model, suite, dataset)
    assert raw_model.seen[0].shape == (40, 8) and raw_model.seen[0][:, 1:4].max() > 1, "raw cells"
    # the features are scale_observation's, from the raw observation of the same step
    np.testing.assert_array_equal(first, scale_observation(raw_model.seen[0], 2, (8, 8, 8), 2))
    with pytest.raises(PlumetraceError, match="shape \\(5,\\)"):
        evaluate_policy(FakeModel(5), suite, dataset)


def test_features_with_faults_read_the_found_count_last():
    """With faults on the raw observation is 6N + 1 long and ends with the found count: an
    external policy's "features" give 0 before any find and 1/M after one."""
    tiny = generate(GeneratorConfig(grid=GridConfig(3, 3, 2), n_maps=4, n_train=2, seed=5))
    env = gym.make("plumetrace/PlumeTrace-v0", dataset=tiny, observe_found_count=True, faults="failures")
    task = TaskInfo.from_core(env.unwrapped.core)
    assert task.faults and ExternalPolicy(lambda obs: [0, 0], task).raw_size == 6 * 2 + 1
    with pytest.raises(PlumetraceError, match="raw observation has 13 values"):
        ExternalPolicy(FakeModel(5), task)
    seen = []
    adapter = ExternalPolicy(lambda obs: seen.append(obs) or [0, 0], task, observation="features")
    memory, rng = adapter.initial_state(1), np.random.default_rng(0)
    obs, info = env.reset(seed=0)
    found = [info["found"]]
    while info["found"] == 0:
        adapter.act(obs[None], memory, np.array([not seen]))
        obs, _, _, truncated, info = env.step(rng.integers(6, size=2))
        found.append(info["found"])
        assert not truncated
    adapter.act(obs[None], memory, np.array([False]))
    assert found[-1] == 1 and set(found[:-1]) == {0}
    np.testing.assert_array_equal([row[-1] for row in seen], [0.0] * (len(found) - 1) + [np.float32(1 / 2)])


@pytest.mark.parametrize(
    "bad, pattern",
    [
        (lambda obs: [0.7, 1.0], "float64"),
        (lambda obs: [0, 9], "0..5"),
        (lambda obs: 36, "0..35"),
        (lambda obs: [[0, 1, 2]], "shape"),
        (42, "neither callable"),
    ],
)
def test_bad_policies_are_refused(setup, bad, pattern):
    dataset, suite = setup
    with pytest.raises(PlumetraceError, match=pattern):
        evaluate_policy(bad, suite, dataset)


@pytest.fixture()
def files(tmp_path, monkeypatch):
    data = save(generate(GeneratorConfig(grid=GridConfig(8, 8, 8), n_maps=4, n_train=2)), tmp_path / "maps.npz")
    suite = tmp_path / "suite.json"
    assert (
        main(["suite", "make", "--dataset", str(data), "--episodes", "20", "--max-steps", "100", "--out", str(suite)])
        == 0
    )
    (tmp_path / "mypolicies.py").write_text("def act(obs):\n    return [0, 2]\n\ndef bad(obs):\n    return 0.5\n")
    monkeypatch.chdir(tmp_path)
    yield tmp_path, data, suite
    sys.modules.pop("mypolicies", None)


def test_evaluate_callable_cli(files, capsys):
    root, data, suite = files
    assert main(["evaluate", "--callable", "mypolicies:act", "--suite", str(suite), "--out", "res", "--quiet"]) == 0
    record = json.loads((root / "res" / "act.json").read_text())
    assert record["policy"] == "act" and record["metrics"]["eval/episodes"] == 20
    assert record["layout"] == {"batch_size": 2000, "workers": 1, "keyed_policy_draws": False}
    for argv, pattern in (
        (["--callable", "mypolicies:nothing"], "no attribute 'nothing'"),
        (["--callable", "nomodule:act"], "cannot import module 'nomodule'"),
        (["--callable", "mypolicies"], "MODULE:NAME"),
        (["--callable", "mypolicies:bad"], "float64"),
        (["--callable", "mypolicies:act", "--policy", "random"], "not --policy and --callable"),
    ):
        capsys.readouterr()
        assert main(["evaluate", *argv, "--suite", str(suite), "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert pattern in err and len(err.splitlines()) == 1, err


def test_policy_and_checkpoint_are_exclusive_and_results_named_after_the_model(files, capsys):
    root, data, suite = files
    model = ROOT / "models" / "addrqn-fast-n2" / "model.pt"
    assert main(["evaluate", "--policy", "random", "--checkpoint", str(model), "--suite", str(suite), "--quiet"]) == 2
    assert "not --policy and --checkpoint" in capsys.readouterr().err
    from plumetrace.evaluation.records import model_result_name

    assert model_result_name(model) == "addrqn-fast-n2"
    assert model_result_name("runs/addrqn-fast/best.pt") == "addrqn-fast-best"
    assert model_result_name("runs/x/my_model.pt") == "my_model"


def test_simulate_takes_a_callable_or_a_checkpoint(files):
    root, data, suite = files
    assert (
        main(
            [
                "simulate",
                "--callable",
                "mypolicies:act",
                "--map",
                "2",
                "--dataset",
                str(data),
                "--max-steps",
                "3",
                "--out",
                "sim",
            ]
        )
        == 0
    )
    assert json.loads((root / "sim" / "episode.json").read_text())["policy"] == "act"
    model = ROOT / "models" / "addrqn-fast-n2" / "model.pt"
    if not model.is_file():
        pytest.skip("the committed model is not here")
    assert main(["simulate", "--checkpoint", str(model), "--map", "25", "--max-steps", "4", "--out", "sim2"]) == 0
    record = json.loads((root / "sim2" / "episode.json").read_text())
    assert record["policy"] == "addrqn-fast-n2" and len(record["path"]) >= 2


@pytest.mark.parametrize(
    "algo, mode", [("MaskablePPO", "joint"), ("MaskablePPO", "multi"), ("RecurrentPPO", "joint"), ("DQN", "joint")]
)
def test_sb3_and_contrib_models_train_on_the_env_and_score(setup, algo, mode):
    pytest.importorskip("stable_baselines3")
    contrib = pytest.importorskip("sb3_contrib")
    import stable_baselines3
    import torch

    torch.set_num_threads(1)
    dataset, suite = setup
    env = FeatureObservation(gym.make("plumetrace/PlumeTrace-v0", dataset=dataset, action_mode=mode, max_steps=30))
    cls = getattr(contrib, algo, None) or getattr(stable_baselines3, algo)
    kwargs = {"learning_starts": 10} if algo == "DQN" else {"n_steps": 32, "batch_size": 32, "n_epochs": 1}
    policy = "MlpLstmPolicy" if algo == "RecurrentPPO" else "MlpPolicy"
    model = cls(policy, env, device="cpu", seed=0, **kwargs)
    model.learn(64)
    first = evaluate_policy(model, suite, dataset, return_results=True)[1]
    again = evaluate_policy(model, suite, dataset, return_results=True)[1]
    same_results(first, again)  # deterministic: the same model scores the same
    assert first.n_episodes == 40
