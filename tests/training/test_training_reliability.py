"""A run folder is never half-replaced, never shared by two processes, and a resume refuses
settings its checkpoint cannot take."""

import fcntl

import pytest
from tests.training.test_training_loop import _config

from plumetrace.errors import PlumetraceError
from plumetrace.training import resume, train


def test_a_failed_train_leaves_the_existing_run_alone(tmp_path, tiny_maps):
    out = tmp_path / "run"
    train(_config(tiny_maps), out, progress=False)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(PlumetraceError, match="typo.npz"):
        train(_config(tiny_maps, **{"train.dataset": '"typo.npz"'}), out, progress=False)
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after == before


def test_a_second_process_cannot_train_into_a_locked_folder(tmp_path, tiny_maps):
    out = tmp_path / "run"
    out.mkdir()
    with open(out / ".lock", "a+") as other:  # another process holds the folder
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(PlumetraceError, match="in use by another training process"):
            train(_config(tiny_maps), out, progress=False)
    assert not (out / "metrics.csv").exists()
    train(_config(tiny_maps), out, progress=False)  # released: the folder is usable again
    assert (out / "metrics.csv").exists()


@pytest.mark.parametrize(
    "item", ["learner.hidden=64", "train.n_agents=3", "train.n_envs=4", 'train.dataset="other.npz"']
)
def test_resume_refuses_settings_the_checkpoint_cannot_take(tmp_path, tiny_maps, item):
    out = tmp_path / "run"
    train(_config(tiny_maps), out, progress=False, stop_after_updates=5)
    config_before = (out / "config.toml").read_text()
    with pytest.raises(PlumetraceError, match="cannot change"):
        resume(out, progress=False, overrides=[item])
    assert (out / "config.toml").read_text() == config_before
    assert resume(out, progress=False, overrides=["train.episodes=70"]).episodes >= 70


@pytest.mark.parametrize("name", [".lock", "metrics.csv"])
def test_a_received_run_folder_cannot_redirect_writes_through_a_link(tmp_path, tiny_maps, name):
    out = tmp_path / "run"
    train(_config(tiny_maps), out, progress=False, stop_after_updates=5)
    target = tmp_path / "elsewhere" / "victim.txt"  # a link to a file that must stay as it is (or absent)
    target.parent.mkdir()
    if name == "metrics.csv":
        target.write_text((out / name).read_text())
    before = target.read_bytes() if target.exists() else None
    (out / name).unlink()
    (out / name).symlink_to(target)
    try:
        resume(out, progress=False, stop_after_updates=10)
    except PlumetraceError as e:
        assert "symbolic link" in str(e) and "\n" not in str(e)
    assert (target.read_bytes() if target.exists() else None) == before
