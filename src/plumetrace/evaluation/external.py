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
``"raw"`` for a plain callable; a dict of FeatureObservation's options (``{"visits": True,
"wind_frame": True, "previous_action": True}``) gives what ``FeatureObservation(env, **options)``
gives, built batched by the wrapper's own ``LearnerFeatures`` (moves in the wind frame turned
back into the world's, masks into the frame). ``"auto"`` reads those options from the
FeatureObservation in an SB3 model's env when it has one. What it returns: per-drone moves (N integers, the
MultiDiscrete form) or one joint action in 0..6**N-1 (``action_mode="joint"``), told apart by
shape. Floats and values out of range are refused.

A callable is called once per observation (one episode's row), unless ``batched=True``: then it
gets the whole (E, obs_size) batch and returns (E, N) or (E,). An SB3 model always gets the batch,
with its recurrent state and ``episode_start`` (so RecurrentPPO works), ``deterministic`` as given,
and, when its ``predict`` takes ``action_masks`` (sb3-contrib's MaskablePPO), the moves that stay
on the grid.

A model trained behind other wrappers (``FrameStackObservation``, ``TimeAwareObservation``,
SB3's ``VecNormalize``, ...) scores through the same wrappers with ``env_fn``: ``env_fn(env)``
gets a ``SuiteReplayEnv`` (evaluation.replay: the suite's exact episodes, in order) and returns
the env the policy is to see — a Gymnasium wrapper stack around it, or an SB3 VecEnv of one env
built on it (``VecNormalize.load(stats, DummyVecEnv([lambda: FeatureObservation(env)]))``). The
scores are the replay env's own record of each episode, so they equal the runner's for the same
policy. Without ``env_fn``, a model whose env carries a wrapper this module cannot apply is
refused in one line naming it, rather than scored on the wrong observations.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from plumetrace.envs.core import N_ACTIONS, OBS_PER_AGENT
from plumetrace.envs.features import FeatureSpec, action_masks
from plumetrace.errors import PlumetraceError, check
from plumetrace.policies.base import TaskInfo

OBSERVATIONS = ("auto", "raw", "features", "features+delta")
FEATURE_OPTIONS = ("delta", "visits", "visit_reach", "visit_global", "wind_frame", "previous_action")
"""FeatureObservation's options, which ``observation`` may give as a dict (the learner's inputs)."""


class ExternalPolicy:
    """A callable or an SB3-style model as a batched plumetrace Policy (see the module)."""

    def __init__(
        self, policy, task: TaskInfo, observation: str = "auto", batched: bool = False, deterministic: bool = True
    ):
        options = observation_options(observation)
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
        if self.model:
            unapplied = unapplied_wrappers(policy)
            check(
                not unapplied,
                f"the model was trained behind {', '.join(unapplied)}, which evaluate_policy does not apply to the "
                "suite's observations; score it through the same wrappers with env_fn= (plumetrace.evaluation.replay)",
            )
        if observation == "auto" and self.model:
            options = trained_feature_options(policy)  # the FeatureObservation the model trained behind
        self.learner = None
        if options:  # the wrapper's learner options: its own LearnerFeatures, batched over the suite's rows
            observation = self._learner_features(options)
        elif observation == "auto":
            observation = self._detect() if self.model else "raw"
        self.observation = observation
        self._takes_masks = self.model and takes_masks(policy)
        space = getattr(policy, "action_space", None)
        self._joint = getattr(space, "n", None) == N_ACTIONS**self.n_agents and self.n_agents > 1

    def _masks(self, observation) -> np.ndarray:
        """Per row the legal actions of the model's action space, flattened: (E, 6N) or (E, 6**N)."""
        from plumetrace.envs.gym_env import joint_mask

        per_drone = action_masks(np.asarray(observation), self.n_agents, self.task.grid_shape)  # (E, N, 6)
        if self.learner is not None:  # the moves in the wind frame, as the wrapper gives them
            per_drone = self.learner.frame_masks(per_drone)
        if self._joint:
            return np.stack([joint_mask(m) for m in per_drone])
        return per_drone.reshape(len(per_drone), -1)

    def _learner_features(self, options: dict) -> str:
        """Build ``self.learner`` for FeatureObservation's ``options``; returns the observation's name."""
        from plumetrace.wrappers import LearnerFeatures

        task = self.task
        self.learner = LearnerFeatures(
            task.n_agents,
            task.grid_shape,
            task.n_sources,
            task.wind_direction,
            found_count=task.observe_found_count,
            **options,
        )
        name = f"FeatureObservation({', '.join(f'{k}={v!r}' for k, v in options.items())})"
        self._check_shape(self.learner.space().shape, name)
        return name

    def _check_shape(self, shape, what: str) -> None:
        space = getattr(self.policy, "observation_space", None) if self.model else None
        seen = getattr(space, "shape", None)
        check(
            seen is None or tuple(seen) == tuple(shape),
            f"the model's observation space has shape {tuple(seen or ())}; {what} gives {tuple(shape)}",
        )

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
            f"{self.raw_size} values and its features {plain} (or {delta} with delta); a model trained behind "
            "other wrappers (FrameStackObservation, TimeAwareObservation, ...) scores through them with env_fn=",
        )
        return sizes[tuple(shape)]

    # ------------------------------------------------------------------ the Policy protocol

    def initial_state(self, n_envs: int) -> dict:
        # previous: raw observations (delta); features, moves: LearnerFeatures' memory and the
        # policy's last moves in its frame (the learner options)
        return {"previous": None, "state": None, "features": None, "moves": None}

    def select_rows(self, memory: dict, rows: np.ndarray) -> dict:
        previous, moves, features = (memory[k] for k in ("previous", "moves", "features"))
        state = memory["state"]
        if state is not None:  # SB3 recurrent state: arrays (layers, E, hidden)
            state = tuple(s[:, rows] for s in state) if isinstance(state, tuple) else state[:, rows]
        return {
            "previous": None if previous is None else previous[rows],
            "state": state,
            "features": None if features is None else features.rows(rows),
            "moves": None if moves is None else moves[rows],
        }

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
            actions = one_shape([self.policy(row) for row in obs], self.n_agents)
        moves = self._moves(actions, len(obs))
        if self.learner is None:
            return moves, memory
        memory["moves"] = moves  # the policy's frame, as the wrapper's previous action
        return self.learner.frame.to_world(moves), memory

    def _observe(self, observation, memory, episode_start):
        if self.learner is not None:
            first = np.asarray(episode_start, dtype=bool)
            out, memory["features"] = self.learner(observation, first, memory["features"], memory["moves"])
            return out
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
        a = batch_array(actions, n_rows, n)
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


def observation_options(observation) -> dict | None:
    """FeatureObservation's options when ``observation`` is a dict of them (checked), else None
    (and ``observation`` must be one of OBSERVATIONS)."""
    if not isinstance(observation, dict):
        check(observation in OBSERVATIONS, f"observation {observation!r} is not one of {', '.join(OBSERVATIONS)}")
        return None
    odd = sorted(set(observation) - set(FEATURE_OPTIONS))
    check(not odd, f"observation options {odd} are not FeatureObservation's: {', '.join(FEATURE_OPTIONS)}")
    return dict(observation)


def takes_masks(policy) -> bool:
    """Whether a model's predict takes ``action_masks`` (sb3-contrib's MaskablePPO)."""
    import inspect

    try:
        return "action_masks" in inspect.signature(policy.predict).parameters
    except (TypeError, ValueError):
        return False


def one_shape(actions: list, n_agents: int) -> np.ndarray:
    """The per-observation answers of a callable as one array; answers of different shapes are
    refused with the first odd one (NumPy would only say 'inhomogeneous')."""
    shapes = []
    for i, action in enumerate(actions):
        try:
            shapes.append(np.shape(action))
        except ValueError:
            raise PlumetraceError(
                f"the policy returned a ragged action {action!r} for observation {i}; expected shape ({n_agents},) "
                "(moves) or () (a joint action)"
            ) from None
        if shapes[-1] != shapes[0]:
            raise PlumetraceError(
                f"the policy returned an action of shape {shapes[-1]} for observation {i} but {shapes[0]} for "
                f"observation 0; every action must have the same shape: ({n_agents},) moves or () a joint action"
            )
    return np.asarray(actions)


def batch_array(actions, n_rows: int, n_agents: int) -> np.ndarray:
    """A batched answer as an array; a ragged one is refused naming the shapes seen."""
    try:
        return np.asarray(actions)
    except ValueError:
        shapes = [np.shape(a) if not isinstance(a, (list, tuple)) else (len(a),) for a in actions]
        odd = next(s for s in shapes if s != shapes[0])
        raise PlumetraceError(
            f"the policy returned a batch of actions of different shapes ({shapes[0]} and {odd}); expected "
            f"({n_rows}, {n_agents}) moves or ({n_rows},) joint actions"
        ) from None


_PASSIVE_VEC = ("VecMonitor",)
_LEARNER_OPTIONS = (
    "visits",
    "visit_global",
    "wind_frame",
    "previous_action",
)  # FeatureObservation's, beyond delta  # SB3 VecEnv wrappers that leave observations and actions alone


def unapplied_wrappers(model) -> list[str]:
    """Names of the wrappers between an SB3-style model and its env that change what the model
    sees or does and that evaluate_policy (without env_fn) cannot apply: any VecEnv wrapper but
    VecMonitor (VecNormalize only when it normalises observations), and any Gymnasium
    observation or action wrapper, or wrapper that changes a space, but FeatureObservation.
    A model without an env (loaded from a file) shows none: nothing can be told."""
    from plumetrace.wrappers import FeatureObservation

    get_env = getattr(model, "get_env", None)
    venv = get_env() if callable(get_env) else None
    names = []
    while venv is not None and hasattr(venv, "venv"):
        name = type(venv).__name__
        if name not in _PASSIVE_VEC and not (hasattr(venv, "obs_rms") and not getattr(venv, "norm_obs", True)):
            names.append(name)
        venv = venv.venv
    envs = getattr(venv, "envs", None) or []
    env = envs[0] if envs else None

    while isinstance(env, gym.Wrapper):
        inner = env.env
        if isinstance(env, FeatureObservation):
            pass  # its features, options included, are built by ExternalPolicy (trained_feature_options)
        elif (
            isinstance(env, (gym.ObservationWrapper, gym.ActionWrapper))
            or env.observation_space != inner.observation_space
            or env.action_space != inner.action_space
        ):
            names.append(type(env).__name__)
        env = inner
    return names


def trained_feature_options(model) -> dict | None:
    """The options of the FeatureObservation in an SB3-style model's env (those that differ from
    the defaults), or None: no env, or no FeatureObservation in its first env."""
    from plumetrace.wrappers import FeatureObservation

    get_env = getattr(model, "get_env", None)
    venv = get_env() if callable(get_env) else None
    while venv is not None and hasattr(venv, "venv"):
        venv = venv.venv
    envs = getattr(venv, "envs", None) or []
    env = envs[0] if envs else None
    while isinstance(env, gym.Wrapper):
        if isinstance(env, FeatureObservation):
            defaults = {"visit_reach": 1}
            kwargs = getattr(env, "_saved_kwargs", {})
            return {k: v for k, v in kwargs.items() if k in FEATURE_OPTIONS and v != defaults.get(k, False)}
        env = env.env
    return None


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
    env_fn=None,
    action_mode: str | None = None,
    num_envs: int = 1,
):
    """The KPIs of ``policy`` on ``suite`` (a Suite or a suite file), as ``plumetrace evaluate``
    reports them; see the module docstring. ``dataset``: the suite's map dataset (a MapDataset or
    a file; default: the one the suite names). ``batch_size``: episodes per batch (an integer
    >= 1; None: the runner's default). With ``return_results`` also the per-episode
    EpisodeResults: ``(metrics, results)``.

    ``env_fn(env)``: score through your own wrappers around the suite's replay env (see the
    module); the policy then sees what the wrapped env gives, and ``action_mode`` ("multi" or
    "joint"; default: "joint" for a model whose action space is Discrete(6**N)) is the replay
    env's. With ``num_envs`` > 1, ``env_fn`` gets a ``SuiteReplayVectorEnv`` of that many rows
    and returns a Gymnasium VectorEnv around it (``FeatureObservationVector``, ...): the policy
    then gets a batch of observations a step (a callable only with ``batched=True``)."""
    from plumetrace.evaluation.metrics import summarize
    from plumetrace.evaluation.replay import resolve_suite
    from plumetrace.evaluation.runner import DEFAULT_BATCH, run_suite, suite_task

    check(
        batch_size is None
        or (isinstance(batch_size, (int, np.integer)) and not isinstance(batch_size, bool) and batch_size >= 1),
        f"batch_size {batch_size!r} must be an integer >= 1 (or None for the default {DEFAULT_BATCH})",
    )
    suite, dataset = resolve_suite(suite, dataset)
    if env_fn is not None:
        check(
            observation in ("auto", "raw"),
            f"observation {observation!r} does not apply with env_fn: the wrapped env gives the policy what it sees",
        )
        check(batch_size is None, "batch_size does not apply with env_fn: the replay env plays one episode at a time")
        from plumetrace.evaluation.wrapped import replay_score

        results = replay_score(policy, suite, dataset, env_fn, action_mode, batched, deterministic, name, num_envs)
    else:
        check(
            action_mode is None, "action_mode applies only with env_fn; evaluate_policy tells moves from joint actions"
        )
        check(num_envs == 1, f"num_envs {num_envs!r} applies only with env_fn (the runner batches the episodes)")
        adapter = ExternalPolicy(
            policy, suite_task(suite, dataset), observation=observation, batched=batched, deterministic=deterministic
        )
        results = run_suite(
            adapter, suite, dataset, batch_size=batch_size or DEFAULT_BATCH, progress=progress, name=name
        )
    metrics = summarize(results)
    return (metrics, results) if return_results else metrics
