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


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory, tiny_maps):
    """A run folder stopped after 5 updates on each path (replay; rollout with fresh maps)."""
    outs = {}
    for name, sets in (("replay", {}), ("rollout", ROLLOUT)):
        outs[name] = tmp_path_factory.mktemp(name) / "run"
        train(_config(tiny_maps, **sets), outs[name], progress=False, stop_after_updates=5)
    return outs


WRONG_TYPES = [
    ("replay", ("loop", "episodes"), lambda v: "x", "episodes"),
    ("replay", ("loop", "episodes"), lambda v: True, "episodes"),
    ("replay", ("loop", "ep_return"), lambda v: v.to(torch.int64), "ep_return"),
    ("replay", ("loop", "window"), lambda v: 5, "window"),
    ("replay", ("loop", "memory", "h"), lambda v: v.double(), "memory.h"),
    ("replay", ("loop", "rng", "starts"), lambda v: "x", "rng.starts"),
    ("rollout", ("loop", "map_seed"), lambda v: "abc", "map_seed"),
    ("replay", ("replay", "head"), lambda v: "x", "head"),
    ("replay", ("replay", "head"), lambda v: 10**9, "head"),
    ("replay", ("replay", "filled"), lambda v: -1, "filled"),
    ("replay", ("replay", "obs"), lambda v: v.double(), "obs"),
    ("replay", ("config",), lambda v: "x", "config"),
    ("replay", ("loop",), lambda v: [1], "loop state is not a table"),
]


@pytest.mark.parametrize(
    "path,keys,change,named", WRONG_TYPES, ids=[f"{'.'.join(k)}-{i}" for i, (_, k, _, _) in enumerate(WRONG_TYPES)]
)
def test_a_checkpoint_part_of_the_wrong_type_names_it(tmp_path, checkpoints, path, keys, change, named):
    data = RunFolder(checkpoints[path]).load_checkpoint()
    table = data
    for key in keys[:-1]:
        table = table[key]
    table[keys[-1]] = change(table[keys[-1]])
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.toml").write_text((checkpoints[path] / "config.toml").read_text())
    RunFolder(out).save_checkpoint({k: v for k, v in data.items() if k not in ("format", "version")})
    with pytest.raises(PlumetraceError, match=named) as caught:
        resume(out, progress=False)
    assert "\n" not in str(caught.value)


def test_an_integer_where_the_checkpoint_had_a_float_resumes(tmp_path, checkpoints):
    data = RunFolder(checkpoints["replay"]).load_checkpoint()
    data["loop"]["wall"] = int(data["loop"]["wall"])
    out = tmp_path / "run"
    out.mkdir()
    RunFolder(out).save_checkpoint({k: v for k, v in data.items() if k not in ("format", "version")})
    assert resume(out, progress=False, stop_after_updates=6).updates >= 6


def test_a_part_this_run_does_not_use_may_be_missing_from_an_older_checkpoint():
    """restore: a field whose fresh value is None (an option off in this run, e.g. a part added to
    the loop state after the file was written) may be missing; any other missing field is a
    one-line error naming it."""
    import dataclasses

    import numpy as np

    from plumetrace.training.state import restore, to_data

    @dataclasses.dataclass
    class Part:
        steps: np.ndarray
        extra: np.ndarray | None = None

    data = to_data(Part(np.arange(3)))
    del data["extra"]
    back = restore(Part(np.zeros(3, dtype=np.int64)), data, "memory")
    assert back.extra is None and back.steps.tolist() == [0, 1, 2]
    del data["steps"]
    with pytest.raises(PlumetraceError, match="memory has no 'steps'"):
        restore(Part(np.zeros(3, dtype=np.int64)), data, "memory")
