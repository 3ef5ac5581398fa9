"""What the learner's evidence features cost per env-step (learner.evidence_top; learning/evidence.py).

    nice -n 10 .venv/bin/python benchmarks/evidence_speed.py [--seconds 3] [--envs 1024] [--top 4]

At E parallel episodes (default dataset, N = 2 drones, paper sensor, random moves, autoreset),
per CPU-second of this single-threaded process:
- ``core``: ``PlumeCore.step`` + ``reset_where`` + the observation (what every learner pays);
- ``evidence``: ``EvidenceModel.advance`` (the map moved on by the step's readings) + ``summary``
  (the top cells and spread each drone reads), on the core's readings and cells;
- ``core + evidence``: both, the intake ceiling of a learner with evidence features before its
  network runs.
A benchmark, not a test: it prints a table.
"""

from __future__ import annotations

import argparse

import numpy as np

from plumetrace.envs import EnvConfig, PlumeCore
from plumetrace.learning.evidence import EvidenceModel, reading_level
from plumetrace.scenarios import default_dataset

from common import load_average, rates


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="timed seconds per row")
    ap.add_argument("--envs", type=int, default=1024, help="parallel episodes E")
    ap.add_argument("--top", type=int, default=4, help="evidence_top k")
    args = ap.parse_args(argv)
    dataset = default_dataset()
    core = PlumeCore(dataset, EnvConfig(n_agents=2, max_steps=200))
    rng = np.random.default_rng(0)
    state = core.reset(args.envs, rng)
    pool = rng.integers(6, size=(16, args.envs, 2))
    cfg = dataset.config
    model = EvidenceModel(core.grid_shape, cfg.grid.cell_size, cfg.scheme, cfg.wind_direction, args.top)
    evidence = np.zeros((args.envs, model.n_cells), np.float32)
    first = np.ones(args.envs, bool)
    i = [0]

    def core_step():
        _, terminated, truncated = core.step(state, pool[i[0] & 15], rng)
        done = terminated | truncated
        core.reset_where(state, done, rng)
        core.observation(state)
        i[0] += 1
        return done

    def evidence_step(done):
        model.advance(evidence, reading_level(state.readings), state.positions, done | first)
        first[:] = False
        model.summary(evidence, state.positions)

    rows = [
        ("core", core_step),
        ("evidence", lambda: evidence_step(np.zeros(args.envs, bool))),
        ("core + evidence", lambda: evidence_step(core_step())),
    ]
    print(f"E = {args.envs}, N = 2, top {args.top}, load average {load_average():.2f}")
    print(f"{'configuration':18s} {'env-steps/s wall':>18s} {'per CPU-second':>16s}")
    for name, step in rows:
        wall, cpu = rates(step, args.seconds, per_call=args.envs)
        print(f"{name:18s} {wall:18,.0f} {cpu:16,.0f}", flush=True)
    print(f"load average {load_average():.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
