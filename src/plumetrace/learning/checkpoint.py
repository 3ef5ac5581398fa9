"""Files of the learners, always written atomically (temporary file, then rename).

- A *model file* (``best.pt``, ``final.pt``, models/...): what acting needs -- the online network's
  weights, the learner settings, the task it was trained for and the features it expects (its
  FeatureSpec as a table; files written before it was stored imply it by their learner settings,
  learning/qlearner.py ``saved_features``), and ``n_actions`` when it is not the paper's 6 (7: a
  model of the declare task, with DECLARE). Plain tensors and Python scalars only, so it loads
  with ``torch.load(weights_only=True)``.
- A *run checkpoint* (``checkpoint.pt``) is the training loop's: training/run_folder.py.
"""

from __future__ import annotations

from pathlib import Path

import torch

from plumetrace.envs.features import FeatureSpec
from plumetrace.errors import PlumetraceError, check, check_size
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
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise OSError(f"torch.save failed ({first}); is the disk full?") from None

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
    n_actions: int = 6,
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
    if n_actions != 6:  # the paper's model files stay as they were
        obj["n_actions"] = int(n_actions)
    return save_data(obj, path)


def load_model(path) -> dict:
    """Read a model file, refusing other files and damaged ones (check_model) with a one-line message."""
    model = load_data(path, MODEL_FORMAT, VERSION, "model file", hint="a run's model files are best.pt and final.pt")
    try:
        check_model(model)
    except PlumetraceError as exc:
        raise PlumetraceError(f"model file {str(path)!r}: {exc}") from None
    return model


MAX_AGENTS = 64
"""The most drones a model file may say it was trained for (the CLI trains and evaluates 1..5)."""


def check_model(model: dict) -> None:
    """A model file's table has every part of the type and range save_model writes: the weights
    (named float tensors of finite values), the learner settings, the agent and feature counts,
    the grid, and a network that fits in memory (errors.check_size), so acting from it fails
    only where the task does not fit, with that said."""
    from plumetrace.learning.config import network_parameters
    from plumetrace.learning.qlearner import saved_features, saved_learner

    weights = model.get("state_dict")
    check(isinstance(weights, dict) and weights, "it has no 'state_dict' of weights")
    for name, tensor in weights.items():
        check(
            isinstance(name, str) and isinstance(tensor, torch.Tensor) and tensor.is_floating_point(),
            f"state_dict entry {name!r} is not a float tensor",
        )
        check(bool(torch.isfinite(tensor).all()), f"state_dict entry {name!r} holds NaN or infinite weights")
    for key, kind, what in (
        ("learner", dict, "a table of learner settings"),
        ("n_agents", int, f"an integer 1..{MAX_AGENTS}"),
        ("n_features", int, "an integer >= 1"),
        ("found_count", bool, "true or false"),
        ("grid_shape", list, "three integers >= 1"),
    ):
        value = model.get(key)
        check(
            isinstance(value, kind) and not (kind is int and isinstance(value, bool)), f"{key}={value!r} must be {what}"
        )
    check(1 <= model["n_agents"] <= MAX_AGENTS, f"n_agents={model['n_agents']!r} must be an integer 1..{MAX_AGENTS}")
    check(model["n_features"] >= 1, f"n_features={model['n_features']!r} must be an integer >= 1")
    grid = model["grid_shape"]
    check(
        len(grid) == 3 and all(type(n) is int and n >= 1 for n in grid),
        f"grid_shape={grid!r} must be three integers >= 1",
    )
    check(isinstance(model.get("extra", {}), dict), "extra must be a table")
    n_actions = model.get("n_actions", 6)
    check(type(n_actions) is int and n_actions in (6, 7), f"n_actions={n_actions!r} must be 6 or 7")
    check(isinstance(model.get("features", {}), dict), "features must be a table of feature options")
    try:
        learner, features = saved_learner(model), saved_features(model)
    except (TypeError, ValueError) as exc:  # PlumetraceError included: a setting out of range
        raise PlumetraceError(f"learner: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    n_agents = model["n_agents"]
    n_features = features.size(n_agents)
    check_size(
        "learner hidden",
        learner.hidden,
        lambda h: 3 * 4.0 * network_parameters(learner, n_agents, n_features, hidden=h),  # file, network, a copy
    )


def load_weights(network: torch.nn.Module, state: dict, what: str) -> None:
    """``network.load_state_dict(state)``, a missing, extra or misshapen tensor being a one-line
    error that names ``what`` the weights are (e.g. "model file 'best.pt'")."""
    try:
        network.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError) as exc:
        raise PlumetraceError(f"{what} does not fit its network ({fit_error(exc)})") from None


def fit_error(exc: Exception) -> str:
    """torch's load_state_dict error in one line: the missing, unexpected or misshapen tensors it
    lists under its "Error(s) in loading state_dict" heading, not the heading."""
    if isinstance(exc, KeyError) and exc.args:
        return f"no {exc.args[0]!r} in it"
    lines = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    if len(lines) > 1 and lines[0].startswith("Error(s) in loading state_dict"):
        lines = lines[1:]
    text = "; ".join(lines).rstrip(":. ") or type(exc).__name__
    return text if len(text) <= 240 else text[:237] + "..."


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
