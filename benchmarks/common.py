"""Helpers shared by the benchmark scripts: timing a step function, the machine's load, and a
trained model's run on an evaluation suite.

The scripts run as ``python benchmarks/<name>.py``, so this folder is on ``sys.path`` and they
import it as ``common``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np


def timed(step, seconds: float, warmup: int = 3, chunk: int = 1) -> tuple[int, float, float]:
    """Call ``step()`` for about ``seconds`` of wall time after ``warmup`` untimed calls, checking
    the clock every ``chunk`` calls: (calls, wall seconds, CPU seconds of this process)."""
    for _ in range(warmup):
        step()
    calls, start, cpu = 0, time.perf_counter(), time.process_time()
    while True:
        for _ in range(chunk):
            step()
        calls += chunk
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return calls, elapsed, max(time.process_time() - cpu, 1e-9)


def rates(step, seconds: float, per_call: int = 1, warmup: int = 3, chunk: int = 1) -> tuple[float, float]:
    """Work per wall second and per CPU second of this process (``per_call`` units a call); the
    second rate is the steadier one on a shared machine, as every script here is single-threaded."""
    calls, wall, cpu = timed(step, seconds, warmup, chunk)
    return calls * per_call / wall, calls * per_call / cpu


def load_average() -> float:
    """The one-minute load average (NaN where the system has none): how busy the machine was."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def run_model(
    model: str | Path,
    suite,
    dataset,
    name: str | None = None,
    progress: bool = False,
    workers: int = 1,
    epsilon: float = 0.0,
    novelty: float = 0.0,
):
    """The episode results of a trained model file on ``suite``; the policy's own random stream
    (used only with ``epsilon`` > 0) is ``default_rng(0)``."""
    from plumetrace.evaluation.runner import run_suite
    from plumetrace.learning.pretrained import load_suite_policy

    policy = load_suite_policy(model, suite, dataset, np.random.default_rng(0), epsilon, novelty)
    return run_suite(policy, suite, dataset, progress=progress, name=name or Path(model).stem, workers=workers)


def bench_core(core, n_envs: int, seconds: float, with_obs: bool = False) -> tuple[float, float]:
    """Env-steps/s of ``core`` (a PlumeCore) at ``n_envs`` rows on random moves, resetting rows that
    end (and building the observation with ``with_obs``): per wall and per CPU second."""
    rng = np.random.default_rng(0)
    state = core.reset(n_envs, rng)
    pool = rng.integers(6, size=(16, n_envs, core.n_agents))
    i = [0]

    def step():
        _, terminated, truncated = core.step(state, pool[i[0] & 15], rng)
        core.reset_where(state, terminated | truncated, rng)
        if with_obs:
            core.observation(state)
        i[0] += 1

    return rates(step, seconds, per_call=n_envs)
