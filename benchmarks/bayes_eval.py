"""Benchmark of the Bayesian planner: success, steps (split by how visible each source's plume
is), time per joint step and suite wall time.

    .venv/bin/python benchmarks/bayes_eval.py --agents 2 --episodes 10000 --workers 2
    .venv/bin/python benchmarks/bayes_eval.py --agents 2 --episodes 500 --finds   # when each source is found
    nice -n 10 .venv/bin/python benchmarks/bayes_eval.py --agents 2 --sensor realistic --episodes 1000

Runs the default test suite (plumetrace.evaluation.suite.make_suite, seed 0, cap 1000) or a
suite file's first episodes through the evaluation runner and prints one Markdown row per run,
plus the split by visibility: a source's plume is "hidden" when it lies in the last downwind
plane (its plume never enters the grid), "faint"/"visible" by how many cells it can be told
apart at (see ``visibility``). An episode is classed by its least visible source.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def visibility(dataset, map_ids: np.ndarray) -> np.ndarray:
    """Class per episode by its least visible source: 0 visible, 1 faint, 2 hidden.

    A source's plume is seen at the cells where it reads (C > 0) and makes up at least a third
    of the total there (the other sources' plume does not drown it in the 10% noise). Hidden:
    no such cell (e.g. a source in the last downwind plane); faint: 1-20 cells; else visible."""
    from plumetrace.physics.plume import single_plume

    grid = dataset.grid
    x, y, z = grid.points()
    classes = {}
    for m in np.unique(map_ids):
        fields = [
            single_plume(s, x, y, z, dataset.config.scheme, dataset.config.wind_direction)
            for s in dataset.sources(int(m))
        ]
        total = np.sum(fields, axis=0)
        worst = 0
        for c in fields:
            seen = int(((c > 0) & (c >= total / 3)).sum())
            worst = max(worst, 2 if seen == 0 else 1 if seen <= 20 else 0)
        classes[int(m)] = worst
    return np.array([classes[int(m)] for m in map_ids])


def cpu_usage() -> dict:
    """User and system CPU seconds and minor page faults of this process and its finished
    workers (``resource.getrusage``; where the time goes besides the planner's own loops)."""
    import resource

    mine, workers = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return {
        "user_s": mine.ru_utime + workers.ru_utime,
        "system_s": mine.ru_stime + workers.ru_stime,
        "minor_faults": mine.ru_minflt + workers.ru_minflt,
    }


def suite_and_dataset(suite_path: str | None, dataset_path: str | None, n_episodes: int, **defaults):
    """(suite, dataset): a suite file's first ``n_episodes`` and its map dataset
    (``dataset_path``, else the one the suite names), or without a file the default suite of
    that many episodes (``make_suite`` on the default dataset with ``defaults``)."""
    from plumetrace.cli.common import dataset_from
    from plumetrace.evaluation.suite import load_suite, make_suite

    if suite_path is None:
        dataset = dataset_from(None)[0]
        return make_suite(dataset, n_episodes=n_episodes, **defaults), dataset
    suite = load_suite(suite_path).select(slice(0, n_episodes))
    label = dataset_path or (None if suite.dataset_label == "default" else suite.dataset_label)
    return suite, dataset_from(label)[0]


def parse_args() -> argparse.Namespace:
    from plumetrace.cli.common import add_set_argument

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--episodes", type=int, default=10000)
    p.add_argument("--sensor", default="paper")
    p.add_argument(
        "--suite",
        help="a suite file (`plumetrace suite make`) instead of the default suite "
        "(--episodes then takes its first episodes; --agents and --sensor come from it)",
    )
    p.add_argument("--dataset", help="the suite's map dataset file (default: the one the suite names)")
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--batch-size", type=int, default=500)
    p.add_argument("--workers", type=int, default=1, help="processes running batches in parallel (default 1)")
    add_set_argument(
        p,
        help="a BayesConfig field (a TOML value), e.g. probe_samples=2048 or "
        "belief.log_q_range=[-6.9,6.9] (repeatable)",
    )
    p.add_argument(
        "--finds",
        action="store_true",
        help="also report the mean step of the first and the last find, per visibility and per map "
        "(records paths: slower)",
    )
    p.add_argument(
        "--told",
        choices=("env_state", "reward"),
        default="env_state",
        help="how the planner learns of finds: the runner's env_state (default), or only the "
        "global reward of each step, as in a plain Gymnasium/PettingZoo loop",
    )
    p.add_argument(
        "--save-every",
        type=int,
        default=0,
        help="run the episodes in slices of this many and write --json / --out after each, with the "
        "episodes so far (a long run stopped early keeps what it ran; default 0: one run)",
    )
    p.add_argument("--json", help="also write the numbers to this file")
    p.add_argument("--out", help="also write a result file (<name>.json) for `plumetrace compare` here")
    p.add_argument("--name", default="bayes", help="policy name in the result file (default: bayes)")
    p.add_argument(
        "--default-memory",
        action="store_true",
        help="keep NumPy's and glibc's memory defaults (plumetrace.memory; for an A/B of its effect)",
    )
    return p.parse_args()


def step_reward(state, env_state):
    """The global reward the env paid for the step into the observation: FIND_REWARD per source
    found in it, else STEP_PENALTY (read off the found count, as the env computes it; the
    planner sees only this number)."""
    from plumetrace.envs.core import FIND_REWARD, STEP_PENALTY

    new = env_state.found.sum(axis=1) - np.maximum(state.history.n_found, 0)
    return np.where(new > 0, FIND_REWARD * new, STEP_PENALTY)


def timed_policy(policy, told: str) -> dict:
    """Wrap ``policy.act`` to time it; returns the counter it fills (per process: exact with one
    worker). ``told="reward"``: the planner gets only the global reward, as in a plain loop."""
    counter = {"steps": 0, "rows": 0, "time": 0.0}
    act = policy.act

    def timed_act(obs, state, start, env_state=None):
        t0 = time.perf_counter()
        if told == "reward":
            out = act(obs, state, start, reward=step_reward(state, env_state))
        else:
            out = act(obs, state, start, env_state)
        counter["time"] += time.perf_counter() - t0
        counter["steps"] += 1
        counter["rows"] += int((~state.ended).sum())
        return out

    policy.act = timed_act
    return counter


def summary(args, res, counter, wall: float, cpu: dict, vis: np.ndarray) -> dict:
    """The run's numbers (``--json``); the success interval is the 95% Wilson interval of
    ``evaluation.metrics.wilson_interval``."""
    from plumetrace.evaluation.metrics import wilson_interval
    from plumetrace.reports.tables import machine

    low, high = wilson_interval(int(res.success.sum()), res.n_episodes)
    one = args.workers == 1
    return {
        "agents": args.agents,
        "sensor": args.sensor,
        "episodes": res.n_episodes,
        "told": args.told,
        "success": float(res.success.mean()),
        "success_ci_low": low,
        "success_ci_high": high,
        "mean_steps": float(res.steps.mean()),
        "oracle_steps": float(res.oracle_steps.mean()),
        "steps_by_visibility": {
            name: (float(res.steps[vis == k].mean()) if (vis == k).any() else None, int((vis == k).sum()))
            for k, name in enumerate(("visible", "faint", "hidden"))
        },
        "ms_per_episode_step": (
            1000 * counter["time"] / max(counter["rows"], 1)
            if one
            else 1000 * wall * args.workers / max(float(res.steps.sum()), 1)
        ),
        "ms_per_joint_step_call": 1000 * counter["time"] / max(counter["steps"], 1) if one else None,
        "workers": args.workers,
        "cpu": cpu,
        "wall_s": wall,
        "per_episode": {
            "map_ids": res.map_ids.tolist(),
            "steps": res.steps.tolist(),
            "success": res.success.tolist(),
            "visibility": vis.tolist(),
        },
        "machine": machine(),
    }


def finds(res, dataset, vis: np.ndarray, max_steps: int) -> dict:
    """The mean step of the first and the last find, overall, per visibility and per map."""
    from plumetrace.evaluation.simulate import found_steps

    at = np.array(
        [
            np.sort(np.where(f < 0, max_steps, f))
            for f in (found_steps(p, dataset.cells[m]) for p, m in zip(res.paths, res.map_ids))
        ]
    )
    return {
        "first": float(at[:, 0].mean()),
        "last": float(at[:, -1].mean()),
        "by_visibility": {
            name: [float(at[vis == k, 0].mean()), float(at[vis == k, -1].mean())]
            for k, name in enumerate(("visible", "faint", "hidden"))
            if (vis == k).any()
        },
        "by_map": {
            int(m): [float(at[res.map_ids == m, 0].mean()), float(at[res.map_ids == m, -1].mean())]
            for m in np.unique(res.map_ids)
        },
    }


def concat_results(parts: list):
    """One EpisodeResults of consecutive slices of a suite (arrays and paths joined, wall times added)."""
    import dataclasses

    if len(parts) == 1:
        return parts[0]
    joined = {}
    for f in dataclasses.fields(parts[0]):
        first = getattr(parts[0], f.name)
        if isinstance(first, np.ndarray):
            joined[f.name] = np.concatenate([getattr(r, f.name) for r in parts])
        elif isinstance(first, list):
            joined[f.name] = [x for r in parts for x in getattr(r, f.name)]
        elif f.name == "wall_s":
            joined[f.name] = sum(r.wall_s for r in parts)
        else:
            joined[f.name] = first
    return dataclasses.replace(parts[0], **joined)


def write_outputs(args, out: dict, res, suite, dataset) -> None:
    """Print the JSON and the Markdown row; write ``--json`` and the ``--out`` result file."""
    print(json.dumps({k: v for k, v in out.items() if k != "per_episode"}, indent=1))
    sv = out["steps_by_visibility"]
    print(
        f"| {args.agents} | {args.sensor} | {res.n_episodes} | {100 * out['success']:.1f} "
        f"[{100 * out['success_ci_low']:.1f}, {100 * out['success_ci_high']:.1f}] | {out['mean_steps']:.1f} | "
        f"{out['oracle_steps']:.1f} | "
        + " | ".join(f"{v[0]:.1f} ({v[1]})" if v[0] is not None else "-" for v in sv.values())
        + f" | {out['ms_per_episode_step']:.2f} | {out['wall_s']:.0f} |"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    if args.out:
        from plumetrace.evaluation.records import evaluation_record
        from plumetrace.reports.tables import write_result

        res.policy = args.name
        source = args.suite or (
            f"make_suite(seed=0, episodes={args.episodes}, agents={args.agents}, sensor={args.sensor})"
        )
        record = evaluation_record(args.name, res, suite, dataset, args.dataset or suite.dataset_label, source)
        print(f"result -> {write_result(args.out, record, episodes=res)['json']}")


def main() -> None:
    args = parse_args()
    if not args.default_memory:
        from plumetrace.memory import tune_for_batches

        tune_for_batches()

    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.policies.bayes import BayesConfig, BayesPolicy
    from plumetrace.policies.bayes.config import with_overrides

    suite, dataset = suite_and_dataset(
        args.suite, args.dataset, args.episodes, n_agents=args.agents, max_steps=args.max_steps, sensor=args.sensor
    )
    if args.suite:
        args.agents, args.sensor, args.max_steps = suite.n_agents, suite.sensor, suite.max_steps
    config = with_overrides(BayesConfig(), args.overrides)
    policy = BayesPolicy(suite_task(suite, dataset), None, config=config, sensor=args.sensor)
    counter = timed_policy(policy, args.told)
    t0, before = time.perf_counter(), cpu_usage()
    n, k = suite.n_episodes, args.save_every if args.save_every > 0 else suite.n_episodes
    parts = []
    for lo in range(0, n, k):
        part = suite.select(slice(lo, min(lo + k, n)))
        parts.append(
            run_suite(
                policy,
                part,
                dataset,
                batch_size=args.batch_size,
                progress=False,
                name="bayes",
                record_paths=args.finds,
                workers=args.workers,
            )
        )
        res = concat_results(parts)
        wall = time.perf_counter() - t0
        cpu = {key: v - before[key] for key, v in cpu_usage().items()}
        vis = visibility(dataset, res.map_ids)
        out = summary(args, res, counter, wall, cpu, vis)
        if args.finds:
            out["finds"] = finds(res, dataset, vis, args.max_steps)
        write_outputs(args, out, res, suite.select(slice(0, res.n_episodes)), dataset)


if __name__ == "__main__":
    main()
