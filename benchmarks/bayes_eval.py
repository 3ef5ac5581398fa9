"""Benchmark of the Bayesian planner (issue 6): success, steps (split by how visible each
source's plume is), time per joint step and suite wall time.

    .venv/bin/python benchmarks/bayes_eval.py --agents 2 --episodes 10000 --workers 2
    .venv/bin/python benchmarks/bayes_eval.py --agents 2 --episodes 500 --finds   # when each source is found,
                                                                                 # and with localization free
    nice -n 10 .venv/bin/python benchmarks/bayes_eval.py --agents 2 --sensor realistic --episodes 1000

Runs the default test suite (plumetrace.evaluation.suite.make_suite, seed 0, cap 1000) through
the evaluation runner and prints one Markdown row per run, plus the split by visibility:
a source's plume is "hidden" when it lies in the last downwind plane (its plume never enters
the grid), "faint"/"visible" by how many cells it can be told apart at (see ``visibility``).
An episode is classed by its least visible source.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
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
        fields = [single_plume(s, x, y, z, dataset.config.scheme, dataset.config.wind_direction)
                  for s in dataset.sources(int(m))]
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
    return {"user_s": mine.ru_utime + workers.ru_utime, "system_s": mine.ru_stime + workers.ru_stime,
            "minor_faults": mine.ru_minflt + workers.ru_minflt}


def suite_head(suite_path: str | None, dataset_path: str | None, n_episodes: int, **defaults):
    """(suite, dataset): a suite file's first ``n_episodes`` and its map dataset
    (``dataset_path``, else the one the suite names), or without a file the default suite of
    that many episodes (``make_suite`` on the default dataset with ``defaults``)."""
    import dataclasses

    from plumetrace.evaluation.suite import load_suite, make_suite
    from plumetrace.scenarios import default_dataset, load

    if suite_path is None:
        dataset = default_dataset()
        return make_suite(dataset, n_episodes=n_episodes, **defaults), dataset
    suite = load_suite(suite_path)
    label = dataset_path or (None if suite.dataset_label == "default" else suite.dataset_label)
    dataset = load(label) if label else default_dataset()
    head = slice(0, min(n_episodes, suite.n_episodes))
    suite = dataclasses.replace(suite, map_ids=suite.map_ids[head], starts=suite.starts[head],
                                noise_seeds=suite.noise_seeds[head])
    return suite, dataset


def free_localization(dataset, res, sensor: str) -> dict:
    """The planner's own paths scored as ``bayes_footprints.py --sweep`` scores a sweep: each
    source found when its footprint is first read plus the moves from there to it (localization
    at no cost), an episode done at the later of its sources; ``read``: wherever a reading could
    be positive, ``positive``: where the sensor model reads positive (simulated along the path, seed 0).
    Mean over the successful episodes; what the planner pays to locate, the rest of its steps."""
    from bayes_footprints import footprints, positive_readings, sweep_find_step

    shape, rng, cache = dataset.grid.shape, np.random.default_rng(0), {}
    read, positive = [], []
    for path, m, ok in zip(res.paths, res.map_ids, res.success):
        if not ok:
            continue
        m = int(m)
        if m not in cache:
            cache[m] = footprints(dataset, m, sensor, 0.05)
        flat = np.ravel_multi_index(tuple(np.moveaxis(path, -1, 0)), shape)  # (T + 1, N)
        pos = positive_readings(dataset, m, sensor, flat, rng)
        read.append(max(sweep_find_step(flat, c, s, shape) for c, s in zip(cache[m], dataset.cells[m])))
        positive.append(max(sweep_find_step(flat, c, s, shape, pos) for c, s in zip(cache[m], dataset.cells[m])))
    return {"read": float(np.mean(read)), "positive": float(np.mean(positive)),
            "found": float(np.mean(res.steps[res.success.astype(bool)]))}


def bayes_config(overrides):
    """BayesConfig with ``key=value`` overrides (``belief.`` prefix for BeliefConfig fields)."""
    import ast
    import dataclasses

    from plumetrace.policies.bayesian import BayesConfig

    top, belief = {}, {}
    for item in overrides:
        key, _, value = item.partition("=")
        (belief if key.startswith("belief.") else top)[key.removeprefix("belief.")] = ast.literal_eval(value)
    config = BayesConfig(**top)
    return dataclasses.replace(config, belief=dataclasses.replace(config.belief, **belief)) if belief else config


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--episodes", type=int, default=10000)
    p.add_argument("--sensor", default="paper")
    p.add_argument("--suite", help="a suite file (`plumetrace suite make`) instead of the default suite "
                                   "(--episodes then takes its first episodes; --agents and --sensor come from it)")
    p.add_argument("--dataset", help="the suite's map dataset file (default: the one the suite names)")
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--batch-size", type=int, default=500)
    p.add_argument("--workers", type=int, default=1, help="processes running batches in parallel (default 1)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="a BayesConfig field (Python literal), e.g. probe_samples=2048 or "
                        "belief.log_q_range='(-6.9, 6.9)' (repeatable)")
    p.add_argument("--finds", action="store_true",
                   help="also report the mean step of the first and the last find, per visibility and per map, "
                        "and the planner's paths scored with localization free (``free_localization``; "
                        "records paths: slower)")
    p.add_argument("--told", choices=("env_state", "reward"), default="env_state",
                   help="how the planner learns of finds: the runner's env_state (default), or only the "
                        "global reward of each step, as in a plain Gymnasium/PettingZoo loop")
    p.add_argument("--json", help="also write the numbers to this file")
    p.add_argument("--out", help="also write a result file (<name>.json) for `plumetrace compare` here")
    p.add_argument("--name", default="bayes", help="policy name in the result file (default: bayes)")
    p.add_argument("--default-memory", action="store_true",
                   help="keep NumPy's and glibc's memory defaults (plumetrace.memory; for an A/B of its effect)")
    args = p.parse_args()
    if not args.default_memory:
        from plumetrace.memory import tune_for_batches

        tune_for_batches()

    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.policies.bayesian import BayesPolicy

    suite, dataset = suite_head(args.suite, args.dataset, args.episodes, n_agents=args.agents,
                                max_steps=args.max_steps, sensor=args.sensor)
    if args.suite:
        args.agents, args.sensor, args.max_steps = suite.n_agents, suite.sensor, suite.max_steps
    policy = BayesPolicy(suite_task(suite, dataset), None, config=bayes_config(args.overrides), sensor=args.sensor)
    counter = {"steps": 0, "rows": 0, "time": 0.0}  # per process: exact with --workers 1
    act = policy.act

    def timed_act(obs, state, start, env_state=None):
        t0 = time.perf_counter()
        if args.told == "reward":  # what a plain loop has: the global reward of the last step
            out = act(obs, state, start, reward=step_reward(state, env_state))
        else:
            out = act(obs, state, start, env_state)
        counter["time"] += time.perf_counter() - t0
        counter["steps"] += 1
        counter["rows"] += int((~state.ended).sum())
        return out

    def step_reward(state, env_state):
        """The global reward the env paid for the step into ``obs``: FIND_REWARD per source
        found in it, else STEP_PENALTY (the harness reads it off the found count, as the env
        computes it; the planner sees only this number)."""
        from plumetrace.envs.core import FIND_REWARD, STEP_PENALTY

        new = env_state.found.sum(axis=1) - np.maximum(state.n_found, 0)
        return np.where(new > 0, FIND_REWARD * new, STEP_PENALTY)

    policy.act = timed_act
    t0, before = time.perf_counter(), cpu_usage()
    res = run_suite(policy, suite, dataset, batch_size=args.batch_size, progress=False, name="bayes",
                    record_paths=args.finds, workers=args.workers)
    wall = time.perf_counter() - t0
    cpu = {k: v - before[k] for k, v in cpu_usage().items()}
    vis = visibility(dataset, res.map_ids)
    ci = 1.96 * np.sqrt(res.success.mean() * (1 - res.success.mean()) / res.n_episodes)
    out = {"agents": args.agents, "sensor": args.sensor, "episodes": res.n_episodes, "told": args.told,
           "success": float(res.success.mean()), "success_ci95": float(ci),
           "mean_steps": float(res.steps.mean()), "oracle_steps": float(res.oracle_steps.mean()),
           "steps_by_visibility": {name: (float(res.steps[vis == k].mean()) if (vis == k).any() else None,
                                          int((vis == k).sum()))
                                   for k, name in enumerate(("visible", "faint", "hidden"))},
           "ms_per_episode_step": (1000 * counter["time"] / max(counter["rows"], 1) if args.workers == 1
                                   else 1000 * wall * args.workers / max(float(res.steps.sum()), 1)),
           "ms_per_joint_step_call": 1000 * counter["time"] / max(counter["steps"], 1) if args.workers == 1 else None,
           "workers": args.workers, "cpu": cpu,
           "wall_s": wall, "per_episode": {"map_ids": res.map_ids.tolist(), "steps": res.steps.tolist(),
                                         "success": res.success.tolist(), "visibility": vis.tolist()},
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"}
    if args.finds:
        from plumetrace.evaluation.simulate import found_steps

        at = np.array([np.sort(np.where(f < 0, args.max_steps, f)) for f in
                       (found_steps(p, dataset.cells[m]) for p, m in zip(res.paths, res.map_ids))])
        out["finds"] = {"first": float(at[:, 0].mean()), "last": float(at[:, -1].mean()),
                        "free_localization": free_localization(dataset, res, args.sensor),
                        "by_visibility": {name: [float(at[vis == k, 0].mean()), float(at[vis == k, -1].mean())]
                                          for k, name in enumerate(("visible", "faint", "hidden")) if (vis == k).any()},
                        "by_map": {int(m): [float(at[res.map_ids == m, 0].mean()), float(at[res.map_ids == m, -1].mean())]
                                   for m in np.unique(res.map_ids)}}
    print(json.dumps({k: v for k, v in out.items() if k != "per_episode"}, indent=1))
    sv = out["steps_by_visibility"]
    print(f"| {args.agents} | {args.sensor} | {res.n_episodes} | {100 * out['success']:.1f} ± {100 * ci:.1f} | "
          f"{out['mean_steps']:.1f} | {out['oracle_steps']:.1f} | "
          + " | ".join(f"{v[0]:.1f} ({v[1]})" if v[0] is not None else "-" for v in sv.values())
          + f" | {out['ms_per_episode_step']:.2f} | {wall:.0f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    if args.out:
        from plumetrace.evaluation.commands import evaluation_meta
        from plumetrace.evaluation.metrics import summarize
        from plumetrace.reports.tables import result_record, write_result

        res.policy = args.name
        source = args.suite or f"make_suite(seed=0, episodes={args.episodes}, agents={args.agents}, sensor={args.sensor})"
        meta = evaluation_meta(suite, dataset, args.dataset or suite.dataset_label, source)
        paths = write_result(args.out, result_record(args.name, summarize(res), meta), episodes=res)
        print(f"result -> {paths['json']}")


if __name__ == "__main__":
    main()
