"""The training loop: determinism, resume, run folder, CLI smoke runs and config errors."""

import csv

import pytest

from plumetrace.cli import main
from plumetrace.errors import PlumetraceError
from plumetrace.training import resume, train
from plumetrace.training.config import run_config
from plumetrace.training.loop import TIMING_COLUMNS


def _config(tiny_maps, algo="addrqn", **sets):
    overrides = [f'train.dataset="{tiny_maps}"', "train.val_every=20", "train.val_episodes=8"]
    overrides += [f"{k}={v}" for k, v in sets.items()]
    return run_config(algo, "tiny", n_agents=2, seed=1, overrides=overrides)


def _rows(out):
    with open(out / "metrics.csv") as f:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(f)]


def test_same_seed_same_metrics(tmp_path, tiny_maps):
    a = train(_config(tiny_maps), tmp_path / "a", progress=False)
    b = train(_config(tiny_maps), tmp_path / "b", progress=False)
    assert a.updates > 20 and b.updates == a.updates
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b")
    other = run_config(
        "addrqn",
        "tiny",
        n_agents=2,
        seed=2,
        overrides=[f'train.dataset="{tiny_maps}"', "train.val_every=20", "train.val_episodes=8"],
    )
    train(other, tmp_path / "c", progress=False)
    assert _rows(tmp_path / "c") != _rows(tmp_path / "a")


BEYOND_PAPER = {
    "learner.delta_features": "true",
    "train.observe_found_count": "true",
    "train.explore_repeat": 4,
    "train.start_curriculum": 40,
    "learner.n_step": 3,
    "learner.burn_in": 2,
}


ROLLOUT = {
    "train.experience": '"rollout"',
    "train.rollout_len": 4,
    "train.minibatches": 2,
    "learner.shared": "true",
    "learner.layer_norm": "true",
    "learner.wind_frame": "true",
    "learner.reward_scale": 0.1,
    "train.fresh_maps": 30,
    "train.fresh_every": 5,
    "learner.visit_features": "true",
    "learner.delta_features": "true",
    "learner.visit_reach": 3,
    "learner.average_policy": "true",
}
"""The rollout path with every one of its options (tests/training/test_training_rollout.py too)."""
FAULTS = {
    **ROLLOUT,
    "train.faults": '"benchmarks/faults_teams.toml"',
    "learner.fault_features": "true",
    "learner.teammates": "true",
    "train.noisy_share": 0.5,
}
"""Training under failures and absent drones, with noise injection (the fault state is in the checkpoint)."""
PUFFS = {"train.plume": '"puff"', "train.meander": 15.0}
"""Training on the moving plume (the puffs and their Generators are in the checkpoint)."""


