"""The learner in the declare task (hidden count, docs/hidden-count.md): the network's action
count follows the task, a run on maps of varying counts trains end to end on both experience
paths and its model plays a declare suite (and only one), the found count it reads is the finds
so far (never the padding that would tell the count), and exploration never declares."""

import numpy as np
import pytest
import torch
from tests.training.test_training_loop import ROLLOUT, _config

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.envs.declare import DECLARE
from plumetrace.errors import PlumetraceError
from plumetrace.evaluation.runner import run_suite
from plumetrace.evaluation.suite import make_suite
from plumetrace.learning.checkpoint import load_model
from plumetrace.learning.config import LearnerConfig
from plumetrace.learning.policy import QPolicy, load_policy
from plumetrace.learning.qlearner import learner_features, make_network
from plumetrace.policies.base import TaskInfo
from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, load, save
from plumetrace.training.loop import Trainer, train

DECLARE_RUN = {"train.task": '"declare"', "train.observe_found_count": "true"}


@pytest.fixture(scope="module")
def varying_maps(tmp_path_factory):
    """A 5 x 5 x 2 grid, 1-3 sources per map, 6 maps (3 train, 3 test), as a dataset file."""
    config = GeneratorConfig(grid=GridConfig(5, 5, 2), n_sources=1, max_sources=3, n_maps=6, n_train=3, seed=4)
    return str(save(generate(config), tmp_path_factory.mktemp("maps") / "varying.npz"))


@pytest.mark.parametrize(("task", "actions"), [("paper", 6), ("declare", 7)])
def test_the_networks_action_count_follows_the_task(tmp_path, varying_maps, task, actions):
    trainer = Trainer(_config(varying_maps, **{"train.task": f'"{task}"'}), tmp_path / "run", progress=False)
    assert trainer.episodes.core.n_actions == actions
    for network in (trainer.learner.online, trainer.learner.target):
        assert network.n_actions == actions and network.head_b.shape[-1] == actions
    obs = torch.zeros(2, 3, 1, trainer.n_features)
    q, _ = trainer.learner.online(obs, torch.full((2, 3, 1), 6, dtype=torch.int64))
    assert q.shape == (2, 3, 1, actions)


@pytest.mark.parametrize("path", ["replay", "rollout"])
def test_a_declare_run_trains_and_its_model_plays_a_declare_suite(tmp_path, varying_maps, path):
    # a budget of updates: exploring drones never declare, and fresh map pools cut episodes
    sets = {**DECLARE_RUN, **(ROLLOUT if path == "rollout" else {}), "train.max_updates": 24}
    result = train(_config(varying_maps, **sets), tmp_path / "run", progress=False)
    assert result.updates == 24
    model = load_model(tmp_path / "run" / "final.pt")
    assert model["n_actions"] == 7 and model["features"]["found_count"]
    dataset = load(varying_maps)
    suite = make_suite(dataset, n_episodes=6, n_agents=2, max_steps=20, seed=0, task="declare")
    task = TaskInfo.from_core(PlumeCore(dataset, EnvConfig(n_agents=2, max_steps=20, task="declare")))
    policy = load_policy(tmp_path / "run" / "final.pt", task)
    res = run_suite(policy, suite, dataset, batch_size=4, progress=False)
    assert res.declared is not None and len(res.success) == 6
    paper = TaskInfo.from_core(PlumeCore(dataset, EnvConfig(n_agents=2, max_steps=20)))
    with pytest.raises(PlumetraceError, match="trained for the declare task .7 actions.; the suite's task is paper"):
        load_policy(tmp_path / "run" / "final.pt", paper)


def test_a_paper_model_has_no_action_count_and_starts_a_declare_run(tmp_path, varying_maps):
    train(_config(varying_maps, **{"train.val_every": 0}), tmp_path / "run", progress=False)
    paper = load_model(tmp_path / "run" / "final.pt")
    assert "n_actions" not in paper
    sets = {**DECLARE_RUN, "train.init_from": f'"{tmp_path / "run" / "final.pt"}"', "train.miss_penalty": 50}
    trainer = Trainer(_config(varying_maps, **sets), tmp_path / "declare", progress=False)
    for network in (trainer.learner.online, trainer.learner.target):
        assert torch.equal(network.head_w[..., :6], paper["state_dict"]["head_w"])
        assert torch.equal(network.head_b[..., :6], paper["state_dict"]["head_b"])
        assert (network.head_w[..., 6] == 0).all() and (network.head_b[..., 6] == -50.0).all()  # reward_scale 1


def _declare_policy(dataset, epsilon=0.0, n_actions=7):
    core = PlumeCore(dataset, EnvConfig(n_agents=2, max_steps=50, task="declare"))
    task = TaskInfo.from_core(core)
    config = LearnerConfig(hidden=8, embed=4, action_embed=2, mask_invalid=True)
    features = learner_features(config, found_count=True)
    network = make_network(config, 2, features.size(2), n_actions=n_actions)
    return core, QPolicy(network, task, features, True, epsilon=epsilon, rng=np.random.default_rng(0))


