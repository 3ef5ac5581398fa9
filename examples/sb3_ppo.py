"""Train Stable-Baselines3 PPO on plumetrace's vector env, then score it on an evaluation suite.

    pip install -e '.[sb3]'                 # stable-baselines3 (make test installs it)
    python examples/sb3_ppo.py              # full size: 2,000,000 env steps (a few minutes), 500 episodes
    python examples/sb3_ppo.py --tiny       # a few seconds: what tests/test_examples.py runs

An off-the-shelf MlpPolicy cannot use raw readings (1e-300 .. 1e3 g/m^3), so the env is wrapped in
``plumetrace.wrappers.FeatureObservationVector`` with the learner's options (visits of the
neighbouring cells, the wind frame, the previous action). PPO needs experience more than
anything here, so it trains on 64 rows of plumetrace's vector env stepped together
(``gym.make_vec(..., vectorization_mode="vector_entry_point")``), handed to SB3 by ``SB3VecEnv``
below: SB3 resets an ended row in the step that ends it (its last observation in
``info["terminal_observation"]``), which the vector env does with ``reset(options={"reset_mask":
...})``. The model is then scored on a suite of fixed test-split episodes drawn with another seed
than the training's, through the same wrapper around the suite's replay vector env
(``evaluate_policy(..., env_fn=..., num_envs=...)``): the scores are those ``plumetrace
evaluate`` gives every other searcher on that suite. The random walk on the same suite is printed
beside it.

The policy is scored with its actions sampled (PPO's own stochastic policy, torch seeded): its
most likely actions alone (``--deterministic``) depend on little memory (the previous move and the
neighbours' visits) and loop, so they rarely finish an episode
(docs/results.md#an-off-the-shelf-learner-sb3-ppo-against-the-random-walk).
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import plumetrace  # noqa: F401  registers plumetrace/PlumeTrace-v0
from plumetrace.evaluation import evaluate_policy, make_suite, make_suite_policy, run_suite, summarize
from plumetrace.scenarios import default_dataset
from plumetrace.wrappers import FeatureObservationVector

OPTIONS = {"visits": True, "wind_frame": True, "previous_action": True}
SHOWN = ("eval/episodes", "eval/success_rate", "eval/success_ci_low", "eval/success_ci_high", "eval/steps_mean")


def sb3_vec_env(envs, seed: int):
    """SB3's VecEnv over a Gymnasium vector env of plumetrace (next-step autoreset): an ended row
    is reset at once with ``reset_mask``, its last observation in ``info["terminal_observation"]``."""
    from stable_baselines3.common.vec_env import VecEnv

    class SB3VecEnv(VecEnv):
        def __init__(self):
            super().__init__(envs.num_envs, envs.single_observation_space, envs.single_action_space)
            self.actions = None

        def reset(self):
            return envs.reset(seed=seed)[0]

        def step_async(self, actions):
            self.actions = np.asarray(actions)

        def step_wait(self):
            obs, reward, terminated, truncated, _ = envs.step(self.actions)
            done = terminated | truncated
            infos = [{} for _ in range(self.num_envs)]
            if done.any():
                for i in np.flatnonzero(done):
                    infos[i] = {"terminal_observation": obs[i].copy(), "TimeLimit.truncated": bool(truncated[i])}
                fresh = envs.reset(options={"reset_mask": done})[0]
                obs = np.where(done[:, None], fresh, obs)
            return obs, reward.astype(np.float32), done, infos

        def close(self):
            envs.close()

        def get_attr(self, attr_name, indices=None):
            return [None] * self.num_envs

        def set_attr(self, attr_name, value, indices=None):
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * self.num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * self.num_envs

    return SB3VecEnv()


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=2_000_000, help="PPO env steps (default 2000000)")
    parser.add_argument("--episodes", type=int, default=500, help="suite episodes (default 500)")
    parser.add_argument("--max-steps", type=int, default=1000, help="the suite's step cap (default 1000)")
    parser.add_argument("--train-max-steps", type=int, default=500, help="episode cap in training (default 500)")
    parser.add_argument("--envs", type=int, default=64, help="vector env rows in training (default 64)")
    parser.add_argument("--agents", type=int, default=2, help="drones N (default 2)")
    parser.add_argument("--seed", type=int, default=0, help="training seed; the suite uses seed + 1")
    parser.add_argument("--tiny", action="store_true", help="a few seconds: 512 steps, 6 episodes of 40 steps")
    parser.add_argument("--deterministic", action="store_true", help="score the most likely actions only")
    parser.add_argument("--save", metavar="FILE", help="also save the model to this FILE (.zip)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args(argv)
    if args.tiny:
        args.timesteps, args.episodes, args.max_steps, args.train_max_steps, args.envs = 512, 6, 40, 40, 8

    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(args.threads)
    dataset = default_dataset()
    envs = gym.make_vec(
        "plumetrace/PlumeTrace-v0",
        num_envs=args.envs,
        vectorization_mode="vector_entry_point",
        n_agents=args.agents,
        split="train",
        max_steps=args.train_max_steps,
    )
    train = sb3_vec_env(FeatureObservationVector(envs, **OPTIONS), seed=args.seed)
    model = PPO(
        "MlpPolicy", train, n_steps=64, batch_size=min(1024, 64 * args.envs), n_epochs=4, ent_coef=0.01,
        gamma=0.995, seed=args.seed, device="cpu", verbose=0,
    )  # fmt: skip
    model.learn(total_timesteps=args.timesteps)
    if args.save:
        model.save(args.save)

    suite = make_suite(
        dataset, n_episodes=args.episodes, n_agents=args.agents, max_steps=args.max_steps, seed=args.seed + 1
    )
    torch.manual_seed(args.seed)
    metrics = evaluate_policy(
        model,
        suite,
        dataset,
        env_fn=lambda replay: FeatureObservationVector(replay, **OPTIONS),  # the training's wrapper
        num_envs=min(50, args.episodes),
        deterministic=args.deterministic,
        name="sb3-ppo",
    )
    random = summarize(run_suite(make_suite_policy("random", suite, dataset), suite, dataset, progress=False))
    print(json.dumps({"sb3-ppo": {k: metrics[k] for k in SHOWN}, "random": {k: random[k] for k in SHOWN}}, indent=1))
    return metrics


if __name__ == "__main__":
    main()
