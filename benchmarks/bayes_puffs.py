"""How well the Bayesian planner's intermittent likelihood fits the moving plume's readings.

    nice -n 10 .venv/bin/python benchmarks/bayes_puffs.py --steps 300

For every source of the default dataset's test maps alone on its map, a puff plume
(``envs.moving.moving_plume``, the suites' settings) is run for ``--steps`` steps and read at every
cell, a reading positive above the threshold share of the map's steady peak (as the env
thresholds it). Per cell the observed hit rate is set against the hit probability the planner's
tables (``policies.bayes.intermittent.hit_tables``) give the true hypothesis (its class and cell):
with the threshold at the share of the source's own peak (what one level assumes), and at the
share of the map's peak (the truth, which the planner is not told). Printed per bin of the own-
level probability: cells, mean model probability at both thresholds, observed rate; then the
sources' footprints (cells where the true-threshold probability is at least 0.2).
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=300, help="puff steps read per source (default 300)")
    p.add_argument("--wind-speed", type=float, default=5.0, help="wind speed the tables assume, m/s (default 5)")
    args = p.parse_args()

    from plumetrace.cli.common import dataset_from
    from plumetrace.envs.moving import moving_plume, start_puffs
    from plumetrace.physics import STABILITY_CLASSES
    from plumetrace.physics.plume import single_plume
    from plumetrace.physics.puff_field import puff_concentration
    from plumetrace.physics.puffs import puff_step
    from plumetrace.policies.bayes.intermittent import hit_tables

    dataset = dataset_from(None)[0]
    cfg, grid = moving_plume(dataset), dataset.grid
    nx, ny, nz = grid.shape
    x, y, z = grid.points()
    points = np.stack([x.ravel(), y.ravel(), z.ravel()], -1)
    cells = np.rint(points / grid.cell_size).astype(int)

    def tables(share):
        return np.exp(hit_tables(grid.shape, grid.cell_size, dataset.config.scheme, dataset.config.wind_direction,
                                 meander=cfg.meander, meander_time=cfg.meander_time, wind_speed=args.wind_speed,
                                 relative_threshold=share, hit_max=0.95)[1])  # fmt: skip

    own_level = tables(cfg.relative_threshold)
    bins = np.array([0, 1e-3, 0.05, 0.2, 0.4, 0.6, 0.8, 1.01])
    acc = np.zeros((4, len(bins) - 1))  # cells, own-level p, true-threshold p, observed
    sizes = []
    for m in dataset.split_ids("test"):
        m = int(m)
        wind = dataset.config.wind_direction
        fields = [single_plume(s, x, y, z, dataset.config.scheme, wind) for s in dataset.sources(m)]
        peak = np.sum(fields, axis=0).max()
        for k, (src, field) in enumerate(zip(dataset.sources(m), fields)):
            own = field.max()
            if own <= 0:  # its plume never enters the grid
                sizes.append(0)
                continue
            share = min(cfg.relative_threshold * peak / own, 0.99)
            c = STABILITY_CLASSES.index(src.stability)
            at = np.rint(np.array([src.x, src.y, src.height]) / grid.cell_size).astype(int)
            index = (c, cells[:, 0] - at[0] + nx - 1, cells[:, 1] - at[1] + ny - 1, cells[:, 2], at[2])
            p_own, p_true = own_level[index], tables(share)[index]
            state = start_puffs(cfg, [[src]], dataset.config.wind_direction, [np.random.SeedSequence([m, k])])
            hits = np.zeros(len(points))
            for _ in range(args.steps):
                puff_step(state, cfg)
                hits += puff_concentration(state, points[None], cfg.threshold)[0] > cfg.relative_threshold * peak
            rate = hits / args.steps
            b = np.digitize(p_own, bins) - 1
            for i in range(len(bins) - 1):
                sel = b == i
                acc[:, i] += sel.sum(), p_own[sel].sum(), p_true[sel].sum(), rate[sel].sum()
            sizes.append(int((p_true >= 0.2).sum()))
    print("| own-level p_hit | cells | model, own threshold | model, true threshold | observed |")
    print("|---|---:|---:|---:|---:|")
    for i in range(len(bins) - 1):
        n = acc[0, i]
        if n:
            means = " | ".join(f"{v / n:.3f}" for v in acc[1:, i])
            print(f"| [{bins[i]:.3g}, {min(bins[i + 1], 1):.3g}) | {int(n)} | {means} |")
    sizes = np.array(sizes)
    print(f"footprints (cells with true-threshold p_hit >= 0.2) of {len(sizes)} sources: mean {sizes.mean():.1f}, "
          f"median {np.median(sizes):.0f}, <= 5 cells: {(sizes <= 5).sum()}")  # fmt: skip


if __name__ == "__main__":
    main()
