"""RLlib PPO (Ray's new API stack, torch) on plumetrace, scored on an evaluation suite.

    pip install -e '.[ray]' 'ray[rllib]'      # RLlib needs dm-tree, lz4 and ormsgpack beyond ray[tune]
    python examples/rllib_ppo.py              # full size: 40 iterations of 4,000 env steps (a few minutes)
    python examples/rllib_ppo.py --tiny       # a few seconds of training: what tests/test_examples.py runs

The env is registered with Ray as a creator of ``FeatureObservation(gym.make(
"plumetrace/PlumeTrace-v0", action_mode="joint"), visits=True, wind_frame=True,
previous_action=True)`` (one Discrete(6**N) action; the learner's inputs). PPO trains in this
process (no remote env runners or learners: the example runs on a laptop's cores). The trained
RLModule's actions, sampled from its action logits (``--deterministic``: their argmax, which can
loop), are then scored on a suite of another seed through the same wrapper around the suite's
replay vector env (``evaluate_policy(..., env_fn=..., num_envs=...)``), beside the random walk on
that suite.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import plumetrace  # noqa: F401  registers plumetrace/PlumeTrace-v0
from plumetrace.evaluation import evaluate_policy, make_suite, make_suite_policy, run_suite, summarize
from plumetrace.scenarios import default_dataset
from plumetrace.wrappers import FeatureObservation, FeatureObservationVector

OPTIONS = {"visits": True, "wind_frame": True, "previous_action": True}
SHOWN = ("eval/episodes", "eval/success_rate", "eval/success_ci_low", "eval/success_ci_high", "eval/steps_mean")
ENV_NAME = "plumetrace-features"


def make_env(config: dict) -> gym.Env:
    """The env creator Ray calls (``config`` is the env_config)."""
    import plumetrace  # noqa: F401, F811  a Ray worker process registers the env too

    return FeatureObservation(gym.make("plumetrace/PlumeTrace-v0", action_mode="joint", **config), **OPTIONS)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=40, help="PPO training iterations (default 40)")
    p.add_argument("--batch", type=int, default=4000, help="env steps per iteration (default 4000)")
    p.add_argument("--envs", type=int, default=8, help="envs in the local env runner (default 8)")
    p.add_argument("--train-max-steps", type=int, default=500, help="episode cap in training")
    p.add_argument("--episodes", type=int, default=500, help="suite episodes")
    p.add_argument("--max-steps", type=int, default=1000, help="the suite's step cap")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--seed", type=int, default=0, help="training seed; the suite uses seed + 1")
    p.add_argument("--deterministic", action="store_true", help="score the most likely actions only")
    p.add_argument("--tiny", action="store_true", help="2 iterations of 256 steps, 6 episodes of 40 steps")
    args = p.parse_args(argv)
    if args.tiny:
        args.iterations, args.batch, args.envs, args.episodes, args.max_steps, args.train_max_steps = (
            2,
            256,
            2,
            6,
            40,
            40,
        )

    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import register_env

    torch.set_num_threads(1)
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    register_env(ENV_NAME, make_env)
    env_config = {"n_agents": args.agents, "split": "train", "max_steps": args.train_max_steps}
    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .framework("torch")
        .env_runners(num_env_runners=0, num_envs_per_env_runner=args.envs)
        .learners(num_learners=0)
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=min(256, args.batch),
            num_epochs=4,
            gamma=0.995,
            entropy_coeff=0.01,
        )
        .debugging(seed=args.seed)
    )
    algo = config.build_algo()
    start = time.time()
    try:
        for _ in range(args.iterations):
            algo.train()
        train_s = time.time() - start
        module = algo.get_module()

        generator = torch.Generator().manual_seed(args.seed)

        def greedy_policy(features: np.ndarray) -> np.ndarray:  # (E, obs_size) -> (E,) joint actions
            with torch.no_grad():
                out = module.forward_inference({"obs": torch.as_tensor(np.asarray(features, dtype=np.float32))})
            logits = out["action_dist_inputs"]
            if args.deterministic:
                return logits.argmax(dim=-1).numpy()
            return torch.multinomial(torch.softmax(logits, dim=-1), 1, generator=generator)[:, 0].numpy()

        dataset = default_dataset()
        suite = make_suite(
            dataset, n_episodes=args.episodes, n_agents=args.agents, max_steps=args.max_steps, seed=args.seed + 1
        )
        metrics = evaluate_policy(
            greedy_policy,
            suite,
            dataset,
            env_fn=lambda replay: FeatureObservationVector(replay, **OPTIONS),
            num_envs=min(50, args.episodes),
            batched=True,
            action_mode="joint",
            name="rllib-ppo",
        )
    finally:
        algo.stop()
        ray.shutdown()
    random_walk = summarize(run_suite(make_suite_policy("random", suite, dataset), suite, dataset, progress=False))
    shown = {"rllib-ppo": {k: metrics[k] for k in SHOWN}, "random": {k: random_walk[k] for k in SHOWN}}
    print(json.dumps({"train_s": round(train_s, 1), **shown}, indent=1))
    return metrics


if __name__ == "__main__":
    main()