@pytest.mark.parametrize(
    "sets",
    [{}, BEYOND_PAPER, ROLLOUT, FAULTS, PUFFS, {**ROLLOUT, **PUFFS}],
    ids=["paper-options", "beyond-paper-options", "rollout", "faults", "puffs", "rollout-puffs"],
)
def test_resume_continues_as_uninterrupted(tmp_path, tiny_maps, sets):
    full = train(_config(tiny_maps, **sets), tmp_path / "full", progress=False)
    part = train(_config(tiny_maps, **sets), tmp_path / "part", progress=False, stop_after_updates=full.updates // 2)
    assert part.stopped == "stop_after_updates"
    resumed = resume(tmp_path / "part", progress=False)
    assert resumed.updates == full.updates and resumed.episodes == full.episodes
    assert _rows(tmp_path / "part") == _rows(tmp_path / "full")


def test_run_folder_contents(tmp_path, tiny_maps):
    out = tmp_path / "run"
    train(_config(tiny_maps), out, progress=False)
    for name in (
        "config.toml",
        "metrics.csv",
        "checkpoint.pt",
        "best.pt",
        "final.pt",
        "learning_curve.png",
        "summary.json",
    ):
        assert (out / name).is_file(), name
    assert list(out.glob("events.out.tfevents.*"))
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    for key in (
        "train/episode_return",
        "train/steps",
        "train/success",
        "train/epsilon",
        "train/loss",
        "train/env_steps_per_s",
        "val/success_rate",
    ):
        assert key in header


@pytest.mark.parametrize(
    "item,fragment",
    [
        ("learner.nope=1", "unknown config key"),
        ("lr=-1", "lr"),
        ("train.n_envs=abc", "integer"),
        ("noequals", "key=value"),
        ('train.device="tpu"', "device"),
        ("train.target_success=nan", "target_success=nan must be a finite number"),
        ("train.eps_decay=inf", "eps_decay=inf must be a finite number"),
        ("learner.grad_clip=inf", "learner grad_clip=inf must be a finite number"),
        ("learner.lr=nan", "learner lr=nan must be a finite number"),
    ],
)
def test_bad_overrides_are_one_line_errors(item, fragment):
    with pytest.raises(PlumetraceError, match=fragment):
        run_config("addrqn", "tiny", overrides=[item])


def test_unknown_algo_and_preset():
    with pytest.raises(PlumetraceError, match="algo"):
        run_config("ppo", "tiny")
    with pytest.raises(PlumetraceError, match="preset"):
        run_config("addrqn", "huge")


def test_paper_preset_is_table_1():
    c = run_config("addrqn", "paper")
    lc, tc = c.learner, c.train
    assert (lc.lr, lc.tau, lc.batch_size, lc.seq_len, lc.hidden, lc.gamma) == (0.001, 0.01, 768, 75, 1024, 0.999)
    assert (tc.max_steps, tc.eps_max, tc.eps_min, tc.eps_decay, tc.explore_episodes, tc.episodes) == (
        5000,
        1.0,
        0.05,
        100.0,
        22000,
        23000,
    )
    flags = {
        a: (
            run_config(a, "paper").learner.recurrent,
            run_config(a, "paper").learner.double,
            run_config(a, "paper").learner.action_input,
        )
        for a in ("dqn", "drqn", "ddrqn", "adrqn", "addrqn")
    }
    assert flags == {
        "dqn": (False, False, False),
        "drqn": (True, False, False),
        "ddrqn": (True, True, False),
        "adrqn": (True, False, True),
        "addrqn": (True, True, True),
    }


def test_cli_train_resume_and_errors(tmp_path, tiny_maps, capsys):
    out = tmp_path / "cli"
    args = [
        "train",
        "--algo",
        "adrqn",
        "--preset",
        "tiny",
        "--agents",
        "1",
        "--quiet",
        "--out",
        str(out),
        "--set",
        f'train.dataset="{tiny_maps}"',
        "--set",
        "train.episodes=20",
    ]
    assert main(args) == 0
    assert "train: " in capsys.readouterr().out
    assert main(["train", "--resume", "--quiet", "--out", str(out), "--set", "train.episodes=30"]) == 0
    assert main(["train", "--preset", "tiny", "--quiet", "--out", str(tmp_path / "x"), "--set", "bogus=1"]) == 2
    assert "unknown config key" in capsys.readouterr().err
    assert main(["train", "--resume", "--quiet", "--out", str(tmp_path / "none")]) == 2


def _cli_train_one_agent(out, tiny_maps) -> int:
    args = ["train", "--preset", "tiny", "--agents", "1", "--quiet", "--out", str(out)]
    return main(args + ["--set", f'train.dataset="{tiny_maps}"', "--set", "episodes=20"])


def _cli_make_suite(suite, tiny_maps) -> int:
    args = ["suite", "make", "--dataset", tiny_maps, "--episodes", "8", "--agents", "1", "--max-steps", "30"]
    return main(args + ["--out", str(suite)])


def _cli_evaluate(checkpoint, suite, tiny_maps, *extra) -> int:
    args = ["evaluate", "--checkpoint", str(checkpoint), "--suite", str(suite), "--dataset", tiny_maps, "--quiet"]
    return main(args + list(extra))


def test_cli_evaluate_checkpoint(tmp_path, tiny_maps, capsys):
    out, suite = tmp_path / "run", tmp_path / "suite.json"
    assert _cli_train_one_agent(out, tiny_maps) == 0
    assert _cli_make_suite(suite, tiny_maps) == 0
    assert _cli_evaluate(out / "best.pt", suite, tiny_maps, "--out", str(tmp_path / "eval")) == 0
    assert "Success Rate" in capsys.readouterr().out
    assert _cli_evaluate(out / "checkpoint.pt", suite, tiny_maps) == 2
    assert "not a plumetrace model file" in capsys.readouterr().err  # a run checkpoint is no model


@pytest.mark.parametrize("n_agents,n_sources", [(1, 1), (5, 3)])
def test_trains_for_any_swarm_and_source_count(tmp_path, n_agents, n_sources):
    from plumetrace.scenarios import GeneratorConfig, GridConfig, generate, save

    ds = generate(GeneratorConfig(grid=GridConfig(4, 4, 2), n_sources=n_sources, n_maps=2, n_train=1, seed=1))
    path = save(ds, tmp_path / "maps.npz")
    config = run_config(
        "addrqn",
        "tiny",
        n_agents=n_agents,
        overrides=[
            f'train.dataset="{path}"',
            "train.episodes=20",
            "train.val_every=10",
            "train.val_episodes=4",
            "train.observe_found_count=true",
            "learner.delta_features=true",
        ],
    )
    result = train(config, tmp_path / "run", progress=False)
    assert result.episodes >= 20 and result.updates > 0 and result.best["success_rate"] is not None


def test_device_cpu_trains_and_cuda_without_a_gpu_is_a_one_line_error(tmp_path, tiny_maps):
    import torch

    a = train(_config(tiny_maps), tmp_path / "a", progress=False)
    b = train(_config(tiny_maps, **{"train.device": '"cpu"'}), tmp_path / "b", progress=False)
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b") and a.updates == b.updates
    if not torch.cuda.is_available():
        with pytest.raises(PlumetraceError, match="no CUDA GPU"):
            train(_config(tiny_maps, **{"train.device": '"cuda"'}), tmp_path / "c", progress=False)
        assert not (tmp_path / "c").exists()  # nothing half-written


def test_max_updates_stops_at_the_budget_and_a_resume_may_raise_it(tmp_path, tiny_maps):
    result = train(_config(tiny_maps, **{"train.max_updates": 12}), tmp_path / "run", progress=False)
    assert result.stopped == "max_updates" and result.updates == 12
    more = resume(tmp_path / "run", progress=False, overrides=["train.max_updates=20"])
    assert more.stopped == "max_updates" and more.updates == 20


def test_init_from_starts_from_a_models_weights_and_refuses_another_shape(tmp_path, tiny_maps):
    import torch

    from plumetrace.errors import PlumetraceError
    from plumetrace.learning.checkpoint import load_model
    from plumetrace.training.loop import Trainer

    first = train(_config(tiny_maps), tmp_path / "first", progress=False)
    model = first.out / "best.pt"
    tuned = Trainer(_config(tiny_maps, **{"train.init_from": f'"{model}"'}), tmp_path / "tuned", progress=False)
    weights = load_model(model)["state_dict"]
    assert all(torch.equal(tuned.learner.online.state_dict()[k], v) for k, v in weights.items())
    with pytest.raises(PlumetraceError, match="init_from=.*does not fit") as caught:
        Trainer(
            _config(tiny_maps, **{"train.init_from": f'"{model}"', "learner.hidden": 8}), tmp_path / "x", progress=False
        )
    assert "\n" not in str(caught.value)


def test_feature_names_follow_the_features_for_every_option():
    import itertools

    from plumetrace.envs.features import FeatureSpec

    for found, delta, visits, reach, faults in itertools.product(
        [False, True], [False, True], [False, True], [1, 4], [False, True]
    ):
        spec = FeatureSpec(found_count=found, delta=delta, visits=visits, visit_reach=reach, faults=faults)
        names = spec.names(3)
        assert len(names) == len(set(names)) == spec.size(3)


def test_init_from_a_model_without_fault_features_acts_as_it_did(tmp_path, tiny_maps):
    import numpy as np
    import torch

    from plumetrace.learning.policy import load_policy
    from plumetrace.training.loop import Trainer

    first = train(_config(tiny_maps, **ROLLOUT), tmp_path / "first", progress=False)
    sets = {
        **ROLLOUT,
        "train.init_from": f'"{first.out / "best.pt"}"',
        "learner.fault_features": "true",
        "train.faults": '"failures"',
    }
    wider = Trainer(_config(tiny_maps, **sets), tmp_path / "wider", progress=False)
    old = load_policy(first.out / "best.pt", wider.task)
    obs = wider.episodes.core.observation(wider.state.env)  # the faulty task's layout; every drone alive
    start = np.ones(len(obs), dtype=bool)
    new_policy = wider.episodes.actor
    new_policy.epsilon = 0.0
    a, _ = old.act(obs, old.initial_state(len(obs)), start, wider.state.env)
    b, _ = new_policy.act(obs, new_policy.initial_state(len(obs)), start, wider.state.env)
    assert np.array_equal(a, b)
    from plumetrace.learning.qlearner import learner_features

    lc, tc = wider.config.learner, wider.config.train
    names = learner_features(lc, tc.observe_found_count).names(2)
    new_columns = [i for i, name in enumerate(names) if name.endswith((".alive", ".age"))]
    assert len(new_columns) == 4 and torch.count_nonzero(wider.learner.online.obs_w[:, new_columns]) == 0


def test_noise_injection_reads_the_injected_episodes_through_the_realistic_floor_and_misses(tmp_path, tiny_maps):
    import numpy as np

    from plumetrace.training.loop import Trainer

    trainer = Trainer(
        _config(tiny_maps, **{"train.noisy_share": 0.5, "train.n_envs": 64}), tmp_path / "run", progress=False
    )
    run, episodes = trainer.state, trainer.episodes
    assert 0 < run.noisy.sum() < 64  # drawn per episode
    state, core = run.env, episodes.core
    run.noisy[:] = np.arange(64) % 2 == 0
    before = state.readings.copy()
    out = episodes.sensed(run, state, rows=np.arange(64) < 40)
    assert np.array_equal(out[40:], before[40:])  # rows not read afresh keep their readings
    floor = episodes.injected.relative_floor * core.field_max[state.map_index]
    noisy, plain = out[:40][run.noisy[:40]], out[:40][~run.noisy[:40]]
    assert ((noisy == 0) | (noisy >= floor[:40][run.noisy[:40]][:, None])).all()
    exact = core.read(state, np.arange(40), np.random.default_rng(0)) > 0  # the plume is there
    assert (noisy == 0).sum() > (plain == 0).sum() or not exact.any()
    with pytest.raises(PlumetraceError, match="noisy_share"):
        _config(tiny_maps, **{"train.noisy_share": 1.5})
