"""Where a source can show at all: per map, the cells at which a reading could reveal each
source (issue 11: why the realistic sensor's search is a blind one).

    .venv/bin/python benchmarks/bayes_footprints.py                      # the test maps
    .venv/bin/python benchmarks/bayes_footprints.py --dataset wind90.npz --split test

A cell can reveal source s when a reading there can be positive (paper sensor: its true
concentration C > 0; realistic sensor: C >= floor / (1 + 0.10 x 6), the floor being 1e-3 of the
map's largest C and the noise at most k = 0.10 times a draw capped at 6, from the sensor model
``SensorConfig.named``) and s makes at least ``--share`` of C there (5 %: the paper noise's
lower level; a smaller share hides in the noise of the other source's plume); the source's own
cell always counts (a drone on it finds it). Prints per map the two counts, and the mean of the
smaller one: the cells a searcher must hit, out of the grid's, before it learns anything of the
harder source.

``--floor``: a lower bound on the mean steps of any searcher that learns of the harder source
only by hitting one of those cells (the realistic sensor: a zero rules out only the hypotheses
whose cells it hits; not the paper sensor, whose exact zeros rule out whole upwind cones). Over
the dataset's maps, p_c = P(cell c can reveal the harder source). N drones have stood on at most
N (t + 1) cells after t steps, so P(T > t) >= 1 - (the sum of the N (t + 1) largest p_c), and
E[T] >= the sum over t of that. Use many maps (``plumetrace maps generate --n-maps 2000``): with
few, a handful of cells covers them all and the bound says little. The bound double-counts maps
whose cells overlap, so it is loose; ``--floor`` also prints the same sum for a greedy cover (each
next cell the one that reveals the most maps not yet revealed): what a searcher that could jump
to any cell would need, an estimate (greedy is within 1 - 1/e of the best cover), and the first
cells that cover picks.
"""

from __future__ import annotations

import argparse

import numpy as np


def footprints(dataset, map_id: int, sensor: str, share: float) -> list[np.ndarray]:
    """Flat indices of the cells that can reveal each source of the map (see the module docstring)."""
    from plumetrace.envs.sensors import Z_BOUND, SensorConfig
    from plumetrace.physics.plume import single_plume

    model = SensorConfig.named(sensor)
    x, y, z = dataset.grid.points()
    fields = [single_plume(s, x, y, z, dataset.config.scheme, dataset.config.wind_direction).ravel()
              for s in dataset.sources(map_id)]
    total = np.sum(fields, axis=0)
    floor = max(model.detection_floor, model.relative_floor * total.max()) / (1 + model.noise_high * float(Z_BOUND))
    readable = (total > 0) & (total >= floor)
    own_cells = np.ravel_multi_index(tuple(dataset.cells[map_id].T), dataset.grid.shape)
    out = []
    for c, cell in zip(fields, own_cells):
        seen = readable & (c > 0) & (c >= share * total)
        seen[cell] = True  # a drone on it finds it
        out.append(np.flatnonzero(seen))
    return out


def hitting_floor(cells: list[np.ndarray], n_cells: int, n_agents: int) -> float:
    """Lower bound on E[T] (see the module docstring) from per-map sets of revealing cells
    (a list of flat index arrays)."""
    p = np.zeros(n_cells)
    for c in cells:
        p[c] += 1.0 / len(cells)
    return expected_steps(np.minimum(np.cumsum(np.sort(p)[::-1]), 1.0), n_agents)


def greedy_cover(cells: list[np.ndarray], n_cells: int) -> tuple[np.ndarray, list[int]]:
    """Share of maps revealed after k greedily chosen cells (k = 1, 2, ...) and the cells."""
    hits = [[] for _ in range(n_cells)]
    for i, c in enumerate(cells):
        for x in c:
            hits[x].append(i)
    hits = [np.array(h, np.int64) for h in hits]
    revealed = np.zeros(len(cells), bool)
    share, chosen = [], []
    while not revealed.all():
        gain = np.array([(~revealed[h]).sum() for h in hits])
        c = int(gain.argmax())
        revealed[hits[c]] = True
        share.append(revealed.mean())
        chosen.append(c)
    return np.array(share), chosen


def expected_steps(covered: np.ndarray, n_agents: int) -> float:
    """Sum over t of P(T > t) >= 1 - covered[N (t + 1) - 1] (covered: share after k cells)."""
    steps = np.arange(len(covered) // n_agents + 1)
    k = np.minimum(n_agents * (steps + 1), len(covered)) - 1
    return float(np.clip(1.0 - covered[k], 0.0, None).sum())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dataset", help="a map dataset file (default: the paper dataset)")
    p.add_argument("--split", default="test", choices=("train", "test", "all"))
    p.add_argument("--share", type=float, default=0.05, help="share of the concentration a source must make (0.05)")
    p.add_argument("--floor", action="store_true", help="also print the hitting bound (see above) for --agents drones")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--quiet", action="store_true", help="no per-map table")
    args = p.parse_args()

    from plumetrace.scenarios import default_dataset, load

    dataset = load(args.dataset) if args.dataset else default_dataset()
    maps = dataset.split_ids(args.split)
    if not args.quiet:
        print("| map | paper: cells per source | realistic: cells per source |\n|---:|---|---|")
    harder = {"paper": [], "realistic": []}
    for m in maps:
        row = {}
        for sensor in harder:
            row[sensor] = footprints(dataset, int(m), sensor, args.share)
            harder[sensor].append(min(row[sensor], key=len))
        if not args.quiet:
            print(f"| {int(m)} | {[len(c) for c in row['paper']]} | {[len(c) for c in row['realistic']]} |")
    cells = dataset.grid.n_cells
    for sensor, sets in harder.items():
        sizes = [len(c) for c in sets]
        line = (f"{sensor}: the harder source shows at {np.mean(sizes):.1f} of {cells} cells on average "
                f"(median {np.median(sizes):.0f}, {len(sizes)} maps)")
        if args.floor:
            share, chosen = greedy_cover(sets, cells)
            first = [tuple(int(v) for v in np.unravel_index(c, dataset.grid.shape)) for c in chosen[:8]]
            line += (f"; N = {args.agents}: hitting bound {hitting_floor(sets, cells, args.agents):.1f} steps, "
                     f"greedy cover {expected_steps(share, args.agents):.1f} steps ({len(chosen)} cells reveal "
                     f"every map; the first: {first})")
        print(line)


if __name__ == "__main__":
    main()
