"""A single-file DQN in the CleanRL style (torch, no RL library) on plumetrace, scored on a suite.

    python examples/cleanrl_dqn.py              # full size: 1,000,000 env steps (a few minutes), 500 episodes
    python examples/cleanrl_dqn.py --tiny       # a few seconds: what tests/test_examples.py runs

CleanRL's ``dqn.py`` on the plumetrace vector env: ``gym.make_vec(..., vectorization_mode=
"vector_entry_point", action_mode="joint")`` (one Discrete(6**N) action, as DQN needs), wrapped in
``FeatureObservationVector`` with the learner's options (visits, wind frame, previous action).
The env autoresets on the next step (Gymnasium's default): the step after an episode's end
returns the next episode's first observation and ignores the action, so that step is not a
transition and is left out of the replay buffer. The Q-network is then scored epsilon-greedy
(--eval-epsilon 0.05, as CleanRL evaluates; its greedy moves alone can loop) on a suite of
another seed through the same wrapper around the suite's replay vector env
(``evaluate_policy(..., env_fn=..., num_envs=...)``), beside the random walk on that suite.
"""

from __future__ import annotations

import argparse
import json
import random
import time

import gymnasium as gym
import numpy as np

import plumetrace  # noqa: F401  registers plumetrace/PlumeTrace-v0
from plumetrace.evaluation import evaluate_policy, make_suite, make_suite_policy, run_suite, summarize
from plumetrace.scenarios import default_dataset
from plumetrace.wrappers import FeatureObservationVector

OPTIONS = {"visits": True, "wind_frame": True, "previous_action": True}
SHOWN = ("eval/episodes", "eval/success_rate", "eval/success_ci_low", "eval/success_ci_high", "eval/steps_mean")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0, help="training seed; the suite uses seed + 1")
    p.add_argument("--total-timesteps", type=int, default=1_000_000)
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--learning-rate", type=float, default=2.5e-4)
    p.add_argument("--buffer-size", type=int, default=100_000)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--tau", type=float, default=1.0, help="target network update rate")
    p.add_argument("--target-network-frequency", type=int, default=500, help="iterations between target updates")
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--start-e", type=float, default=1.0)
    p.add_argument("--end-e", type=float, default=0.05)
    p.add_argument("--exploration-fraction", type=float, default=0.5)
    p.add_argument("--learning-starts", type=int, default=5_000, help="env steps before learning")
    p.add_argument("--train-frequency", type=int, default=1, help="iterations (num_envs env steps) per update")
    p.add_argument("--train-max-steps", type=int, default=500, help="episode cap in training")
    p.add_argument("--episodes", type=int, default=500, help="suite episodes")
    p.add_argument("--eval-epsilon", type=float, default=0.05, help="random actions when scored (0: greedy)")
    p.add_argument("--max-steps", type=int, default=1000, help="the suite's step cap")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--tiny", action="store_true", help="a few seconds: 1,000 steps, 6 episodes of 40 steps")
    args = p.parse_args(argv)
    if args.tiny:
        args.total_timesteps, args.num_envs, args.learning_starts, args.batch_size = 1_000, 4, 200, 32
        args.episodes, args.max_steps, args.train_max_steps = 6, 40, 40
    return args


def linear_schedule(start_e: float, end_e: float, duration: int, t: int) -> float:
    slope = (end_e - start_e) / max(duration, 1)
    return max(slope * t + start_e, end_e)


def make_network(obs_size: int, n_actions: int):
    from torch import nn

    return nn.Sequential(nn.Linear(obs_size, 120), nn.ReLU(), nn.Linear(120, 84), nn.ReLU(), nn.Linear(84, n_actions))


class ReplayBuffer:
    """Transitions (obs, action, reward, next_obs, terminated) in a ring of NumPy arrays."""

    def __init__(self, size: int, obs_size: int):
        self.obs = np.zeros((size, obs_size), np.float32)
        self.next_obs = np.zeros((size, obs_size), np.float32)
        self.actions = np.zeros(size, np.int64)
        self.rewards = np.zeros(size, np.float32)
        self.terminated = np.zeros(size, np.float32)
        self.size, self.pos, self.full = size, 0, False

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        for i in range(len(obs)):
            self.obs[self.pos], self.next_obs[self.pos] = obs[i], next_obs[i]
            self.actions[self.pos], self.rewards[self.pos], self.terminated[self.pos] = (
                action[i],
                reward[i],
                terminated[i],
            )
            self.pos = (self.pos + 1) % self.size
            self.full = self.full or self.pos == 0

    def sample(self, n: int, rng: np.random.Generator):
        idx = rng.integers(0, self.size if self.full else self.pos, size=n)
        return self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], self.terminated[idx]


