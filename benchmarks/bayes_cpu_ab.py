"""CPU time per episode-step of Bayesian planner configurations, interleaved in one process
every round runs each configuration on the same block of suite episodes, so load
drift on a shared machine hits them alike; ``time.process_time`` counts this process's CPU only.

    nice -n 15 .venv/bin/python benchmarks/bayes_cpu_ab.py --suite check300.json --blocks 6 --block 25 \\
        --config "" --config probe_samples=2048 --config chunk=64

A configuration is a comma-separated list of ``key=value`` BayesConfig overrides (as
``bayes_eval.py --set``, ``plumetrace.policies.bayes.config.with_overrides``); "" is the default
planner.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", required=True, help="a suite file (`plumetrace suite make`)")
    p.add_argument("--dataset", help="the suite's map dataset file (default: the one the suite names)")
    p.add_argument("--blocks", type=int, default=6)
    p.add_argument("--block", type=int, default=25, help="episodes per block (one batch)")
    p.add_argument("--config", action="append", default=[], help="overrides, comma-separated (repeatable)")
    args = p.parse_args()

    from bayes_eval import suite_and_dataset

    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.policies.bayes import BayesConfig, BayesPolicy
    from plumetrace.policies.bayes.config import with_overrides

    full, dataset = suite_and_dataset(args.suite, args.dataset, args.blocks * args.block)
    configs = [[c for c in item.split(",") if c] for item in (args.config or [""])]
    totals = [[0.0, 0, 0] for _ in configs]  # CPU s, episode-steps, steps to the end
    for k in range(args.blocks):
        suite = full.select(slice(k * args.block, (k + 1) * args.block))
        for total, overrides in zip(totals, configs):
            policy = BayesPolicy(suite_task(suite, dataset), None, config=with_overrides(BayesConfig(), overrides))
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
        print(
            f"block {k}: "
            + "; ".join(f"[{','.join(c) or 'default'}] {1000 * t[0] / t[1]:.2f} ms" for c, t in zip(configs, totals)),
            flush=True,
        )
    print("| configuration | ms of CPU per episode-step | episode-steps | mean steps |")
    print("|---|---:|---:|---:|")
    for c, t in zip(configs, totals):
        mean_steps = t[2] / (args.blocks * args.block)
        print(f"| {','.join(c) or 'default'} | {1000 * t[0] / t[1]:.3f} | {t[1]} | {mean_steps:.2f} |")


if __name__ == "__main__":
    main()
