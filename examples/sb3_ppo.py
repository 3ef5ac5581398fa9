"""Train Stable-Baselines3 PPO on plumetrace, then score it on an evaluation suite.

    pip install -e '.[sb3]'            # stable-baselines3 (make test installs it)
    python examples/sb3_ppo.py --timesteps 20000 --episodes 500

An off-the-shelf MlpPolicy cannot use raw readings (1e-300 .. 1e3 g/m^3), so the env is wrapped in
``plumetrace.wrappers.FeatureObservation`` (the learner's own features). The policy is then
scored with ``plumetrace.evaluation.evaluate_policy`` on a suite of fixed test-split episodes,
the same metrics ``plumetrace evaluate`` gives every other searcher (it tells from the model's
observation space that the model wants the features). A few thousand steps teach PPO little;
this shows the plumbing, not a result.
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym

import plumetrace  # noqa: F401  registers plumetrace/PlumeTrace-v0
from plumetrace.evaluation import evaluate_policy, make_suite
from plumetrace.scenarios import default_dataset
from plumetrace.wrappers import FeatureObservation


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=20000, help="PPO env steps (default 20000)")
    parser.add_argument("--episodes", type=int, default=500, help="suite episodes (default 500)")
    parser.add_argument("--max-steps", type=int, default=200, help="step cap in training and in the suite")
    parser.add_argument("--agents", type=int, default=2, help="drones N (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="seed of PPO and of the suite")
    parser.add_argument("--n-steps", type=int, default=512, help="PPO rollout length (default 512)")
    parser.add_argument("--save", metavar="FILE", help="also save the model to this FILE (.zip)")
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (default 1: on 2 shared cores more threads are slower)"
    )
    args = parser.parse_args(argv)

    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(args.threads)
    env = FeatureObservation(
        gym.make("plumetrace/PlumeTrace-v0", n_agents=args.agents, split="train", max_steps=args.max_steps)
    )
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=args.n_steps,
        batch_size=min(64, args.n_steps),
        n_epochs=4,
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=args.timesteps)
    if args.save:
        model.save(args.save)

    suite = make_suite(
        default_dataset(), n_episodes=args.episodes, n_agents=args.agents, max_steps=args.max_steps, seed=args.seed
    )
    metrics = evaluate_policy(model, suite, name="sb3-ppo")
    print(
        json.dumps(
            {
                k: metrics[k]
                for k in (
                    "eval/episodes",
                    "eval/success_rate",
                    "eval/steps_mean",
                    "eval/found_mean",
                    "eval/oracle_ratio",
                )
            },
            indent=1,
        )
    )
    return metrics


if __name__ == "__main__":
    main()
