"""TorchRL DQN on plumetrace (GymWrapper, a Collector, DQNLoss), scored on an evaluation suite.

    pip install torchrl tensordict            # a torchrl release built for the installed torch
    python examples/torchrl_dqn.py            # full size: 150,000 env steps (a few minutes), 500 episodes
    python examples/torchrl_dqn.py --tiny     # a few seconds: what tests/test_examples.py runs

TorchRL wraps the Gymnasium env ``FeatureObservation(gym.make("plumetrace/PlumeTrace-v0",
action_mode="joint"), visits=True, wind_frame=True, previous_action=True)`` with ``GymWrapper``
(integer actions: ``categorical_action_encoding=True``); a ``QValueActor`` over an MLP acts with
epsilon-greedy exploration, a ``Collector`` (``SyncDataCollector`` before torchrl 0.11) gathers
frames into a replay buffer and ``DQNLoss`` with a hard-updated target network learns from it.
The Q-network is then scored epsilon-greedy (--eval-epsilon 0.05, as CleanRL evaluates; its
greedy moves alone can loop) on a suite of another seed through the same wrapper around the
suite's replay vector env (``evaluate_policy(..., env_fn=..., num_envs=...)``), beside the random
walk on that suite.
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


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=150_000, help="env steps (default 150000)")
    p.add_argument("--frames-per-batch", type=int, default=1000)
    p.add_argument("--updates-per-batch", type=int, default=100)
    p.add_argument("--learning-starts", type=int, default=5_000)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--lr", type=float, default=2.5e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--train-max-steps", type=int, default=500, help="episode cap in training")
    p.add_argument("--episodes", type=int, default=500, help="suite episodes")
    p.add_argument("--eval-epsilon", type=float, default=0.05, help="random actions when scored (0: greedy)")
    p.add_argument("--max-steps", type=int, default=1000, help="the suite's step cap")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--seed", type=int, default=0, help="training seed; the suite uses seed + 1")
    p.add_argument("--tiny", action="store_true", help="a few seconds: 600 frames, 6 episodes of 40 steps")
    args = p.parse_args(argv)
    if args.tiny:
        args.frames, args.frames_per_batch, args.updates_per_batch, args.learning_starts = 600, 200, 4, 200
        args.batch_size, args.episodes, args.max_steps, args.train_max_steps = 32, 6, 40, 40

    import torch

    try:
        from torchrl.collectors import Collector  # torchrl >= 0.11
    except ImportError:
        from torchrl.collectors import SyncDataCollector as Collector
    from tensordict.nn import TensorDictSequential
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.envs import GymWrapper
    from torchrl.modules import MLP, EGreedyModule, QValueActor
    from torchrl.objectives import DQNLoss, HardUpdate

    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    gym_env = FeatureObservation(
        gym.make(
            "plumetrace/PlumeTrace-v0",
            n_agents=args.agents,
            split="train",
            max_steps=args.train_max_steps,
            action_mode="joint",
        ),
        **OPTIONS,
    )
    env = GymWrapper(gym_env, categorical_action_encoding=True)
    env.set_seed(args.seed)
    obs_size, n_actions = gym_env.observation_space.shape[0], int(gym_env.action_space.n)
    value_net = MLP(in_features=obs_size, out_features=n_actions, num_cells=[120, 84])
    actor = QValueActor(value_net, in_keys=["observation"], spec=env.action_spec)
    exploration = EGreedyModule(env.action_spec, annealing_num_steps=args.frames // 2, eps_init=1.0, eps_end=0.05)
    collector = Collector(
        env,
        TensorDictSequential(actor, exploration),
        frames_per_batch=args.frames_per_batch,
        total_frames=args.frames,
    )
    buffer = ReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=args.batch_size)
    loss = DQNLoss(actor, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=args.gamma)
    target = HardUpdate(loss, value_network_update_interval=500)
    optimizer = torch.optim.Adam(loss.parameters(), lr=args.lr)

    start, frames = time.time(), 0
    for data in collector:
        buffer.extend(data.reshape(-1))
        frames += data.numel()
        exploration.step(data.numel())
        if frames >= args.learning_starts:
            for _ in range(args.updates_per_batch):
                values = loss(buffer.sample())
                optimizer.zero_grad()
                values["loss"].backward()
                optimizer.step()
                target.step()
        collector.update_policy_weights_()
    collector.shutdown()
    train_s = time.time() - start

    eval_rng = np.random.default_rng(args.seed + 1)

    def greedy_policy(features: np.ndarray) -> np.ndarray:  # (E, obs_size) -> (E,) joint actions
        with torch.no_grad():
            greedy = value_net(torch.as_tensor(np.asarray(features, dtype=np.float32))).argmax(dim=-1).numpy()
        explore = eval_rng.random(len(greedy)) < args.eval_epsilon  # CleanRL's evaluation: epsilon 0.05
        return np.where(explore, eval_rng.integers(0, n_actions, size=len(greedy)), greedy)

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
        name="torchrl-dqn",
    )
    random_walk = summarize(run_suite(make_suite_policy("random", suite, dataset), suite, dataset, progress=False))
    shown = {"torchrl-dqn": {k: metrics[k] for k in SHOWN}, "random": {k: random_walk[k] for k in SHOWN}}
    print(json.dumps({"train_s": round(train_s, 1), "frames": frames, **shown}, indent=1))
    return metrics


if __name__ == "__main__":
    main()
