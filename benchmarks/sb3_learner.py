"""An off-the-shelf learner against the random walk: SB3 PPO (or DQN) on FeatureObservation with the
learner's options, trained for a wall-clock budget, scored on a suite of another seed.

    .venv/bin/python benchmarks/sb3_learner.py [--algo ppo] [--seconds 240] [--episodes 1000]
        [--suite-seed 1] [--out benchmarks/results/sb3/ppo.json]

Training: the paper's maps (train split), N = 2, paper sensor, episodes capped at
--train-max-steps, the features of ``FeatureObservation(visits=True, wind_frame=True,
previous_action=True)`` (the inputs of the project's own learner) for ``--envs`` rows of
PlumeCore stepped together in an SB3 VecEnv (``core_vec_env``), torch on one thread, seed 0; SB3
stops at the first step after --seconds of wall time (or at --timesteps). Scoring: a suite of
--episodes test-split episodes drawn from --suite-seed (not the training seed), cap --max-steps,
through ``evaluate_policy(model, suite, observation=OPTIONS)`` (the runner; the features built by
the wrapper's LearnerFeatures), the policy deterministic and sampled, and the random walk on the
same suite; as a check, the deterministic policy on the first --check-episodes episodes through
``FeatureObservationVector`` around the suite replay env (how many episodes come out identical).
Writes one JSON record (success with its 95% Wilson interval, mean steps, the budget in env
steps and wall seconds, the machine) and prints a table. A benchmark, not a test
(tests/test_examples.py runs it at a tiny size).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

OPTIONS = {"visits": True, "wind_frame": True, "previous_action": True}
KEYS = ("eval/success_rate", "eval/success_ci_low", "eval/success_ci_high", "eval/steps_mean", "eval/found_mean")


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=("ppo", "dqn"), default="ppo")
    p.add_argument("--seconds", type=float, default=240.0, help="training wall-clock budget (default 240)")
    p.add_argument("--timesteps", type=int, default=10_000_000, help="env-step cap of the training")
    p.add_argument("--envs", type=int, default=64, help="training env rows (default 64)")
    p.add_argument("--train-max-steps", type=int, default=500, help="episode cap in training (default 500)")
    p.add_argument("--episodes", type=int, default=1000, help="suite episodes (default 1000)")
    p.add_argument("--max-steps", type=int, default=1000, help="suite step cap (default 1000)")
    p.add_argument("--suite-seed", type=int, default=1, help="suite seed (default 1; training uses seed 0)")
    p.add_argument("--eval-envs", type=int, default=50, help="replay rows of the replay check (default 50)")
    p.add_argument("--check-episodes", type=int, default=100, help="episodes of the replay check (default 100)")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--dataset", default=None, help="a dataset file (default: the paper dataset)")
    p.add_argument(
        "--generalise",
        type=int,
        default=0,
        help="also score the sampled policy and the random walk on generalisation.py's unseen-map and "
        "turned-wind suites, this many episodes each (default 0: none)",
    )
    p.add_argument("--out", default="benchmarks/results/sb3/ppo.json", help="the JSON record ('-': none)")
    return p.parse_args(argv)


def make_model(algo: str, env, seed: int = 0):
    from stable_baselines3 import DQN, PPO

    if algo == "dqn":
        return DQN("MlpPolicy", env, buffer_size=100_000, learning_starts=2_000, train_freq=4, seed=seed, device="cpu")
    return PPO(
        "MlpPolicy", env, n_steps=64, batch_size=1024, n_epochs=4, ent_coef=0.01, gamma=0.995, seed=seed, device="cpu"
    )


def core_vec_env(dataset, n_envs: int, n_agents: int, max_steps: int, seed: int, joint: bool = False):
    """SB3's VecEnv over PlumeCore's batched step with the learner's features (LearnerFeatures,
    what FeatureObservationVector computes): all rows step in one NumPy call, which SB3's
    DummyVecEnv of Gymnasium envs cannot do. SB3's convention: an ended row is reset in the same
    step, its last features in ``info["terminal_observation"]``."""
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import VecEnv

    from plumetrace.envs.core import N_ACTIONS, EnvConfig, PlumeCore
    from plumetrace.wrappers import LearnerFeatures

    class CoreVecEnv(VecEnv):
        def __init__(self):
            self.core = PlumeCore(
                dataset, EnvConfig(n_agents=n_agents, max_steps=max_steps), map_ids=dataset.split_ids("train")
            )
            self.features = LearnerFeatures.from_core(self.core, **OPTIONS)
            actions = (
                spaces.Discrete(N_ACTIONS**n_agents) if joint else spaces.MultiDiscrete(np.full(n_agents, N_ACTIONS))
            )
            super().__init__(n_envs, self.features.space(), actions)
            self.rng = np.random.default_rng(seed)
            self.state = self.memory = self.moves = None

        def reset(self):
            self.state = self.core.reset(self.num_envs, self.rng)
            out, self.memory = self.features(self.core.observation(self.state), np.ones(self.num_envs, bool))
            return out

        def step_async(self, actions):
            actions = np.asarray(actions, dtype=np.int64)
            if joint:  # drone i's move is digit i in base 6
                actions = (actions.reshape(-1, 1) // N_ACTIONS ** np.arange(n_agents)) % N_ACTIONS
            self.moves = actions.reshape(self.num_envs, n_agents)

        def step_wait(self):
            core, state, moves = self.core, self.state, self.moves
            reward, terminated, truncated = core.step(state, self.features.frame.to_world(moves), self.rng)
            done = terminated | truncated
            out, self.memory = self.features(core.observation(state), np.zeros(self.num_envs, bool), self.memory, moves)
            infos = [{} for _ in range(self.num_envs)]
            if done.any():
                for i in np.flatnonzero(done):
                    infos[i] = {"terminal_observation": out[i].copy(), "TimeLimit.truncated": bool(truncated[i])}
                core.reset_where(state, done, self.rng)
                out, self.memory = self.features(core.observation(state), done, self.memory, moves)
            return out, reward.astype(np.float32), done, infos

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self, attr_name, None)] * self.num_envs

        def set_attr(self, attr_name, value, indices=None):
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * self.num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * self.num_envs

    return CoreVecEnv()


class Budget:
    """An SB3 callback that stops training after ``seconds`` of wall time."""

    def __new__(cls, seconds: float):
        from stable_baselines3.common.callbacks import BaseCallback

        class _Budget(BaseCallback):
            def _on_training_start(self) -> None:
                self.start = time.perf_counter()

            def _on_step(self) -> bool:
                return time.perf_counter() - self.start < seconds

        return _Budget()


def replay_check(model, suite, dataset, n: int, rows: int) -> dict:
    """The deterministic policy on the suite's first ``n`` episodes through the runner (features
    built by evaluate_policy) and through FeatureObservationVector around the suite replay env:
    how many episodes come out the same (torch's arithmetic may differ in the last bits between
    batch sizes, which can flip a near tie)."""
    from dataclasses import replace

    from plumetrace.evaluation import evaluate_policy
    from plumetrace.wrappers import FeatureObservationVector

    head = replace(suite, map_ids=suite.map_ids[:n], starts=suite.starts[:n], noise_seeds=suite.noise_seeds[:n])
    runner = evaluate_policy(model, head, dataset, observation=OPTIONS, return_results=True)[1]
    replay = evaluate_policy(
        model,
        head,
        dataset,
        env_fn=lambda envs: FeatureObservationVector(envs, **OPTIONS),
        num_envs=min(rows, n),
        return_results=True,
    )[1]
    same = (runner.steps == replay.steps) & (runner.found == replay.found) & (runner.reward == replay.reward)
    return {"episodes": n, "identical": int(same.sum()), "replay_wall_s": round(replay.wall_s, 1)}


def main(argv=None) -> dict:
    args = parse(argv)
    import torch

    import plumetrace  # noqa: F401  registers the env
    from plumetrace.evaluation import evaluate_policy, make_suite, make_suite_policy, run_suite, summarize
    from plumetrace.reports.tables import machine
    from plumetrace.scenarios import default_dataset, load

    torch.set_num_threads(args.threads)
    dataset = default_dataset() if args.dataset is None else load(args.dataset)
    joint = args.algo == "dqn"  # DQN needs one Discrete action

    venv = core_vec_env(dataset, args.envs, args.agents, args.train_max_steps, seed=0, joint=joint)
    model = make_model(args.algo, venv)
    start = time.perf_counter()
    model.learn(total_timesteps=args.timesteps, callback=Budget(args.seconds))
    train_wall = time.perf_counter() - start

    label = "default" if args.dataset is None else args.dataset
    suite = make_suite(
        dataset,
        n_episodes=args.episodes,
        n_agents=args.agents,
        max_steps=args.max_steps,
        seed=args.suite_seed,
        dataset_label=label,
    )
    scores = {}
    for mode, deterministic in (("deterministic", True), ("sampled", False)):
        torch.manual_seed(0)
        scores[f"{args.algo}-{mode}"] = evaluate_policy(
            model, suite, dataset, observation=OPTIONS, deterministic=deterministic
        )
    check = replay_check(model, suite, dataset, min(args.check_episodes, args.episodes), args.eval_envs)
    unseen = generalisation_scores(model, args) if args.generalise else {}
    scores["random"] = summarize(run_suite(make_suite_policy("random", suite, dataset), suite, dataset, progress=False))
    record = {
        "benchmark": "sb3_learner",
        "algo": args.algo,
        "features": dict(OPTIONS),
        "train": {
            "env_steps": int(model.num_timesteps),
            "wall_s": round(train_wall, 1),
            "budget_s": args.seconds,
            "envs": args.envs,
            "max_steps": args.train_max_steps,
            "split": "train",
            "seed": 0,
            "torch_threads": args.threads,
        },
        "suite": {
            "fingerprint": suite.fingerprint(),
            "episodes": args.episodes,
            "max_steps": args.max_steps,
            "seed": args.suite_seed,
            "split": "test",
            "agents": args.agents,
        },
        "machine": machine(),
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "results": {name: {k: m[k] for k in (*KEYS, "eval/wall_s")} for name, m in scores.items()},
        "replay_check": check,
        "generalisation": unseen,
    }
    print(table(record))
    if args.out != "-":
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(record, indent=2) + "\n")
    return record


def generalisation_scores(model, args) -> dict:
    """The sampled policy and the random walk on maps of other seeds and with the wind turned
    (generalisation.py's suites; training saw the paper dataset's training maps, wind 0)."""
    import torch
    from generalisation import SUITES, dataset_of

    from plumetrace.evaluation import evaluate_policy, make_suite, make_suite_policy, run_suite, summarize

    scores = {}
    for name in (s for s in SUITES if s not in ("test", "test-seed1")):
        dataset = dataset_of(name)
        suite = make_suite(dataset, n_episodes=args.generalise, n_agents=args.agents, max_steps=args.max_steps, seed=0)
        torch.manual_seed(0)
        sampled = evaluate_policy(model, suite, dataset, observation=OPTIONS, deterministic=False)
        walk = summarize(run_suite(make_suite_policy("random", suite, dataset), suite, dataset, progress=False))
        scores[name] = {"fingerprint": suite.fingerprint(), f"{args.algo}-sampled": sampled, "random": walk}
        scores[name] = {k: v if k == "fingerprint" else {m: v[m] for m in KEYS} for k, v in scores[name].items()}
    return scores


def table(record: dict) -> str:
    train, suite = record["train"], record["suite"]
    check = record["replay_check"]
    lines = [
        f"{record['algo']}: {train['env_steps']:,} env steps in {train['wall_s']} s; suite {suite['fingerprint']} "
        f"({suite['episodes']} episodes, seed {suite['seed']}, cap {suite['max_steps']}); {record['machine']}",
        "| policy | success (95% CI) | steps, all episodes | sources found |",
        "|---|---:|---:|---:|",
    ]
    for name, m in record["results"].items():
        rate, low, high = (100 * m[k] for k in KEYS[:3])
        steps, found = m["eval/steps_mean"], m["eval/found_mean"]
        lines.append(f"| {name} | {rate:.1f}% [{low:.1f}, {high:.1f}] | {steps:.1f} | {found:.2f} |")
    lines.append(f"replay check: {check['identical']} of {check['episodes']} episodes identical")
    for name, scores in record.get("generalisation", {}).items():
        shown = ", ".join(
            f"{policy} {100 * m[KEYS[0]]:.1f}% [{100 * m[KEYS[1]]:.1f}, {100 * m[KEYS[2]]:.1f}]"
            for policy, m in scores.items()
            if policy != "fingerprint"
        )
        lines.append(f"{name} (suite {scores['fingerprint']}): {shown}")
    return "\n".join(lines)


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