def test_the_found_count_is_the_finds_so_far_not_the_padding(varying_maps):
    dataset = load(varying_maps)
    core, policy = _declare_policy(dataset)
    counts = dataset.source_counts
    maps = np.arange(dataset.n_maps)
    assert (counts < core.n_sources).any()  # some maps have padding slots, which start found
    state = core.reset(len(maps), np.random.default_rng(1), map_index=maps)
    assert (state.found.sum(axis=1) == core.n_sources - counts).all()
    column = policy.features.names(2).index("found")
    memory = policy.initial_state(len(maps))
    start = np.ones(len(maps), dtype=bool)
    feats, masks = policy.inputs(core.observation(state), memory, start, state)
    assert (feats[:, column] == 0).all()  # the same for every count
    assert masks.shape == (len(maps), 2, 7) and masks[..., DECLARE].all()
    _, memory = policy.act_features(feats, masks, memory, start, core.observation(state))
    real = np.argmax(~state.found, axis=1)  # a real slot of every map, found now
    state.found[maps, real] = True
    feats, _ = policy.inputs(core.observation(state), memory, ~start, state)
    assert np.allclose(feats[:, column], 1 / core.n_sources)


def test_exploration_never_declares_and_greedy_may(varying_maps):
    dataset = load(varying_maps)
    core, policy = _declare_policy(dataset, epsilon=1.0)
    with torch.no_grad():
        policy.network.head_b[..., DECLARE] = 100.0  # DECLARE the greedy choice everywhere
    state = core.reset(8, np.random.default_rng(2))
    memory = policy.initial_state(8)
    start = np.ones(8, dtype=bool)
    for _ in range(30):
        actions, memory = policy.act(core.observation(state), memory, start, state)
        assert (actions != DECLARE).all()
        start = np.zeros(8, dtype=bool)
    policy.epsilon = 0.0
    actions, _ = policy.act(core.observation(state), memory, start, state)
    assert (actions == DECLARE).all()


def test_a_share_of_random_actions_declares(varying_maps):
    dataset = load(varying_maps)
    core, policy = _declare_policy(dataset, epsilon=1.0)
    policy.declare_explore = 0.25
    state = core.reset(400, np.random.default_rng(3))
    actions, _ = policy.act(core.observation(state), policy.initial_state(400), np.ones(400, dtype=bool), state)
    share = (actions == DECLARE).mean()
    assert 0.2 < share < 0.3  # 800 draws at 0.25
    paper = TaskInfo.from_core(PlumeCore(dataset, EnvConfig(n_agents=2, max_steps=50)))
    with pytest.raises(PlumetraceError, match="declare_explore 0.1 must be in .0, 1., and 0 outside the declare task"):
        QPolicy(make_network(LearnerConfig(hidden=8, embed=4), 2, 10), paper, policy.features, declare_explore=0.1)


def test_a_network_of_the_other_task_is_refused(varying_maps):
    with pytest.raises(PlumetraceError, match="the model has 6 actions, the task 7"):
        _declare_policy(load(varying_maps), n_actions=6)
    with pytest.raises(PlumetraceError, match="n_actions 8 must be 6 or 7"):
        make_network(LearnerConfig(hidden=8, embed=4), 2, 10, n_actions=8)
    with pytest.raises(PlumetraceError, match="train task='told' is not one of paper, declare"):
        _config(varying_maps, **{"train.task": '"told"'})


def test_declare_q_reports_the_declare_gap_by_sources_left(tmp_path, varying_maps, capsys):
    """benchmarks/declare_q.py on a tiny declare model: every live drone-step is counted once,
    under the number of its map's sources unfound then."""
    import importlib.util
    from pathlib import Path

    train(_config(varying_maps, **DECLARE_RUN, **{"train.max_updates": 4}), tmp_path / "run", progress=False)
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "declare_q.py"
    spec = importlib.util.spec_from_file_location("declare_q", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    capsys.readouterr()
    module.main([str(tmp_path / "run" / "final.pt"), "--dataset", varying_maps, "--episodes", "6", "--steps", "9"])
    lines = capsys.readouterr().out.splitlines()
    counts = [int(x) for x in lines[1].split(": ")[1].split(" episodes")[0].strip("[]").split(", ")]
    rows = [line.strip("|").split("|") for line in lines[4:]]
    left = {int(r[0]): int(r[1].replace(",", "")) for r in rows}
    assert sum(counts) == 6 and max(left) == max(k + 1 for k, c in enumerate(counts) if c)
    assert 6 * 2 <= sum(left.values()) <= 6 * 2 * 9  # two drones, each episode lives 1..9 steps
    assert all(0.0 <= float(r[6]) <= 1.0 for r in rows)
