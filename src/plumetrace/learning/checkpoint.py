"""Files of the learners, always written atomically (temporary file, then rename).

- A *model file* (``best.pt``, ``final.pt``, models/...): what acting needs -- the online network's
  weights, the learner settings, the task it was trained for and the features it expects (its
  FeatureSpec as a table; files written before it was stored imply it by their learner settings,
  learning/qlearner.py ``saved_features``). Plain tensors and Python scalars only, so it loads
  with ``torch.load(weights_only=True)``.
- A *run checkpoint* (``checkpoint.pt``) is the training loop's: training/run_folder.py.
"""

from __future__ import annotations

from pathlib import Path

import torch

from plumetrace.envs.features import FeatureSpec
from plumetrace.errors import PlumetraceError, check
from plumetrace.files import atomic_write

MODEL_FORMAT = "plumetrace-qmodel"
VERSION = 1


def save_data(obj, path: Path) -> Path:
    """Write ``obj`` (plain data) to ``path`` with torch.save, atomically."""

    def write(tmp: str) -> None:
        # through a Python file: a failed write (a full disk) is then an OSError with its errno,
        # which atomic_write reports in one line; given a path, torch raises an opaque RuntimeError
        with open(tmp, "wb") as f:
            try:
                torch.save(obj, f)
            except RuntimeError as exc:  # torch's archive closing over a failed write: the write's error
                if isinstance(exc.__context__, OSError):
                    raise exc.__context__ from None
                raise

    atomic_write(Path(path), write)
    return Path(path)


def save_model(
    path,
    state_dict: dict,
    learner: dict,
    n_agents: int,
    n_features: int,
    found_count: bool,
    grid_shape,
    features: FeatureSpec | None = None,
    extra: dict | None = None,
) -> Path:
    """Write a model file (see the module docstring)."""
    obj = {
        "format": MODEL_FORMAT,
        "version": VERSION,
        "state_dict": {k: v.detach().clone() for k, v in state_dict.items()},
        "learner": dict(learner),
        "n_agents": int(n_agents),
        "n_features": int(n_features),
        "found_count": bool(found_count),
        "grid_shape": [int(g) for g in grid_shape],
        "extra": extra or {},
    }
    if features is not None:
        obj["features"] = features.to_dict()
    return save_data(obj, path)


def load_model(path) -> dict:
    """Read a model file, refusing other files with a one-line message."""
    return load_data(path, MODEL_FORMAT, VERSION, "model file", hint="a run's model files are best.pt and final.pt")


def load_data(path, fmt: str, version: int, what: str, hint: str = "") -> dict:
    """The table that ``save_data`` wrote to ``path`` with ``"format": fmt`` and ``"version": version``,
    read with ``torch.load(weights_only=True)`` (nothing in the file is run). A missing, damaged
    or foreign file, or another version, is a one-line PlumetraceError naming ``what`` the file
    should be; ``hint`` ends the refusals of a file that exists."""
    path = Path(path)
    check(path.is_file(), f"{what} {str(path)!r} does not exist")
    tail = f"; {hint}" if hint else ""
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same one-line answer
        reason = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else type(exc).__name__
        raise PlumetraceError(f"{what} {str(path)!r} is damaged or not plain data ({reason}){tail}") from None
    check(isinstance(obj, dict) and obj.get("format") == fmt, f"file {str(path)!r} is not a plumetrace {what}{tail}")
    check(
        obj.get("version") == version,
        f"{what} {str(path)!r} has version {obj.get('version')!r}; this plumetrace reads version {version}{tail}",
    )
    return obj
