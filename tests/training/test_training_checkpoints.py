"""Run checkpoints and model files are data: a crafted pickle runs nothing and is refused in one
line, and a checkpoint missing a part names it."""

import pytest
import torch
from tests.training.test_training_loop import ROLLOUT, _config

from plumetrace.errors import PlumetraceError
from plumetrace.training import resume, train
from plumetrace.training.run_folder import RunFolder


class _Payload:
    """Unpickling this would write ``marker``: the attack a data-only loader must refuse."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _crafted(path, marker) -> None:
    """A file in torch.save's format whose unpickling writes ``marker``."""
    torch.save({"format": "plumetrace-run-checkpoint", "version": 2, "x": _Payload(marker)}, path)


def test_the_crafted_payload_is_live(tmp_path):
    control = tmp_path / "control"
    _crafted(tmp_path / "file.pt", control)
    torch.load(tmp_path / "file.pt", weights_only=False)  # what a pickle loader would do
    assert control.exists()


def test_a_crafted_checkpoint_is_refused_and_runs_nothing(tmp_path, tiny_maps):
    out, marker = tmp_path / "run", tmp_path / "pwned"
    train(_config(tiny_maps), out, progress=False, stop_after_updates=5)
    _crafted(out / "checkpoint.pt", marker)
    with pytest.raises(PlumetraceError, match="not plain data") as caught:
        resume(out, progress=False)
    assert "\n" not in str(caught.value) and not marker.exists()


def test_a_crafted_init_from_model_is_refused_and_runs_nothing(tmp_path, tiny_maps):
    model, marker = tmp_path / "model.pt", tmp_path / "pwned"
    _crafted(model, marker)
    with pytest.raises(PlumetraceError, match="init_from|model file") as caught:
        train(_config(tiny_maps, **{"train.init_from": f'"{model}"'}), tmp_path / "run", progress=False)
    assert "\n" not in str(caught.value) and not marker.exists()


@pytest.mark.parametrize("sets", [{}, ROLLOUT], ids=["replay", "rollout"])
def test_a_checkpoint_loads_without_pickled_objects(tmp_path, tiny_maps, sets):
    out = tmp_path / "run"
    train(_config(tiny_maps, **sets), out, progress=False, stop_after_updates=5)
    data = torch.load(out / "checkpoint.pt", weights_only=True)  # raises on anything but data
    assert data["format"] == "plumetrace-run-checkpoint" and "loop" in data


@pytest.mark.parametrize("drop", [("loop", "episodes"), ("loop", "env", "positions"), ("replay", "obs"), ("learner",)])
def test_a_checkpoint_missing_a_part_names_it(tmp_path, tiny_maps, drop):
    out = tmp_path / "run"
    train(_config(tiny_maps), out, progress=False, stop_after_updates=5)
    data = RunFolder(out).load_checkpoint()
    table = data
    for key in drop[:-1]:
        table = table[key]
    del table[drop[-1]]
    RunFolder(out).save_checkpoint({k: v for k, v in data.items() if k not in ("format", "version")})
    with pytest.raises(PlumetraceError, match=repr(drop[-1])) as caught:
        resume(out, progress=False)
    assert "\n" not in str(caught.value)
