"""Puff model speed: steps/s of puff_step + puff_concentration at the drones, against the steady
core's step, in one run.

    nice -n 10 .venv/bin/python benchmarks/puff_speed.py [--seconds 2] [--cutoff-sigmas 8] [--rounds 1]

Task: the default dataset's 16 x 16 x 16 grid (1 m cells), M = 2 sources per episode (episode i
takes map i mod 40, so all six stability classes and winds of 2-10 m/s occur), N = 2 drones at
cells drawn from a pre-drawn pool (drawing them is not timed). One env-step is one step of one
episode. Puff row: ``puff_step`` (release, advect, meander, grow, cull) + ``puff_concentration``
at the N drones (NumPy path; numba's, the default where it is installed; numba with puffs beyond
k sigmas of a drone skipped); steady row: ``PlumeCore.step`` + ``reset_where`` (as benchmarks/env_throughput.py).
The puff model is not in the core yet, so the puff row has no sensor, reward or
autoreset: it times the physics alone. Rates per wall second and per CPU second of this process;
with ``--rounds R`` every row runs R times in turn and reports its best.
"""

from __future__ import annotations

import argparse

import numpy as np

from common import bench_core, load_average, rates


def bench_steady(dataset, n_envs: int, seconds: float) -> tuple[float, float]:
    from plumetrace.envs.core import EnvConfig, PlumeCore

    return bench_core(PlumeCore(dataset, EnvConfig(n_agents=2)), n_envs, seconds)


def bench_puffs(
    dataset, config, n_envs: int, seconds: float, backend: str = "auto", cutoff=None
) -> tuple[float, float]:
    from plumetrace.physics.puffs import puff_concentration, puff_init, puff_step

    sources = [dataset.sources(e % len(dataset.wind_speeds)) for e in range(n_envs)]
    state = puff_init(config, sources, 0.0, n_envs, np.random.default_rng(0))
    for _ in range(config.age_slots):  # a developed plume: every slot in use
        puff_step(state, config, backend)
    puff_concentration(state, np.zeros((n_envs, 2, 3)), backend=backend)  # compile (or load) numba first
    grid = dataset.grid
    cells = np.random.default_rng(1).integers(0, (grid.nx, grid.ny, grid.nz), size=(16, n_envs, 2, 3))
    pool = cells * grid.cell_size
    i = [0]

    def step():
        puff_step(state, config, backend)
        puff_concentration(state, pool[i[0] & 15], config.threshold, backend, cutoff)
        i[0] += 1

    return rates(step, seconds, per_call=n_envs)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="wall time per configuration")
    parser.add_argument("--episodes", type=int, default=1024, help="episodes per batch (E)")
    parser.add_argument("--time-step", type=float, default=0.25, help="puff time step, s")
    parser.add_argument("--puffs-per-step", type=int, default=2, help="puffs per source and step")
    parser.add_argument("--lifetime", type=float, default=12.0, help="puff lifetime, s")
    parser.add_argument("--meander", type=float, default=10.0, help="heading meander, degrees")
    parser.add_argument(
        "--cutoff-sigmas", type=float, nargs="*", default=[8.0], help="puff_concentration cutoffs to time (numba)"
    )
    parser.add_argument("--rounds", type=int, default=1, help="passes over all rows; each row reports its best")
    args = parser.parse_args(argv)

    from plumetrace.physics.puffs import PuffConfig
    from plumetrace.reports import tables
    from plumetrace.scenarios import default_dataset

    dataset = default_dataset()
    config = PuffConfig(
        time_step=args.time_step,
        puffs_per_step=args.puffs_per_step,
        lifetime=args.lifetime,
        meander=args.meander,
        meander_time=5.0,
        cull_distance=23.0,  # the grid's horizontal diagonal
    )
    from plumetrace.physics.puff_kernels import point_puff_sum

    E = args.episodes
    runs = [(f"steady core n_envs={E}", lambda: bench_steady(dataset, E, args.seconds))]
    runs.append((f"puffs n_envs={E} numpy", lambda: bench_puffs(dataset, config, E, args.seconds, "numpy")))
    if point_puff_sum() is not None:  # numba installed: the default path, and with a cutoff
        runs.append((f"puffs n_envs={E} numba", lambda: bench_puffs(dataset, config, E, args.seconds, "numba")))
        for k in args.cutoff_sigmas:
            runs.append(
                (
                    f"puffs n_envs={E} numba k={k:g}",
                    lambda k=k: bench_puffs(dataset, config, E, args.seconds, "numba", k),
                )
            )
    # rounds over all rows in turn, best of each: a shared machine's drift hits every row alike
    best = {}
    for _ in range(args.rounds):
        for name, run in runs:
            rate, cpu_rate = run()
            old_rate, old_cpu = best.get(name, (0.0, 0.0))
            best[name] = (max(rate, old_rate), max(cpu_rate, old_cpu))
    rows = [(name, best[name]) for name, _ in runs]
    machine = f"{tables.machine()}, NumPy {np.__version__}"
    print(f"# puff speed ({machine}; 16^3 grid, N=2 drones, M=2 sources)")
    print(
        f"# puffs: time_step {config.time_step} s, {config.puffs_per_step} puffs/step, lifetime {config.lifetime} s, "
        f"{config.slots} slots per source, meander {config.meander} deg"
    )
    print(f"# load average at the end: {load_average():.2f}")
    print(f"{'configuration':<32} {'env-steps/s':>14} {'per CPU-second':>15}")
    for name, (rate, cpu_rate) in rows:
        print(f"{name:<32} {rate:>14,.0f} {cpu_rate:>15,.0f}")


if __name__ == "__main__":
    main()
