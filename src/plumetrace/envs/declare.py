"""The hidden-count task (``EnvConfig.task = "declare"``, docs/hidden-count.md): the swarm is not
told how many sources there are, and nothing tells it when it has found them all; it ends the
search itself.

- Actions: every drone gets a seventh action, ``DECLARE`` (6): the swarm declares the search
  complete when any live drone takes it. A declaring drone does not move that step (it stays on
  its cell, which counts as a step there, as a blocked move does); the others move as usual,
  and their finds of that step count before the declaration is judged.
- End: the episode terminates at the declaration (not when the last source is found) and is
  truncated, undeclared, at ``max_steps``.
- Reward: the task's reward rule each step (+10 per new source, else -1), and at the
  declaration ``-miss_penalty`` for every source still unfound (a missed source costs more than
  the steps an early stop saves).
- Nothing in the observation or the info tells the count or how many remain:
  ``observe_found_count`` is refused in this mode (its bound is the count), the shells' info
  has no ``is_success`` before the end, and the maps' padding slots (datasets with a varying
  count, scenarios/dataset.py) start found, so the found mask's slots past a map's count never
  rise.

The core calls ``declarations`` once per step in this mode; the paper's task never reaches it.
"""

from __future__ import annotations

import numpy as np

TASKS = ("paper", "declare")
"""``EnvConfig.task``: "paper" (told count: the episode ends when the last source is found) or
"declare" (hidden count: the swarm declares the end)."""
DECLARE = 6
"""The declare action's index (after the six moves)."""
DEFAULT_MISS_PENALTY = 100.0
"""``EnvConfig.miss_penalty``'s default: the reward lost per source unfound at a declaration."""


def move_table(moves: np.ndarray, task: str) -> np.ndarray:
    """The per-action cell displacements (A, 3): the six moves, and in the declare task a zero
    row for DECLARE (the declaring drone stays where it is)."""
    if task != "declare":
        return moves
    return np.concatenate([moves, np.zeros((1, 3), dtype=moves.dtype)])


def declarations(core, state, actions: np.ndarray, reward: np.ndarray, acting: np.ndarray | None = None) -> np.ndarray:
    """The rows (E,) bool whose swarm declares in this step (a drone of ``acting`` (E, N), all
    without faults, took DECLARE), after the step's finds: marks them in ``state.declared`` and
    charges ``miss_penalty`` per real source still unfound in ``reward`` (E,), in place."""
    said = actions == DECLARE
    if acting is not None:
        said &= acting
    declared = said.any(axis=1)
    if declared.any():
        missed = core.n_sources - state.found[declared].sum(axis=1)  # padding slots start found
        reward[declared] -= core.config.miss_penalty * missed
    state.declared = declared
    return declared
