"""The wind frame: the learner sees every task as if the wind blew along +x.

A real swarm knows the wind heading from its anemometer. Rather than feeding the heading to the
network (which would then have to learn the search once per heading), the learner's input is
turned into the wind's frame: a quarter turn about the vertical axis, about the grid's centre,
that takes the wind heading to +x. Cells in the observation are turned into that frame, the
legal-move masks follow, and the network's moves (in the frame) are turned back into the world's
moves before they reach the env. A map and its wind rotated together therefore give the learner
exactly the same input (tested).

Headings that are not multiples of 90 degrees are turned by the nearest quarter turn: the plume
then runs up to 45 degrees off the frame's x axis, as the grid itself cannot be turned by less.
With ``wind_frame=False`` (the paper) the frame is the world.
"""

from __future__ import annotations

import numpy as np

from plumetrace.envs.core import MOVES, OBS_PER_AGENT


class WindFrame:
    """The quarter turn taking ``wind_direction`` (degrees from +x) to +x on a grid (nx, ny, nz)."""

    def __init__(self, wind_direction: float, grid_shape, enabled: bool = True):
        self.turns = int(round(float(wind_direction) / 90.0)) % 4 if enabled else 0
        nx, ny, nz = (int(g) for g in grid_shape)
        self.world_shape = (nx, ny, nz)
        self.grid_shape = (ny, nx, nz) if self.turns % 2 else (nx, ny, nz)
        # frame move m' -> world move R(+theta) m'; world cell -> frame cell by R(-theta)
        world_moves = _turn(MOVES, self.turns)
        self.world_action = np.array(
            [int(np.flatnonzero((MOVES == m).all(axis=1))[0]) for m in world_moves], dtype=np.int64
        )
        """(6,) the world action of each frame action."""

    @property
    def identity(self) -> bool:
        return self.turns == 0

    def cells(self, cells: np.ndarray) -> np.ndarray:
        """World cells (..., 3) -> frame cells (..., 3), about the grid's centre."""
        if self.identity:
            return cells
        nx, ny, _ = self.world_shape
        fx, fy, _ = self.grid_shape
        twice = np.stack([2 * cells[..., 0] - (nx - 1), 2 * cells[..., 1] - (ny - 1)], axis=-1)
        turned = _turn(twice, -self.turns)
        out = np.array(cells, copy=True)
        out[..., 0] = (turned[..., 0] + (fx - 1)) // 2
        out[..., 1] = (turned[..., 1] + (fy - 1)) // 2
        return out

    def observation(self, observation: np.ndarray, n_agents: int) -> np.ndarray:
        """A joint observation (E, obs_size) with every agent's cell in the frame."""
        if self.identity:
            return observation
        out = observation.copy()
        per = out[:, : n_agents * OBS_PER_AGENT].reshape(len(out), n_agents, OBS_PER_AGENT)
        per[:, :, 1:] = self.cells(np.rint(per[:, :, 1:]).astype(np.int64))
        return out

    def to_world(self, actions: np.ndarray) -> np.ndarray:
        """Frame actions (any shape) -> the world actions the env takes."""
        return actions if self.identity else self.world_action[actions]

    def to_frame(self, actions: np.ndarray) -> np.ndarray:
        """World actions (any shape) -> the frame actions that take them (a teacher's moves)."""
        return actions if self.identity else np.argsort(self.world_action)[actions]


def _turn(xy: np.ndarray, turns: int) -> np.ndarray:
    """Integer (..., 2) vectors (or (..., 3), z kept) turned by ``turns`` quarter turns anticlockwise."""
    x, y = xy[..., 0], xy[..., 1]
    for _ in range(turns % 4):
        x, y = -y, x
    out = np.array(xy, copy=True)
    out[..., 0], out[..., 1] = x, y
    return out
