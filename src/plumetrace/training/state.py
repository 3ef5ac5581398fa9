"""The training loop's state as one value, and its conversion to checkpoint data and back.

Checkpoint data holds tensors and plain Python values only (dicts, lists, str, int, float, bool,
None), so a checkpoint loads with ``torch.load(weights_only=True)`` and a crafted file cannot run
code. ``to_data`` converts any state value field by field (arrays become tensors, random
generators their bit-generator state); ``restore`` reads data back into a freshly built state of
the same run, which gives every value its type (an array stays an array, a generator is set in
place, so whoever holds it sees the restored stream).
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch

from plumetrace.envs.core import CoreState
from plumetrace.errors import PlumetraceError, check
from plumetrace.learning.policy import QMemory

RECENT = 100
"""Finished episodes kept for the progress bar's success rate."""


def _no_best() -> dict:
    return {"score": None, "success_rate": None, "steps_mean": None, "updates": None, "episodes": None}


@dataclass
class LoopState:
    """Everything of a run that changes while it trains, except the learner and the replay buffer."""

    env: CoreState
    """The E episodes in flight (positions, found sets, faults...)."""
    memory: QMemory
    """The actor's recurrent state and per-row memory."""
    rng: dict[str, np.random.Generator]
    """The run's named random streams (starts, noise, exploration, replay, maps, injection)."""
    episode_start: np.ndarray
    """(E,) bool: the row's episode starts at the next step."""
    ep_return: np.ndarray
    """(E,) return so far of the episode in flight."""
    noisy: np.ndarray
    """(E,) bool: the row's episode reads under noise injection (train.noisy_share)."""
    map_seed: int | None = None
    """Seed of the fresh map pool in use (None: the training maps)."""
    episodes: int = 0
    """Episodes finished."""
    env_steps: int = 0
    """Single-episode steps taken (E per joint step)."""
    iterations: int = 0
    """Loop iterations done (joint steps on the replay path, rollouts on the rollout path)."""
    update_credit: float = 0.0
    """Updates owed to the replay path's updates_per_step, not yet made."""
    next_val: int = 0
    """Update count at which the next validation runs."""
    bad_vals: int = 0
    """Validations in a row without a better model (for patience)."""
    best: dict = field(default_factory=_no_best)
    """The best validation so far: score, success_rate, steps_mean, updates, episodes."""
    recent: deque = field(default_factory=lambda: deque(maxlen=RECENT))
    """(return, steps, success) of the latest finished episodes."""
    window: list = field(default_factory=list)
    """(return, steps, success) of the episodes finished since the last metrics row."""
    losses: list = field(default_factory=list)
    """The learner's metrics of the updates since the last metrics row."""
    rows: list = field(default_factory=list)
    """Every metrics row written so far."""
    wall: float = 0.0
    """Wall seconds the run trained before it was last resumed."""


def to_data(value):
    """``value`` as checkpoint data (see the module docstring)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_data(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.random.Generator):
        return value.bit_generator.state
    if isinstance(value, np.ndarray):
        return value.tolist() if value.dtype.kind == "U" else torch.from_numpy(np.array(value))
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, dict):
        return {k: to_data(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, deque)):
        return [to_data(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"{type(value).__name__} is not checkpoint data")


def restore(template, data, where: str):
    """``data`` (from ``to_data``) read back into the types of ``template``, a freshly built value
    of the same run; ``where`` names the value in errors. A missing key or a value that does not
    fit (another type, shape or dtype) is a one-line PlumetraceError; a key may be missing where the
    template holds None (a part this run does not use, added after the file was written). A
    scalar must have the template's type (an int fits a float; a bool is no int); a None template
    takes any data."""
    if dataclasses.is_dataclass(template):
        check(isinstance(data, dict), f"{where} is not a table")
        for f in dataclasses.fields(template):  # a part off in this run (None) may predate the file
            check(f.name in data or getattr(template, f.name) is None, f"{where} has no {f.name!r}")
        return type(template)(
            **{
                f.name: restore(getattr(template, f.name), data.get(f.name), f"{where}.{f.name}")
                for f in dataclasses.fields(template)
            }
        )
    if isinstance(template, np.random.Generator):
        try:
            template.bit_generator.state = data
        except (TypeError, ValueError, KeyError):
            raise PlumetraceError(f"{where} is not a random generator's state") from None
        return template
    if isinstance(template, np.ndarray) and template.dtype.kind == "U":  # text (the puffs' stability classes)
        text = np.array(data, dtype=template.dtype) if isinstance(data, list) else None
        check(text is not None and text.shape == template.shape, f"{where} does not fit this run")
        return text
    if isinstance(template, (np.ndarray, torch.Tensor)):
        return _restore_array(template, data, where)
    if isinstance(template, tuple) or (isinstance(template, list) and template and _structured(template[0])):
        check(isinstance(data, list) and len(data) == len(template), f"{where} is not a list of {len(template)}")
        out = [restore(t, d, f"{where}[{i}]") for i, (t, d) in enumerate(zip(template, data))]
        return tuple(out) if isinstance(template, tuple) else out
    if isinstance(template, (deque, list)):
        check(isinstance(data, list), f"{where} is not a list")
        return deque(data, maxlen=template.maxlen) if isinstance(template, deque) else data
    if isinstance(template, dict) and template:
        check(isinstance(data, dict), f"{where} is not a table")
        for key in template:
            check(key in data, f"{where} has no {key!r}")
        return {k: restore(template[k], v, f"{where}.{k}") if k in template else v for k, v in data.items()}
    if isinstance(template, np.generic):
        template = template.item()
    if isinstance(template, (bool, int, float, str)):
        return _restore_scalar(template, data, where)
    if template is None and isinstance(data, torch.Tensor):  # an optional array the fresh state has not made yet
        return data.numpy()
    return data


def _structured(value) -> bool:
    """Whether list items like ``value`` are restored one by one (generators, arrays, records)."""
    return isinstance(value, (np.random.Generator, np.ndarray, torch.Tensor)) or dataclasses.is_dataclass(value)


def _restore_array(template, data, where: str):
    """A tensor of the template's shape and dtype, as the template's kind (array or tensor)."""
    dtype = (
        template.dtype if isinstance(template, torch.Tensor) else torch.from_numpy(np.empty(0, template.dtype)).dtype
    )
    check(
        isinstance(data, torch.Tensor) and tuple(data.shape) == tuple(template.shape) and data.dtype == dtype,
        f"{where} does not fit this run (shape {tuple(template.shape)}, dtype {dtype})",
    )
    return data.detach().numpy() if isinstance(template, np.ndarray) else data.detach().to(template.device)


def _restore_scalar(template, data, where: str):
    """``data`` if it is a scalar of the template's type (an int for a float becomes a float)."""
    if isinstance(template, bool):
        fits, kind = isinstance(data, bool), "true or false"
    elif isinstance(template, float):
        fits, kind = isinstance(data, (int, float)) and not isinstance(data, bool), "a number"
    elif isinstance(template, int):
        fits, kind = isinstance(data, int) and not isinstance(data, bool), "an integer"
    else:
        fits, kind = isinstance(data, str), "a string"
    check(fits, f"{where} must be {kind}, not {type(data).__name__}")
    return float(data) if isinstance(template, float) else data
