"""Files of the learners, always written atomically (temporary file, then rename).

- A *model file* (``best.pt``, ``final.pt``, models/...): what acting needs -- the online network's
  weights, the learner settings, the task it was trained for and the features it expects. Plain
  tensors and Python scalars only, so it loads with ``torch.load(weights_only=True)``.
- A *run checkpoint* (``checkpoint.pt``): everything a stopped run needs to continue exactly as
  if it had not stopped -- learner (online, target, Adam), replay buffer, env batch state, actor
  memory, every random stream, counters and the metrics rows written so far.
"""

from __future__ import annotations

from pathlib import Path

import torch

from plumetrace.errors import PlumetraceError, check
from plumetrace.files import atomic_write

MODEL_FORMAT = "plumetrace-qmodel"
CHECKPOINT_FORMAT = "plumetrace-run-checkpoint"
VERSION = 1


def _save(obj, path: Path) -> Path:
    atomic_write(Path(path), lambda tmp: torch.save(obj, tmp))
    return Path(path)


def save_model(path, state_dict: dict, learner: dict, n_agents: int, n_features: int, found_count: bool,
               grid_shape, extra: dict | None = None) -> Path:
    """Write a model file (see the module docstring)."""
    obj = {"format": MODEL_FORMAT, "version": VERSION,
           "state_dict": {k: v.detach().clone() for k, v in state_dict.items()},
           "learner": dict(learner), "n_agents": int(n_agents), "n_features": int(n_features),
           "found_count": bool(found_count), "grid_shape": [int(g) for g in grid_shape],
           "extra": extra or {}}
    return _save(obj, path)


def load_model(path) -> dict:
    """Read a model file, refusing other files with a one-line message."""
    path = Path(path)
    check(path.is_file(), f"model file {str(path)!r} does not exist")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same one-line answer
        raise PlumetraceError(f"file {str(path)!r} is not a plumetrace model file or is damaged "
                              f"({type(exc).__name__}; a run's model files are best.pt and final.pt)") from None
    check(isinstance(obj, dict) and obj.get("format") == MODEL_FORMAT,
          f"file {str(path)!r} is not a plumetrace model file (a run checkpoint? use best.pt or final.pt)")
    check(obj.get("version") == VERSION,
          f"model file {str(path)!r} has version {obj.get('version')!r}; this plumetrace reads {VERSION}")
    return obj


def save_checkpoint(path, state: dict) -> Path:
    """Write a run checkpoint (see the module docstring)."""
    return _save({"format": CHECKPOINT_FORMAT, "version": VERSION, **state}, path)


def load_checkpoint(path) -> dict:
    """Read a run checkpoint written by save_checkpoint."""
    path = Path(path)
    check(path.is_file(), f"checkpoint {str(path)!r} does not exist (nothing to resume)")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001
        raise PlumetraceError(f"checkpoint {str(path)!r} is damaged ({type(exc).__name__})") from None
    check(isinstance(obj, dict) and obj.get("format") == CHECKPOINT_FORMAT,
          f"file {str(path)!r} is not a plumetrace run checkpoint")
    check(obj.get("version") == VERSION, f"checkpoint {str(path)!r} has version {obj.get('version')!r}")
    return obj
