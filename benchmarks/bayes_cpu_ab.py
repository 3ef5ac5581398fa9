"""CPU time per episode-step of Bayesian planner configurations, interleaved in one process
(issue 11): every round runs each configuration on the same block of suite episodes, so load
drift on a shared machine hits them alike; ``time.process_time`` counts this process's CPU only.

    nice -n 15 .venv/bin/python benchmarks/bayes_cpu_ab.py --suite check300.json --blocks 6 --block 25 \\
        --config "" --config prune=True --config route_len=4

A configuration is a comma-separated list of ``key=value`` BayesConfig overrides (as
``bayes_eval.py --set``); "" is the default planner.
"""

from __future__ import annotations

import argparse
import dataclasses
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", required=True, help="a suite file (`plumetrace suite make`)")
    p.add_argument("--dataset", help="the suite's map dataset file (default: the one the suite names)")
    p.add_argument("--blocks", type=int, default=6)
    p.add_argument("--block", type=int, default=25, help="episodes per block (one batch)")
    p.add_argument("--config", action="append", default=[], help="overrides, comma-separated (repeatable)")
    args = p.parse_args()

    from bayes_eval import bayes_config

    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.evaluation.suite import load_suite
    from plumetrace.policies.bayesian import BayesPolicy
    from plumetrace.scenarios import default_dataset, load

    full = load_suite(args.suite)
    label = args.dataset or (None if full.dataset_label == "default" else full.dataset_label)
    dataset = load(label) if label else default_dataset()
    configs = [[c for c in item.split(",") if c] for item in (args.config or [""])]
    totals = [[0.0, 0, 0] for _ in configs]  # CPU s, episode-steps, steps to the end
    for k in range(args.blocks):
        head = slice(k * args.block, (k + 1) * args.block)
        suite = dataclasses.replace(full, map_ids=full.map_ids[head], starts=full.starts[head],
                                    noise_seeds=full.noise_seeds[head])
        for total, overrides in zip(totals, configs):
            policy = BayesPolicy(suite_task(suite, dataset), None, config=bayes_config(overrides))
            act = policy.act

            def timed(obs, state, start, env_state=None, act=act, total=total):
                t0 = time.process_time()
                out = act(obs, state, start, env_state)
                total[0] += time.process_time() - t0
                total[1] += int((~state.ended).sum())
                return out

            policy.act = timed
            res = run_suite(policy, suite, dataset, batch_size=args.block, progress=False, name="bayes")
            total[2] += int(res.steps.sum())
        print(f"block {k}: " + "; ".join(f"[{','.join(c) or 'default'}] {1000 * t[0] / t[1]:.2f} ms"
                                         for c, t in zip(configs, totals)), flush=True)
    print("| configuration | ms of CPU per episode-step | episode-steps | mean steps |")
    print("|---|---:|---:|---:|")
    for c, t in zip(configs, totals):
        print(f"| {','.join(c) or 'default'} | {1000 * t[0] / t[1]:.3f} | {t[1]} | {t[2] / (args.blocks * args.block):.2f} |")


if __name__ == "__main__":
    main()
