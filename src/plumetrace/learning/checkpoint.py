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


def _save(obj, path: Path) -> Path:
    atomic_write(Path(path), lambda tmp: torch.save(obj, tmp))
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
    return _save(obj, path)


def load_model(path) -> dict:
    """Read a model file, refusing other files with a one-line message."""
    path = Path(path)
    check(path.is_file(), f"model file {str(path)!r} does not exist")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same one-line answer
        raise PlumetraceError(
            f"file {str(path)!r} is not a plumetrace model file or is damaged "
            f"({type(exc).__name__}; a run's model files are best.pt and final.pt)"
        ) from None
    check(
        isinstance(obj, dict) and obj.get("format") == MODEL_FORMAT,
        f"file {str(path)!r} is not a plumetrace model file (a run checkpoint? use best.pt or final.pt)",
    )
    check(
        obj.get("version") == VERSION,
        f"model file {str(path)!r} has version {obj.get('version')!r}; this plumetrace reads {VERSION}",
    )
    return obj
