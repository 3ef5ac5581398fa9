"""Moving-plume speed: env-steps/s of the batched core and of one Gymnasium env with puffs,
against the same with the steady plume, in one run.

    nice -n 10 .venv/bin/python benchmarks/puff_speed.py [--seconds 2] [--rounds 3] [--meander 10]

Task: the default dataset's 16 x 16 x 16 grid (1 m cells), M = 2 sources, N = 2 drones on random
moves, the env's moving plume (``plumetrace.envs.moving.moving_plume``: quarter-second steps, two
puffs per source and step, puffs living 14 s, culled 28 m from their source). One env-step is one
step of one episode. Rows:

- core: ``PlumeCore.step`` + ``reset_where`` of the ended rows (as benchmarks/env_throughput.py),
  at ``--episodes`` rows; with puffs a reset includes the new episode's spin-up to a developed plume;
- physics: ``puff_step`` + ``puff_concentration`` at the drones alone (no sensor, reward or
  reset), on the NumPy path and on numba's where it is installed;
- single env: ``PlumeTraceEnv.step`` (and ``reset`` when an episode ends) with random actions.

Rates per wall second and per CPU second of this process; with ``--rounds R`` every row runs R
times in turn and reports its best.
"""

from __future__ import annotations

import argparse

import numpy as np

from common import bench_core, load_average, rates


def bench_physics(dataset, config, n_envs: int, seconds: float, backend: str) -> tuple[float, float]:
    from plumetrace.envs.moving import CUTOFF_SIGMAS, start_puffs
    from plumetrace.physics.puff_field import puff_concentration
    from plumetrace.physics.puffs import puff_step

    sources = [dataset.sources(e % dataset.n_maps) for e in range(n_envs)]
    rngs = [np.random.SeedSequence(e) for e in range(n_envs)]
    state = start_puffs(config, sources, dataset.config.wind_direction, rngs)
    grid = dataset.grid
    cells = np.random.default_rng(1).integers(0, (grid.nx, grid.ny, grid.nz), size=(16, n_envs, 2, 3))
    pool = cells * grid.cell_size
    i = [0]

    def step():
        puff_step(state, config, backend)
        puff_concentration(state, pool[i[0] & 15], config.threshold, backend, CUTOFF_SIGMAS)
        i[0] += 1

    return rates(step, seconds, per_call=n_envs)


def bench_single(plume, seconds: float) -> tuple[float, float]:
    from plumetrace.envs.gym_env import PlumeTraceEnv

    env = PlumeTraceEnv(plume=plume)
    env.reset(seed=0)
    pool = np.random.default_rng(0).integers(6, size=(4096, 2))
    i = [0]

    def step():
        _, _, terminated, truncated, _ = env.step(pool[i[0] & 4095])
        if terminated or truncated:
            env.reset()
        i[0] += 1

    return rates(step, seconds, chunk=64)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="wall time per row")
    parser.add_argument("--episodes", type=int, default=1024, help="episodes per batch (E) of the core rows")
    parser.add_argument("--meander", type=float, default=10.0, help="std of the wind heading's wander, degrees")
    parser.add_argument("--rounds", type=int, default=1, help="passes over all rows; each row reports its best")
    args = parser.parse_args(argv)

    from plumetrace.envs.core import EnvConfig, PlumeCore
    from plumetrace.envs.moving import moving_plume
    from plumetrace.physics.puff_kernels import point_puff_sum
    from plumetrace.reports import tables
    from plumetrace.scenarios import default_dataset

    dataset = default_dataset()
    config = moving_plume(dataset, meander=args.meander)
    E = args.episodes
    # build both cores (and compile or load numba) before any row is timed
    steady = PlumeCore(dataset, EnvConfig(n_agents=2))
    moving = PlumeCore(dataset, EnvConfig(n_agents=2, puffs=config))
    bench_core(moving, 2, 0.0)
    runs = [
        (f"core steady E={E}", lambda: bench_core(steady, E, args.seconds)),
        (f"core puffs E={E}", lambda: bench_core(moving, E, args.seconds)),
        (f"physics puffs E={E} numpy", lambda: bench_physics(dataset, config, E, args.seconds, "numpy")),
    ]
    if point_puff_sum() is not None:
        runs.append((f"physics puffs E={E} numba", lambda: bench_physics(dataset, config, E, args.seconds, "numba")))
    runs += [
        ("single env steady", lambda: bench_single("steady", args.seconds)),
        ("single env puffs", lambda: bench_single(config, args.seconds)),
    ]
    # rounds over all rows in turn, best of each: a shared machine's drift hits every row alike
    best = {}
    for _ in range(args.rounds):
        for name, run in runs:
            rate, cpu_rate = run()
            old_rate, old_cpu = best.get(name, (0.0, 0.0))
            best[name] = (max(rate, old_rate), max(cpu_rate, old_cpu))
    machine = f"{tables.machine()}, NumPy {np.__version__}"
    print(f"# moving-plume speed ({machine}; 16^3 grid, N=2 drones, M=2 sources)")
    print(
        f"# puffs: time_step {config.time_step} s, {config.puffs_per_step} puffs/step, lifetime {config.lifetime} s, "
        f"{config.slots} slots per source, meander {config.meander:g} deg"
    )
    print(f"# load average at the end: {load_average():.2f}")
    print(f"{'row':<30} {'env-steps/s':>14} {'per CPU-second':>15}")
    for name, _ in runs:
        rate, cpu_rate = best[name]
        print(f"{name:<30} {rate:>14,.0f} {cpu_rate:>15,.0f}")


if __name__ == "__main__":
    main()
