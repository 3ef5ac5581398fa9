"""One env at speed: steps/s of a single episode through ``gymnasium.make``.

    nice -n 10 .venv/bin/python benchmarks/single_env_speed.py [--seconds 3] [--json out.json]

Default dataset, 2 drones, 2 sources, paper sensor, cap 5000; random actions from a pre-drawn
pool (drawing them is not timed); reset on episode end. Rows:
- ``gym.make`` (the OrderEnforcing and PassiveEnvChecker wrappers), MultiDiscrete actions;
- the same with ``action_mode="joint"`` and ``FeatureObservation`` (what an SB3 MlpPolicy gets);
- ``PlumeTraceEnv`` in a plain loop (no wrappers);
- ``PlumeCore.step`` with n_envs = 1 (the batched NumPy path, for comparison);
- one ``rgb_array`` frame after 1,000 steps (seconds per frame).
Rates per wall second and per CPU second of this process (the second is steadier on a shared
machine; the run is single-threaded).
"""

from __future__ import annotations

import argparse
import json
import time
from functools import partial

import numpy as np

from common import load_average, rates


def env_stepper(env, pool):
    env.reset(seed=0)
    i = [0]

    def step():
        _, _, terminated, truncated, _ = env.step(pool[i[0] & 1023])
        i[0] += 1
        if terminated or truncated:
            env.reset()

    return step


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--json", help="also write the numbers to this file")
    args = parser.parse_args(argv)

    import gymnasium as gym

    import plumetrace  # noqa: F401
    from plumetrace.envs.gym_env import PlumeTraceEnv
    from plumetrace.reports import tables
    from plumetrace.wrappers import FeatureObservation

    timed = partial(rates, seconds=args.seconds, warmup=100, chunk=1000)  # short steps: read the clock rarely
    rng = np.random.default_rng(0)
    multi = rng.integers(6, size=(1024, 2))
    joint = rng.integers(36, size=1024)
    rows = {}
    rows["gym.make, MultiDiscrete"] = timed(env_stepper(gym.make("plumetrace/PlumeTrace-v0"), multi))
    wrapped = FeatureObservation(gym.make("plumetrace/PlumeTrace-v0", action_mode="joint"))
    rows["gym.make, joint + FeatureObservation"] = timed(env_stepper(wrapped, joint))
    rows["PlumeTraceEnv, plain loop"] = timed(env_stepper(PlumeTraceEnv(), multi))

    core = PlumeTraceEnv().core
    core_rng = np.random.default_rng(0)
    state = core.reset(1, core_rng)
    pool = multi[:, None, :]
    i = [0]

    def core_step():
        _, terminated, truncated = core.step(state, pool[i[0] & 1023], core_rng)
        core.observation(state)
        core.reset_where(state, terminated | truncated, core_rng)
        i[0] += 1

    rows["PlumeCore.step, n_envs = 1 (+obs)"] = timed(core_step)

    env = gym.make("plumetrace/PlumeTrace-v0", render_mode="rgb_array", max_steps=100000)
    env.reset(seed=0)
    for a in multi[np.arange(1000) & 1023]:
        env.step(a)
    start = time.perf_counter()
    for _ in range(10):
        frame = env.render()
    frame_s = (time.perf_counter() - start) / 10

    load = load_average()
    print(f"machine: {tables.machine()}, NumPy {np.__version__}, load {load:.2f}")
    print(f"{'configuration':40s} {'steps/s (wall)':>15s} {'steps/s (CPU)':>15s}")
    for name, (wall, cpu) in rows.items():
        print(f"{name:40s} {wall:15,.0f} {cpu:15,.0f}")
    print(f"rgb_array frame after 1,000 steps: {frame_s * 1000:.1f} ms ({frame.shape[1]}x{frame.shape[0]} px)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "frame_s": frame_s, "load": load}, f, indent=1)


if __name__ == "__main__":
    main()
