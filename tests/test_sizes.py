"""Sizes the machine cannot hold are refused in one line, before any work or disk write, naming
the setting and its largest value here (errors.check_size / check_sizes)."""

import re

import pytest

import plumetrace.errors as errors
from plumetrace.cli import main
from plumetrace.errors import PlumetraceError, check_size, check_sizes

GB = 10**9


@pytest.fixture
def eight_gb(monkeypatch):
    """A machine with 8 GB available, whatever this one has: the limits below do not move."""
    monkeypatch.setattr(errors, "available_memory", lambda: 8 * GB)


def one_line(capsys, *words):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in err, err
    return err


def largest(message: str) -> int:
    return int(re.search(r"at most (\d+)\)", message).group(1))


def test_check_size_names_the_largest_value_that_fits(eight_gb):
    check_size("n", 100, lambda n: n * 1e6)
    with pytest.raises(PlumetraceError) as e:
        check_size("n", 10**12, lambda n: n * 1e6)
    assert largest(str(e.value)) == int(0.8 * 8 * GB / 1e6)
    assert str(e.value).startswith("n=1000000000000 would need about 1e+03 PB")
    # of several settings, the one whose smallest value saves the most is named
    with pytest.raises(PlumetraceError, match=r"^b=10000000 .*\(b: at most 6399\)$"):
        check_sizes({"a": 10, "b": 10**7}, lambda a, b: a * 1e3 + b * 1e6)


@pytest.mark.parametrize(
    "setting, name",
    [
        ("learner.hidden=1000000000", "learner.hidden=1000000000"),
        ("train.replay_size=100000000000", "train.replay_size=100000000000"),
        ("learner.batch_size=1000000000", "learner.batch_size=1000000000"),
        ("train.val_episodes=100000000000", "train.val_episodes=100000000000"),
    ],
)
def test_train_sizes_beyond_memory_are_refused_before_the_run_folder(eight_gb, tmp_path, capsys, setting, name):
    out = tmp_path / "run"
    argv = ["train", "--preset", "tiny", "--quiet", "--out", str(out), "--set", "train.val_every=1"]
    for item in setting.split():
        argv += ["--set", item]
    assert main(argv) == 2
    message = one_line(capsys, name, "memory", "at most")
    assert largest(message) >= 1
    assert not out.exists()


def test_a_rollout_too_long_for_memory_is_refused(eight_gb, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--quiet", "--out", str(out), "--set", "train.rollout_len=1000000000"]) == 2
    message = one_line(capsys, "train.rollout_len=1000000000", "at most")
    assert 16 <= largest(message) < 10**6  # the preset's 16 fits, a billion steps do not
    assert not out.exists()


def test_the_largest_value_named_is_accepted(eight_gb, tmp_path, capsys):
    """The limit the message gives is a real one: the run at that value passes the check."""
    from plumetrace.training.config import check_run_size, run_config

    config = run_config("addrqn", "tiny", overrides=["learner.batch_size=1000000000"])
    with pytest.raises(PlumetraceError) as e:
        check_run_size(config, 12, 8**3)
    ok = run_config("addrqn", "tiny", overrides=[f"learner.batch_size={largest(str(e.value))}"])
    check_run_size(ok, 12, 8**3)
    with pytest.raises(PlumetraceError):
        check_run_size(
            run_config("addrqn", "tiny", overrides=[f"learner.batch_size={largest(str(e.value)) + 1}"]), 12, 8**3
        )


@pytest.mark.parametrize("preset", ["fast", "replay", "tiny", "paper"])
def test_the_presets_fit_in_a_small_machine(preset):
    from plumetrace.learning.qlearner import learner_features
    from plumetrace.training.config import run_bytes, run_config

    config = run_config("addrqn", preset, n_agents=2)
    n_features = learner_features(config.learner, False).size(2)
    assert run_bytes(config, n_features, 16**3) < (6 if preset == "paper" else 0.5) * GB


def test_network_parameters_track_the_real_network():
    from plumetrace.learning.config import network_parameters
    from plumetrace.learning.qlearner import learner_features, make_network
    from plumetrace.training.config import run_config

    for preset in ("fast", "replay", "tiny"):
        config = run_config("addrqn", preset, n_agents=3)
        columns = learner_features(config.learner, False).names(3)
        real = sum(p.numel() for p in make_network(config.learner, 3, len(columns), columns=columns).parameters())
        assert real == pytest.approx(network_parameters(config.learner, 3, len(columns)), rel=0.05)


@pytest.mark.parametrize(
    "setting, words",
    [
        ("train.threads=100000", ["threads=100000", "at most 256"]),
        ("train.target_success=nan", ["target_success=nan", "finite"]),
    ],
)
def test_train_settings_out_of_range_are_refused(tmp_path, capsys, setting, words):
    out = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--quiet", "--out", str(out), "--set", setting]) == 2
    one_line(capsys, *words)
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--agents", "1000000"], ["agents 1000000", "cells"]),
        (["--agents", "2", "--max-steps", "100000000000"], ["max_steps=100000000000", "at most"]),
    ],
)
def test_simulate_sizes_are_refused_before_the_episode(eight_gb, tmp_path, capsys, argv, words):
    out = tmp_path / "sim"
    assert main(["simulate", "--policy", "random", "--map", "0", "--out", str(out), *argv]) == 2
    one_line(capsys, *words)
    assert not out.exists()


@pytest.mark.parametrize(
    ("setting", "named"),
    [
        (["--test-episodes", "1000000000000"], "--test-episodes=1000000000000"),  # the test suite
        (["--set", "learner.hidden=1000000000"], "learner.hidden=1000000000"),  # every trial's run
    ],
)
def test_reproduce_checks_sizes_before_the_first_trial(eight_gb, tmp_path, capsys, monkeypatch, setting, named):
    import plumetrace.experiments.reproduce as reproduce

    monkeypatch.setattr(reproduce, "_run_on_ray", lambda *a, **k: pytest.fail("trained before the size check"))
    out = tmp_path / "sweep"
    argv = ["reproduce", "table2", "--preset", "tiny", "--seeds", "1", *setting]
    assert main([*argv, "--out", str(out)]) == 2
    one_line(capsys, named, "at most")
    assert not out.exists()
