"""Environment throughput: env-steps/s of the batched core and of the shells, in one run.

    nice -n 10 .venv/bin/python benchmarks/env_throughput.py [--seconds 2] [--json out.json] [--faults harsh]

Task: the paper's default dataset, 2 agents, 2 sources, paper sensor, step cap 5000. Each
configuration is timed for about --seconds of wall time after a short warm-up; random joint
actions come from a pre-drawn pool, so drawing them is not timed. One env-step is one joint step
of one episode; the core rows include the autoreset of finished rows (``reset_where``). Rates are
given per wall second and per CPU second of this process (the second is steadier on a shared
machine; the run is single-threaded).

Rows:
- core n_envs=E: ``PlumeCore.step`` + ``reset_where`` over E parallel episodes;
- core+obs n_envs=E: the same plus building the joint observation (what a learner consumes);
- vector n_envs=E: ``PlumeTraceVectorEnv.step`` (observation, infos, next-step autoreset);
- gymnasium loop: ``PlumeTraceEnv`` stepped in a Python loop (reset on episode end), raw and
  through ``gymnasium.make`` (with its checker/order wrappers).

``--faults PROFILE`` times the fault path (docs/faults.md) instead of the paper's task.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from common import bench_core, load_average, rates


def bench_vector(dataset, n_envs: int, seconds: float, **faults) -> tuple[float, float]:
    from plumetrace.envs.vector_env import PlumeTraceVectorEnv

    envs = PlumeTraceVectorEnv(num_envs=n_envs, dataset=dataset, split="all", **faults)
    envs.reset(seed=0)
    pool = np.random.default_rng(0).integers(6, size=(16, n_envs, 2))
    i = [0]

    def step():
        envs.step(pool[i[0] & 15])
        i[0] += 1

    return rates(step, seconds, per_call=n_envs)


def bench_gym(env, seconds: float) -> tuple[float, float]:
    env.reset(seed=0)
    pool = np.random.default_rng(0).integers(6, size=(1024, 2))
    i = [0]

    def step():
        _, _, terminated, truncated, _ = env.step(pool[i[0] & 1023])
        if terminated or truncated:
            env.reset()
        i[0] += 1

    return rates(step, seconds)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="wall time per configuration")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 1024, 16384])
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument("--faults", default="none", help="fault profile to time (default: none, the paper's task)")
    args = parser.parse_args(argv)

    import gymnasium as gym

    import plumetrace  # noqa: F401  registers the env id
    from plumetrace.envs.core import EnvConfig, PlumeCore
    from plumetrace.envs.gym_env import PlumeTraceEnv
    from plumetrace.reports import tables
    from plumetrace.scenarios import default_dataset

    dataset = default_dataset()
    faults = {} if args.faults == "none" else {"faults": args.faults}
    if faults:
        from plumetrace.envs.faults import resolve_profile

        core = PlumeCore(dataset, EnvConfig(n_agents=2, faults=resolve_profile(args.faults)[1]))
    else:
        core = PlumeCore(dataset, EnvConfig(n_agents=2))
    rows = []
    for n_envs in args.sizes:
        rows.append((f"core n_envs={n_envs}", bench_core(core, n_envs, args.seconds, with_obs=False)))
    for n_envs in args.sizes:
        rows.append((f"core+obs n_envs={n_envs}", bench_core(core, n_envs, args.seconds, with_obs=True)))
    rows.append((f"vector n_envs={max(args.sizes)}", bench_vector(dataset, max(args.sizes), args.seconds, **faults)))
    plain = PlumeTraceEnv(dataset=dataset, split="all", **faults)
    rows.append(("gymnasium loop (PlumeTraceEnv)", bench_gym(plain, args.seconds)))
    made = gym.make("plumetrace/PlumeTrace-v0", dataset=dataset, split="all", **faults)
    rows.append(("gymnasium loop (gym.make)", bench_gym(made, args.seconds)))
    machine = f"{tables.machine()}, NumPy {np.__version__}"
    load = load_average()
    print(f"# env throughput ({machine}; 2 agents, 2 sources, paper sensor, faults {args.faults})")
    print(f"# load average at the end: {load:.2f}")
    print(f"{'configuration':<34} {'env-steps/s':>14} {'per CPU-second':>15}")
    for name, (rate, cpu_rate) in rows:
        print(f"{name:<34} {rate:>14,.0f} {cpu_rate:>15,.0f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {"machine": machine, "load": load, "results": {name: {"wall": r, "cpu": c} for name, (r, c) in rows}},
                f,
                indent=2,
            )


if __name__ == "__main__":
    main()
