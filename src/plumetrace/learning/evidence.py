"""The swarm's evidence map: where one source could be, given every reading so far (beyond the paper).

Kept per env row beside the batched env, (E, n_cells) float32: the log-likelihood of "a source
at cell c" given every reading the swarm has taken this episode, and from it a compact summary
per drone that the Q-network reads (``summary``; FeatureSpec.evidence_top).

Model. A source at c of class s and strength q = Q/u reads q g_s(r - c; H) at receptor r (the
paper's Gaussian plume with ground reflection, the map's sigma scheme; in the wind's frame g
depends only on the displacement r - c, the receptor height and the stack height H = c_z). A
reading is quantised to a level (``reading_level``: exact zero, then bins of log10 reading), and
the likelihood of a level at a displacement is tabulated once per grid (``likelihood_table``):

- the source's own reading, its class and q drawn from uniform priors (STABILITY_CLASSES,
  Q_SCALES) and the sensor noise (NOISE_DECADES) spilling across a bin edge;
- with probability OTHER another source adds to it: the level is then any at or above the
  source's own (uniform), the only way a cell the plume does not reach explains a positive
  reading;
- a floor FLOOR on every level (what the model gets wrong costs a bounded amount).

Each reading then adds one slice of the table to every row's map: the map after t readings is
sum_t log P(level_t | r_t - c). Summing per reading treats q and the class as drawn afresh per
reading (a pseudo-likelihood): cheap enough to keep beside an env taking tens of thousands of
steps a second, where the planner's profile over (class, q) per hypothesis is not.

The summary (``summary``) reads the map with every visited cell masked (with the found count
told, a visited cell holds no unfound source, and every found source's cell was visited): the k
most likely cells, as each drone's offset to them (in the learner's frame, / (cells - 1)), their
posterior probabilities, and the posterior's entropy / log(n_cells).
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from plumetrace.physics import STABILITY_CLASSES, sigmas
from plumetrace.physics.plume import plume_frame

EDGES = np.concatenate([np.arange(-300.0, -30.0, 10.0), np.arange(-30.0, 4.0, 1.0)])
"""Bin edges of log10 reading: coarse in the far tails, one decade near the sources."""
ZERO_LOG10 = -323.0
"""A predicted log10 concentration below this reads as an exact zero (float64 underflow)."""
N_LEVELS = len(EDGES) + 2
"""Level 0 is an exact zero; levels 1..len(EDGES) + 1 the bins; level N_LEVELS means no reading."""
Q_SCALES = np.geomspace(0.25, 20.0, 8)
"""The emission scales q = Q/u (g/s over m/s) the likelihood averages over, equally likely."""
NOISE_DECADES = 0.05
"""Standard deviation of a log10 reading about its concentration (the sensor's relative noise)."""
OTHER = 0.3
"""Probability that another source adds to a reading."""
FLOOR = 1e-4
"""Share of every level's probability spread evenly (a bounded cost for model error)."""
NEG = np.float32(-1e30)
"""A visited cell's log-likelihood: adding readings keeps it there."""
GAP_NATS = 10.0
"""Log-likelihood gaps in the summary are divided by this (and capped at 1)."""
PLAUSIBLE_NATS = 3.0
"""A cell within this many nats of the most likely one counts as plausible in the summary."""
SAMPLE_STRIDE = 7
"""The summary counts plausible cells among every this-many-th cell (prime to the grid's sides)."""
CHUNK = 64
"""Rows the map's update takes at a time."""


def reading_level(readings: np.ndarray) -> np.ndarray:
    """Readings (any shape) -> level (int64): 0 for an exact zero, the bin of log10 reading from 1,
    N_LEVELS for no reading (a failed drone's negative sentinel)."""
    y = np.asarray(readings, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        log = np.log10(np.where(y > 0, y, 1.0))
    level = 1 + np.searchsorted(EDGES, log, side="right")
    return np.where(y > 0, level, np.where(y == 0, 0, N_LEVELS)).astype(np.int64)


@functools.lru_cache(maxsize=4)
def likelihood_table(grid_shape: tuple, cell_size: float, scheme: str, wind_direction: float) -> np.ndarray:
    """log P(level | displacement) float32 of shape (N_LEVELS + 1, nz, 2nx - 1, 2ny - 1, nz): index
    [level, receptor z, a, b, stack z] with a = c_x - r_x + nx - 1 and b = c_y - r_y + ny - 1 for a
    source at c and a receptor at r (the module docstring); the last level (no reading) is 0."""
    nx, ny, nz = (int(n) for n in grid_shape)
    A, B = 2 * nx - 1, 2 * ny - 1
    a = (nx - 1 - np.arange(A)) * cell_size  # receptor minus source, downwind axis
    b = (ny - 1 - np.arange(B)) * cell_size
    ox, oy = np.meshgrid(a, b, indexing="ij")
    down, cross = plume_frame(ox, oy, 0.0, 0.0, wind_direction)
    inside = down > 1e-9
    safe = np.where(inside, down, 1.0)
    z = np.arange(nz) * cell_size
    zr, zh = z[:, None, None, None], z[None, None, None, :]  # (receptor z, a, b, stack z)
    L = N_LEVELS
    own = np.zeros((nz * A * B * nz, L))
    flat = np.arange(own.shape[0]) * L
    for cls in STABILITY_CLASSES:
        sy, sz = sigmas(safe, cls, scheme)
        sy, sz, cr = sy[None, :, :, None], sz[None, :, :, None], cross[None, :, :, None]
        with np.errstate(divide="ignore"):
            vert = np.logaddexp(-((zr - zh) ** 2) / (2 * sz**2), -((zr + zh) ** 2) / (2 * sz**2))
            log_g = -np.log(2 * np.pi * sy * sz) - cr**2 / (2 * sy**2) + vert
            log_g = np.where(inside[None, :, :, None], log_g, -np.inf)
        for q in Q_SCALES:
            pred = ((log_g + np.log(q)) / np.log(10.0)).reshape(-1)
            zero = ~(pred >= ZERO_LOG10)
            level = np.where(zero, 0, 1 + np.searchsorted(EDGES, np.where(zero, 0.0, pred), side="right"))
            with np.errstate(invalid="ignore"):  # the edges beyond the last bins are infinite
                lo_edge = np.concatenate([[-np.inf], EDGES])[np.clip(level - 1, 0, len(EDGES))]
                hi_edge = np.concatenate([EDGES, [np.inf]])[np.clip(level - 1, 0, len(EDGES))]
                below = np.where(zero | (level <= 1), 0.0, _normal_cdf((lo_edge - pred) / NOISE_DECADES))
                above = np.where(zero | (level >= L - 1), 0.0, 1.0 - _normal_cdf((hi_edge - pred) / NOISE_DECADES))
            weight = 1.0 / (len(STABILITY_CLASSES) * len(Q_SCALES))
            own.reshape(-1)[flat + level] += weight * (1.0 - below - above)
            own.reshape(-1)[flat + np.maximum(level - 1, 1)] += weight * below
            own.reshape(-1)[flat + np.minimum(level + 1, L - 1)] += weight * above
    # another source adds: from own level b (a zero counts as the lowest bin) uniform over b..L-1
    start = own.copy()
    start[:, 1] += start[:, 0]
    start[:, 0] = 0.0
    spread = np.cumsum(start[:, 1:] / (L - np.arange(1, L)), axis=1)
    other = np.concatenate([np.zeros((len(own), 1)), spread], axis=1)
    p = (1.0 - OTHER) * own + OTHER * other
    p = (1.0 - FLOOR) * p + FLOOR / L
    table = np.zeros((L + 1, nz, A, B, nz), dtype=np.float32)
    table[:L] = np.log(p).reshape(nz, A, B, nz, L).transpose(4, 0, 1, 2, 3)
    table.setflags(write=False)
    return table


class EvidenceModel:
    """The likelihood table of one task's grid and wind, and the map's update and summary."""

    def __init__(self, grid_shape, cell_size: float, scheme: str, wind_direction: float, top: int):
        """Cells in ``grid_shape`` (the learner's frame), the wind blowing towards
        ``wind_direction`` in that frame; ``top`` most likely cells in the summary."""
        self.grid_shape = tuple(int(n) for n in grid_shape)
        nx, ny, nz = self.grid_shape
        self.n_cells, self.top = nx * ny * nz, int(top)
        self.table = likelihood_table(self.grid_shape, float(cell_size), str(scheme), float(wind_direction))
        # windows[level, receptor z, a0, b0] is the (nz, nx, ny) block of every source cell
        self.windows = sliding_window_view(self.table, (nx, ny), axis=(2, 3))
        self.coords = np.stack(np.unravel_index(np.arange(self.n_cells), self.grid_shape), axis=-1)
        self.span = np.maximum(np.asarray(self.grid_shape, dtype=np.float32) - 1.0, 1.0)
        self.strides = np.array([ny * nz, nz, 1], dtype=np.int64)
        near = np.stack(np.meshgrid(*([np.arange(-1, 2)] * 3), indexing="ij"), axis=-1).reshape(-1, 3)
        self.near = near[np.abs(near).sum(axis=1) > 0]  # the 26 neighbours a summary cell suppresses
        around = np.clip(self.coords[:, None, :] + self.near, 0, np.array(self.grid_shape) - 1)
        self.around = np.concatenate([np.arange(self.n_cells)[:, None], around @ self.strides], axis=1)
        """(n_cells, 27): each cell and its neighbours (clipped to the grid), the cells a pick suppresses."""

    def size(self, n_agents: int) -> int:
        """Columns of ``summary`` for an N-drone task."""
        return 3 * self.top * n_agents + self.top

    def advance(self, evidence: np.ndarray, levels: np.ndarray, cells: np.ndarray, first: np.ndarray) -> None:
        """The map ``evidence`` (E, n_cells) moved on, in place, by the readings of levels (E, N)
        (``reading_level``) at cells (E, N, 3): rows where ``first`` (E,) is True start afresh,
        and every drone's cell is then masked (a visited cell holds no unfound source)."""
        nx, ny, nz = self.grid_shape
        evidence[first] = 0.0
        for lo in range(0, len(evidence), CHUNK):  # a chunk's blocks stay in the cache
            cube, level, cell = (
                evidence[lo : lo + CHUNK].reshape(-1, nx, ny, nz),
                levels[lo : lo + CHUNK],
                cells[lo : lo + CHUNK],
            )
            for a in range(levels.shape[1]):
                block = self.windows[level[:, a], cell[:, a, 2], nx - 1 - cell[:, a, 0], ny - 1 - cell[:, a, 1]]
                cube += block.transpose(0, 2, 3, 1)  # (E, H, x, y) -> (E, x, y, H)
        evidence[np.arange(len(evidence))[:, None], cells @ self.strides] = NEG

    def summary(self, evidence: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """(E, ``size``) float32 of a masked map (``advance``) and the drones' cells (E, N, 3): per
        drone the offsets (cell - drone) / (cells - 1) to the ``top`` most likely cells, each
        outside the neighbours of the ones before it, most likely first; then for each of those
        after the first its log-likelihood gap to the first / GAP_NATS (capped at 1), and the
        share of cells within PLAUSIBLE_NATS of the first on a log scale (counted on every
        SAMPLE_STRIDE-th cell)."""
        E, k, rows = len(evidence), self.top, np.arange(len(evidence))
        best = np.empty((E, k), dtype=np.int64)
        value = np.empty((E, k), dtype=np.float32)
        saved = []
        for j in range(k):
            best[:, j] = evidence.argmax(axis=1)
            value[:, j] = evidence[rows, best[:, j]]
            if j < k - 1:  # suppress the cell and its neighbours for the next pick
                flat = self.around[best[:, j]]
                saved.append((flat, evidence[rows[:, None], flat]))
                evidence[rows[:, None], flat] = -np.inf
        for flat, old in reversed(saved):
            evidence[rows[:, None], flat] = old
        sample = evidence[:, ::SAMPLE_STRIDE]
        plausible = (sample >= value[:, :1] - PLAUSIBLE_NATS).sum(axis=1) * (self.n_cells / sample.shape[1])
        offsets = (self.coords[best][:, None, :, :] - cells[:, :, None, :]) / self.span  # (E, N, k, 3)
        gaps = np.minimum((value[:, :1] - value[:, 1:]) / GAP_NATS, 1.0)
        share = np.log1p(plausible) / np.log1p(self.n_cells)
        return np.concatenate([offsets.reshape(E, -1), gaps, share[:, None]], axis=1).astype(np.float32)


def _normal_cdf(x: np.ndarray) -> np.ndarray:
    import torch

    return torch.special.ndtr(torch.from_numpy(np.asarray(x, dtype=np.float64))).numpy()
