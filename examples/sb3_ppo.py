"""Train Stable-Baselines3 PPO on plumetrace, then score it on an evaluation suite.

    pip install -e '.[sb3]'                 # stable-baselines3 (make test installs it)
    python examples/sb3_ppo.py              # full size: 150,000 env steps (a few minutes), 500 episodes
    python examples/sb3_ppo.py --tiny       # a few seconds: what tests/test_examples.py runs

An off-the-shelf MlpPolicy cannot use raw readings (1e-300 .. 1e3 g/m^3), so every env is wrapped in
``plumetrace.wrappers.FeatureObservation`` with the learner's options (visits of the neighbouring
cells, the wind frame, the previous action), and the rewards are normalised by SB3's VecNormalize.
The model is then scored on a suite of fixed test-split episodes drawn with another seed than the
training's, through the same wrapper stack around the suite's replay env
(``evaluate_policy(..., env_fn=...)``): the scores are those ``plumetrace evaluate`` gives every
other searcher on that suite. The random walk on the same suite is printed beside it.

The policy is scored with its actions sampled (PPO's own stochastic policy, torch seeded): its
most likely actions alone (``--deterministic``) depend on little memory (the previous move and the
neighbours' visits) and loop, so they rarely finish an episode
(docs/results.md#an-off-the-shelf-learner-sb3-ppo-against-the-random-walk).
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym

import plumetrace  # noqa: F401  registers plumetrace/PlumeTrace-v0
from plumetrace.evaluation import evaluate_policy, make_suite, make_suite_policy, run_suite, summarize
from plumetrace.scenarios import default_dataset
from plumetrace.wrappers import FeatureObservation

OPTIONS = {"visits": True, "wind_frame": True, "previous_action": True}
SHOWN = ("eval/episodes", "eval/success_rate", "eval/success_ci_low", "eval/success_ci_high", "eval/steps_mean")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=150_000, help="PPO env steps (default 150000)")
    parser.add_argument("--episodes", type=int, default=500, help="suite episodes (default 500)")
    parser.add_argument("--max-steps", type=int, default=1000, help="the suite's step cap (default 1000)")
    parser.add_argument("--train-max-steps", type=int, default=500, help="episode cap in training (default 500)")
    parser.add_argument("--envs", type=int, default=8, help="training envs (default 8)")
    parser.add_argument("--agents", type=int, default=2, help="drones N (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="training seed; the suite uses seed + 1")
    parser.add_argument("--tiny", action="store_true", help="a few seconds: 512 steps, 6 episodes of 40 steps")
    parser.add_argument("--deterministic", action="store_true", help="score the most likely actions only")
    parser.add_argument("--save", metavar="FILE", help="also save the model to this FILE (.zip)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args(argv)
    if args.tiny:
        args.timesteps, args.episodes, args.max_steps, args.train_max_steps, args.envs = 512, 6, 40, 40, 2

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(args.threads)
    dataset = default_dataset()

    def make_env():
        env = gym.make("plumetrace/PlumeTrace-v0", n_agents=args.agents, split="train", max_steps=args.train_max_steps)
        return FeatureObservation(env, **OPTIONS)

    train = VecNormalize(DummyVecEnv([make_env] * args.envs), norm_obs=False, gamma=0.995)
    train.seed(args.seed)
    model = PPO(
        "MlpPolicy", train, n_steps=256, batch_size=256, n_epochs=4, ent_coef=0.01, gamma=0.995, seed=args.seed,
        device="cpu", verbose=0,
    )  # fmt: skip
    model.learn(total_timesteps=args.timesteps)
    if args.save:
        model.save(args.save)

    suite = make_suite(
        dataset, n_episodes=args.episodes, n_agents=args.agents, max_steps=args.max_steps, seed=args.seed + 1
    )
    rows = min(50, args.episodes)

    def scoring_stack(envs):  # the training stack, around the suite's replay envs (one SB3 env each)
        return DummyVecEnv([lambda e=e: FeatureObservation(e, **OPTIONS) for e in envs.envs])

    torch.manual_seed(args.seed)
    metrics = evaluate_policy(
        model, suite, dataset, env_fn=scoring_stack, num_envs=rows, deterministic=args.deterministic, name="sb3-ppo"
    )
    random = summarize(run_suite(make_suite_policy("random", suite, dataset), suite, dataset, progress=False))
    print(json.dumps({"sb3-ppo": {k: metrics[k] for k in SHOWN}, "random": {k: random[k] for k in SHOWN}}, indent=1))
    return metrics


if __name__ == "__main__":
    main()
