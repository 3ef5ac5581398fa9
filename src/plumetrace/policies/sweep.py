"""The blind search of a sensor with a detection floor: a sweep planned against maps drawn from
the planner's own prior (``BayesConfig.blind_sweep``).

Before the first positive reading every reading of the realistic sensor is a zero, and the floor
(1e-3 of the map's largest concentration) is unknown, so a zero says little about any one
(class, cell) hypothesis: the per-hypothesis belief has nothing to steer by. What it can steer by
is the prior over whole maps. ``SweepPrior`` draws maps from the planner's prior (each source a
uniform class, a uniform cell of its own and a log-uniform q over ``BeliefConfig.log_q_range``)
and keeps each map's footprint: the cells whose reading would be positive (the map's field at
or above its floor) and its source cells (a drone there finds one). Each episode holds a weight
per drawn map, its posterior given the zeros read so far: a zero inside a footprint multiplies
its map's weight by the miss probability. A drone heads for the unvisited cell with the most
weight per moves ** ``power`` (its goal kept while unvisited unless another is ``commitment``
times better). ``benchmarks/bayes_footprints.py --sweep`` measures the same rule with maps of
the generator instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from plumetrace.policies import belief as B


@dataclass(frozen=True)
class SweepPrior:
    """Footprints of maps drawn from the planner's prior, both ways as CSR index lists."""

    weight0: np.ndarray  # (n_cells,) float64: drawn maps whose footprint holds the cell
    cell_ptr: np.ndarray  # (n_cells + 1,) int64: maps holding cell c are cell_maps[cell_ptr[c]:cell_ptr[c + 1]]
    cell_maps: np.ndarray  # int32
    map_ptr: np.ndarray  # (n_maps + 1,) int64: map p's footprint is map_cells[map_ptr[p]:map_ptr[p + 1]]
    map_cells: np.ndarray  # int32
    miss: float  # P(zero | cell in the footprint): the sensor's miss probability

    @property
    def n_maps(self) -> int:
        return len(self.map_ptr) - 1


def sample_prior(lattice: B.PlumeLattice, detection_floor: float, relative_floor: float,
                 miss_probability: float, log_q_range: tuple[float, float], n_sources: int, n_maps: int,
                 rng: np.random.Generator, per_source: bool = False) -> SweepPrior:
    """``n_maps`` maps of ``n_sources`` sources from the planner's prior, and their footprints
    (see the module docstring; the floor is max(detection_floor, relative_floor x the map's
    largest concentration)). ``per_source``: one footprint per source instead (the cells where
    it makes >= 5 % of the map's field above the floor, and its own cell)."""
    L = lattice
    base = L.base(L.coords)
    footprints = []
    for _ in range(n_maps):
        cells = rng.choice(L.n_cells, size=n_sources, replace=False)
        hyp = rng.integers(0, L.n_classes, size=n_sources) * L.n_cells + cells
        lq = rng.uniform(*log_q_range, size=n_sources)
        fields = np.exp(L.table.take(base[None, :] + L.offsets[hyp][:, None]).astype(np.float64) + lq[:, None])
        field = fields.sum(axis=0)
        top = field.max()
        seen = field >= max(detection_floor, relative_floor * top) if top > 0 else np.zeros(L.n_cells, bool)
        if per_source:
            for j in range(n_sources):
                own = seen & (fields[j] >= 0.05 * field)
                own[cells[j]] = True
                footprints.append(np.flatnonzero(own).astype(np.int32))
            continue
        seen[cells] = True
        footprints.append(np.flatnonzero(seen).astype(np.int32))
    n_maps = len(footprints)
    sizes = np.array([len(f) for f in footprints])
    map_ptr = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    map_cells = np.concatenate(footprints).astype(np.int32)
    owner = np.repeat(np.arange(n_maps, dtype=np.int32), sizes)
    order = np.argsort(map_cells, kind="stable")
    counts = np.bincount(map_cells, minlength=L.n_cells)
    cell_ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return SweepPrior(weight0=counts.astype(np.float64), cell_ptr=cell_ptr, cell_maps=owner[order],
                      map_ptr=map_ptr, map_cells=map_cells, miss=float(miss_probability))


def read_zeros(prior: SweepPrior, map_weight: np.ndarray, cell_weight: np.ndarray, rows: np.ndarray,
               cells: np.ndarray) -> None:
    """A zero read at flat cell cells[i] in episode row rows[i]: every drawn map whose footprint
    holds it keeps ``miss`` of its weight (map_weight (E, n_maps), cell_weight (E, n_cells),
    both float64, updated in place)."""
    _read_zeros(np.asarray(rows, np.int64), np.asarray(cells, np.int64), map_weight, cell_weight,
                prior.cell_ptr, prior.cell_maps, prior.map_ptr, prior.map_cells, 1.0 - prior.miss)


@numba.njit(cache=True, nogil=True)
def _read_zeros(rows, cells, map_weight, cell_weight, cell_ptr, cell_maps, map_ptr, map_cells, cut):
    for i in range(rows.shape[0]):
        r, c = rows[i], cells[i]
        for k in range(cell_ptr[c], cell_ptr[c + 1]):
            p = cell_maps[k]
            drop = map_weight[r, p] * cut
            if drop <= 0.0:
                continue
            map_weight[r, p] -= drop
            for j in range(map_ptr[p], map_ptr[p + 1]):
                cell_weight[r, map_cells[j]] -= drop


def sweep_goal(cell_weight: np.ndarray, visited: np.ndarray, moves: np.ndarray, previous: np.ndarray,
               power: float, commitment: float) -> np.ndarray:
    """Flat goal cell (R,) per row: the unvisited cell with the most weight per moves ** power
    (cell_weight (R, n_cells), visited (R, n_cells) bool, moves (R, n_cells) from the drone),
    the previous goal (R,) (-1: none) counting ``commitment`` times more while unvisited."""
    value = np.where(visited, -1.0, np.maximum(cell_weight, 0.0) / np.maximum(moves, 1) ** power)
    rr = np.arange(len(value))
    keep = (previous >= 0) & ~visited[rr, np.maximum(previous, 0)]
    value[rr[keep], previous[keep]] *= commitment
    return value.argmax(axis=1)
