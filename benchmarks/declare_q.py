"""What a declare-task model thinks declaring is worth: Q(DECLARE) against its best move, by how
many sources are still unfound, over its own greedy episodes.

    nice -n 10 .venv/bin/python benchmarks/declare_q.py runs/declare-ft/final.pt --dataset maps/varying16.npz

The model (a run's final.pt or best.pt of ``train.task=declare``) acts greedily for up to --steps
steps in --episodes episodes on the test maps of --dataset (N from the model, the declare task,
starts drawn with --seed). At every step of every live drone: its Q(DECLARE) minus its largest
move Q-value (scaled reward units, as the network outputs them), grouped by the number of the
map's sources still unfound then (the swarm declares when any drone's gap is positive; the
network is not told this number). A model that had learned when the search is over would show
a positive gap with none left and a negative one otherwise.
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="a declare-task model file")
    p.add_argument("--dataset", default="maps/varying16.npz", help="maps with a varying count (default %(default)s)")
    p.add_argument("--episodes", type=int, default=400, help="episodes run at once (default 400)")
    p.add_argument("--steps", type=int, default=400, help="steps at most (default 400)")
    p.add_argument("--seed", type=int, default=0, help="the starts' seed (default 0)")
    args = p.parse_args(argv)

    from plumetrace.envs.config import EnvConfig
    from plumetrace.envs.core import PlumeCore
    from plumetrace.envs.declare import DECLARE
    from plumetrace.learning.checkpoint import load_model
    from plumetrace.learning.policy import load_policy
    from plumetrace.policies.base import TaskInfo
    from plumetrace.scenarios.dataset import load

    dataset = load(args.dataset)
    n_agents = int(load_model(args.model)["n_agents"])
    config = EnvConfig(n_agents=n_agents, max_steps=args.steps, task="declare")
    core = PlumeCore(dataset, config, map_ids=dataset.split_ids("test"))
    policy = load_policy(args.model, TaskInfo.from_core(core))
    rng = np.random.default_rng(args.seed)
    env = core.reset(args.episodes, rng)
    memory = policy.initial_state(args.episodes)
    observation, start = core.observation(env), np.ones(args.episodes, dtype=bool)
    live = np.ones(args.episodes, dtype=bool)
    left_of_map = core.n_sources - env.found.sum(axis=1)  # padding slots start found
    gaps: dict[int, list] = {}
    for _ in range(args.steps):
        features, masks = policy.inputs(observation, memory, start, env)
        actions, q, memory = policy.act_features(features, masks, memory, start, observation, with_q=True)
        gap = q[..., DECLARE] - q[..., :DECLARE].max(axis=-1)  # (E, N)
        left = core.n_sources - env.found.sum(axis=1)
        for k in np.unique(left[live]):
            gaps.setdefault(int(k), []).append(gap[live & (left == k)].ravel())
        _, terminated, truncated = core.step(env, policy.frame.to_world(actions), rng)
        observation, start = core.observation(env), np.zeros(args.episodes, dtype=bool)
        live &= ~(terminated | truncated)
        if not live.any():
            break
    print(f"{args.model}: {args.episodes} episodes on {len(core.map_ids)} test maps of {args.dataset}")
    print(f"maps' counts: {np.bincount(left_of_map, minlength=5)[1:].tolist()} episodes with 1..4 sources")
    print("| sources unfound | drone-steps | gap mean | median | 99th pct | max | share > 0 |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for k in sorted(gaps):
        g = np.concatenate(gaps[k])
        print(
            f"| {k} | {len(g):,} | {g.mean():.2f} | {np.median(g):.2f} | {np.quantile(g, 0.99):.2f} | "
            f"{g.max():.2f} | {(g > 0).mean():.4f} |"
        )


if __name__ == "__main__":
    main()