def main(argv=None) -> dict:
    args = parse_args(argv)
    import torch
    import torch.nn.functional as F

    random.seed(args.seed)
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    dataset = default_dataset()

    envs = FeatureObservationVector(
        gym.make_vec(
            "plumetrace/PlumeTrace-v0",
            num_envs=args.num_envs,
            vectorization_mode="vector_entry_point",
            n_agents=args.agents,
            split="train",
            max_steps=args.train_max_steps,
            action_mode="joint",
        ),
        **OPTIONS,
    )
    obs_size, n_actions = envs.single_observation_space.shape[0], int(envs.single_action_space.n)
    q_network, target_network = make_network(obs_size, n_actions), make_network(obs_size, n_actions)
    target_network.load_state_dict(q_network.state_dict())
    optimizer = torch.optim.Adam(q_network.parameters(), lr=args.learning_rate)
    rb = ReplayBuffer(args.buffer_size, obs_size)

    start_time = time.time()
    obs, _ = envs.reset(seed=args.seed)
    autoreset = np.zeros(args.num_envs, dtype=bool)  # rows whose next step starts a new episode
    iterations = args.total_timesteps // args.num_envs
    for iteration in range(iterations):
        global_step = iteration * args.num_envs
        epsilon = linear_schedule(
            args.start_e, args.end_e, int(args.exploration_fraction * args.total_timesteps), global_step
        )
        with torch.no_grad():
            greedy = q_network(torch.as_tensor(obs)).argmax(dim=1).numpy()
        explore = rng.random(args.num_envs) < epsilon
        actions = np.where(explore, rng.integers(0, n_actions, size=args.num_envs), greedy)
        next_obs, rewards, terminations, truncations, _ = envs.step(actions)
        keep = ~autoreset  # the autoreset step is no transition
        rb.add(obs[keep], actions[keep], rewards[keep], next_obs[keep], terminations[keep])
        autoreset = terminations | truncations
        obs = next_obs

        if global_step > args.learning_starts and iteration % args.train_frequency == 0:
            b_obs, b_actions, b_rewards, b_next, b_term = (torch.as_tensor(x) for x in rb.sample(args.batch_size, rng))
            with torch.no_grad():
                target_max = target_network(b_next).max(dim=1).values
                td_target = b_rewards + args.gamma * target_max * (1 - b_term)
            old_val = q_network(b_obs).gather(1, b_actions[:, None]).squeeze(1)
            loss = F.mse_loss(td_target, old_val)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        if iteration % args.target_network_frequency == 0:
            for target, online in zip(target_network.parameters(), q_network.parameters()):
                target.data.copy_(args.tau * online.data + (1.0 - args.tau) * target.data)
    train_s = time.time() - start_time

    eval_rng = np.random.default_rng(args.seed + 1)

    def greedy_policy(features: np.ndarray) -> np.ndarray:  # (E, obs_size) -> (E,) joint actions
        with torch.no_grad():
            greedy = q_network(torch.as_tensor(np.asarray(features, dtype=np.float32))).argmax(dim=-1).numpy()
        explore = eval_rng.random(len(greedy)) < args.eval_epsilon  # CleanRL's evaluation: epsilon 0.05
        return np.where(explore, eval_rng.integers(0, n_actions, size=len(greedy)), greedy)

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
        name="cleanrl-dqn",
    )
    random_walk = summarize(run_suite(make_suite_policy("random", suite, dataset), suite, dataset, progress=False))
    shown = {"cleanrl-dqn": {k: metrics[k] for k in SHOWN}, "random": {k: random_walk[k] for k in SHOWN}}
    print(json.dumps({"train_s": round(train_s, 1), "env_steps": iterations * args.num_envs, **shown}, indent=1))
    return metrics


if __name__ == "__main__":
    main()
