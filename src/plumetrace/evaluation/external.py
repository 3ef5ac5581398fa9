"""Scoring any policy on a suite: a callable obs -> action, or an SB3-style model with ``.predict``.

    from plumetrace.evaluation import evaluate_policy, load_suite
    metrics = evaluate_policy(model, load_suite("suite.json"))      # SB3 PPO, DQN, RecurrentPPO...
    metrics = evaluate_policy(lambda obs: [0, 2], "suite.json")      # any function
    metrics["eval/success_rate"]

The policy plays the suite's exact episodes (maps, start cells, noise) through the same runner
as ``plumetrace evaluate`` and gets the same metrics (``evaluation.metrics.summarize``).

What the policy sees (``observation``): ``"raw"``, the env's joint observation (what
``gym.make("plumetrace/PlumeTrace-v0")`` gives); ``"features"``, what
``plumetrace.wrappers.FeatureObservation`` gives (``"features+delta"`` with its delta option);
``"auto"`` (default) takes the shape of an SB3 model's ``observation_space`` to tell which, and
``"raw"`` for a plain callable. What it returns: per-drone moves (N integers, the
MultiDiscrete form) or one joint action in 0..6**N-1 (``action_mode="joint"``), told apart by
shape. Floats and values out of range are refused.

A callable is called once per observation (one episode's row), unless ``batched=True``: then it
gets the whole (E, obs_size) batch and returns (E, N) or (E,). An SB3 model always gets the batch,
with its recurrent state and ``episode_start`` (so RecurrentPPO works), ``deterministic`` as given,
and, when its ``predict`` takes ``action_masks`` (sb3-contrib's MaskablePPO), the moves that stay
on the grid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plumetrace.envs.core import N_ACTIONS, OBS_PER_AGENT
from plumetrace.envs.features import FeatureSpec, action_masks
from plumetrace.errors import check
from plumetrace.policies.base import TaskInfo

OBSERVATIONS = ("auto", "raw", "features", "features+delta")


class ExternalPolicy:
    """A callable or an SB3-style model as a batched plumetrace Policy (see the module)."""

    def __init__(
        self, policy, task: TaskInfo, observation: str = "auto", batched: bool = False, deterministic: bool = True
    ):
        check(observation in OBSERVATIONS, f"observation {observation!r} is not one of {', '.join(OBSERVATIONS)}")
        self.model = hasattr(policy, "predict") and callable(policy.predict)
        check(
            self.model or callable(policy),
            f"policy {policy!r} ({type(policy).__name__}) is neither callable nor has a .predict method",
        )
        self.policy = policy
        self.task = task
        self.batched = bool(batched) or self.model
        self.deterministic = bool(deterministic)
        self.n_agents = task.n_agents
        extra = 2 * task.n_agents if task.faults else 0  # alive flags and message ages
        self.raw_size = task.n_agents * OBS_PER_AGENT + extra + int(task.observe_found_count)
        found = task.observe_found_count  # the wrappers' features of each featured observation
        self._specs = {
            "features": FeatureSpec(found_count=found),
            "features+delta": FeatureSpec(found_count=found, delta=True),
        }
        if observation == "auto":
            observation = self._detect() if self.model else "raw"
        self.observation = observation
        self._takes_masks = False
        if self.model:
            import inspect

            try:
                self._takes_masks = "action_masks" in inspect.signature(policy.predict).parameters
            except (TypeError, ValueError):
                pass
        space = getattr(policy, "action_space", None)
        self._joint = getattr(space, "n", None) == N_ACTIONS**self.n_agents and self.n_agents > 1

    def _masks(self, observation) -> np.ndarray:
        """Per row the legal actions of the model's action space, flattened: (E, 6N) or (E, 6**N)."""
        from plumetrace.envs.gym_env import joint_mask

        per_drone = action_masks(np.asarray(observation), self.n_agents, self.task.grid_shape)  # (E, N, 6)
        if self._joint:
            return np.stack([joint_mask(m) for m in per_drone])
        return per_drone.reshape(len(per_drone), -1)

    def _detect(self) -> str:
        space = getattr(self.policy, "observation_space", None)
        shape = getattr(space, "shape", None)
        if shape is None:
            return "raw"
        plain, delta = (self._specs[name].size(self.n_agents) for name in ("features", "features+delta"))
        sizes = {(self.raw_size,): "raw", (plain,): "features", (delta,): "features+delta"}
        check(
            tuple(shape) in sizes,
            f"the model's observation space has shape {tuple(shape)}; this suite's raw observation has "
            f"{self.raw_size} values and its features {plain} (or {delta} with delta)",
        )
        return sizes[tuple(shape)]

    # ------------------------------------------------------------------ the Policy protocol

    def initial_state(self, n_envs: int) -> dict:
        return {"previous": None, "state": None}

    def select_rows(self, memory: dict, rows: np.ndarray) -> dict:
        previous = None if memory["previous"] is None else memory["previous"][rows]
        state = memory["state"]
        if state is not None:  # SB3 recurrent state: arrays (layers, E, hidden)
            state = tuple(s[:, rows] for s in state) if isinstance(state, tuple) else state[:, rows]
        return {"previous": previous, "state": state}

    def act(self, observation, memory, episode_start, env_state=None):
        obs = self._observe(observation, memory, episode_start)
        if self.model:
            extra = {}
            if self._takes_masks:  # sb3-contrib's MaskablePPO: the moves that stay on the grid
                extra["action_masks"] = self._masks(observation)
            actions, state = self.policy.predict(
                obs,
                state=memory["state"],
                episode_start=np.asarray(episode_start),
                deterministic=self.deterministic,
                **extra,
            )
            memory = {**memory, "state": state}
        elif self.batched:
            actions = self.policy(obs)
        else:
            actions = [self.policy(row) for row in obs]
        return self._moves(actions, len(obs)), memory

    def _observe(self, observation, memory, episode_start):
        if self.observation == "raw":
            return observation
        spec = self._specs[self.observation]
        raw = np.asarray(observation, dtype=np.float64)
        previous, memory["previous"] = memory["previous"], (raw if spec.delta else None)
        first = np.asarray(episode_start) if spec.delta else None
        return spec.scale_raw(raw, self.n_agents, self.task.grid_shape, self.task.n_sources, previous, first)

    def _moves(self, actions, n_rows: int) -> np.ndarray:
        """(E, N) int64 moves from (E, N) moves or (E,) joint actions."""
        n = self.n_agents
        a = np.asarray(actions)
        check(
            a.dtype.kind in "iu",
            f"the policy returned {a.dtype} actions ({a.reshape(-1)[:4].tolist()}...); actions must be integers",
        )
        if a.shape == (n_rows, n):
            moves = a.reshape(n_rows, n)
            check(
                bool(np.all((moves >= 0) & (moves < N_ACTIONS))),
                f"the policy returned moves {moves.reshape(-1)[:8].tolist()}...; each must be in 0..{N_ACTIONS - 1}",
            )
            return moves.astype(np.int64)
        check(
            a.reshape(-1).shape == (n_rows,),
            f"the policy returned actions of shape {a.shape}; allowed: ({n_rows}, {n}) moves or ({n_rows},) "
            f"joint actions",
        )
        joint = a.reshape(-1).astype(np.int64)
        check(
            bool(np.all((joint >= 0) & (joint < N_ACTIONS**n))),
            f"the policy returned joint actions {joint[:4].tolist()}...; each must be in 0..{N_ACTIONS**n - 1}",
        )
        return (joint[:, None] // N_ACTIONS ** np.arange(n)[None, :]) % N_ACTIONS


def evaluate_policy(
    policy,
    suite,
    dataset=None,
    *,
    observation: str = "auto",
    batched: bool = False,
    deterministic: bool = True,
    name: str = "policy",
    batch_size: int | None = None,
    progress: bool = False,
    return_results: bool = False,
):
    """The KPIs of ``policy`` on ``suite`` (a Suite or a suite file), as ``plumetrace evaluate``
    reports them; see the module docstring. ``dataset``: the suite's map dataset (a MapDataset or
    a file; default: the one the suite names). With ``return_results`` also the per-episode
    EpisodeResults: ``(metrics, results)``."""
    from plumetrace.evaluation.metrics import summarize
    from plumetrace.evaluation.runner import DEFAULT_BATCH, run_suite, suite_task
    from plumetrace.evaluation.suite import Suite, load_suite
    from plumetrace.scenarios.dataset import MapDataset, default_dataset, load

    if isinstance(suite, (str, Path)):
        suite = load_suite(suite)
    check(isinstance(suite, Suite), f"suite {suite!r} must be a Suite or a suite file")
    if dataset is None:
        dataset = default_dataset() if suite.dataset_label == "default" else load(suite.dataset_label)
    elif isinstance(dataset, (str, Path)):
        dataset = load(dataset)
    check(isinstance(dataset, MapDataset), f"dataset {dataset!r} must be a MapDataset or a dataset file")
    adapter = ExternalPolicy(
        policy, suite_task(suite, dataset), observation=observation, batched=batched, deterministic=deterministic
    )
    results = run_suite(adapter, suite, dataset, batch_size=batch_size or DEFAULT_BATCH, progress=progress, name=name)
    metrics = summarize(results)
    return (metrics, results) if return_results else metrics
