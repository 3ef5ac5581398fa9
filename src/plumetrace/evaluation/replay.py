"""Suite replay: a Gymnasium env that plays a suite's exact episodes, in order, for your own wrappers.

    from plumetrace.evaluation.replay import SuiteReplayEnv
    env = SuiteReplayEnv("suite.json")            # or a Suite; dataset= as for evaluate_policy
    env = FrameStackObservation(FeatureObservation(env), 4)   # any wrapper stack you trained with
    obs, info = env.reset()                       # episode 0 of the suite, then 1, 2, ...
    ...
    env.unwrapped.episode_results()               # EpisodeResults, as run_suite gives them

Each ``reset()`` starts the suite's next episode: its map, start cells, noise level and fault
draws; every reading and radio dropout is keyed by the episode's suite seed and the step, exactly
as in the runner (``evaluation.noise``), and the episode is truncated at the suite's cap. The
episode is stepped by the runner's own batch code at one row, so a deterministic policy scores
the same here as through ``run_suite`` / ``evaluate_policy``, episode for episode (tested).
After the last episode, ``reset()`` starts the suite over (so autoresetting vector wrappers such
as SB3's ``DummyVecEnv`` keep working); only each episode's first play is recorded.
``reset(options={"episode": i})`` jumps to episode i; ``seed`` is accepted and changes nothing
(the suite fixes every draw).

``SuiteReplayVectorEnv(suite, num_envs)`` plays the same episodes on ``num_envs`` rows of a
Gymnasium ``VectorEnv`` (next-step autoreset): the rows take the suite's episodes in turn as they
finish, so every episode is played once, whatever the row; its ``episode_results()`` too equals
the runner's for a deterministic policy.

``evaluate_policy(policy, suite, env_fn=...)`` (evaluation.external) scores a policy through such
a wrapped replay env.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from plumetrace.envs.gym_env import ACTION_MODES, action_moves, action_space, joint_mask, observation_space
from plumetrace.errors import check
from plumetrace.evaluation.runner import OUTCOMES, EpisodeResults, _Batch, suite_core, suite_results
from plumetrace.evaluation.suite import Suite, load_suite

__all__ = ["SuiteReplayEnv", "SuiteReplayVectorEnv", "resolve_suite"]


def resolve_suite(suite, dataset=None):
    """(Suite, MapDataset) from a Suite or suite file and a MapDataset, a dataset file or None
    (the dataset the suite names)."""
    from plumetrace.scenarios.dataset import MapDataset, default_dataset, load

    if isinstance(suite, (str, Path)):
        suite = load_suite(suite)
    check(isinstance(suite, Suite), f"suite {suite!r} must be a Suite or a suite file")
    if dataset is None:
        dataset = default_dataset() if suite.dataset_label == "default" else load(suite.dataset_label)
    elif isinstance(dataset, (str, Path)):
        dataset = load(dataset)
    check(isinstance(dataset, MapDataset), f"dataset {dataset!r} must be a MapDataset or a dataset file")
    suite.check_dataset(dataset)
    return suite, dataset


class _Given:
    """The runner's batch asks a policy for its actions: this one answers with the actions given."""

    actions = None

    def initial_state(self, n):
        return None

    def act(self, observation, memory, episode_start, env_state=None):
        return self.actions, memory


class _Record:
    """The suite's per-episode outcomes as the replayed episodes end (first play of each only)."""

    def __init__(self, suite: Suite, dataset):
        self.suite, self.dataset = suite, dataset
        n = suite.n_episodes
        self.outcomes = {key: np.zeros(n, dtype=dtype) for key, dtype, _ in OUTCOMES}
        self.outcomes["visited_share"] = np.zeros(n)
        self.recorded = np.zeros(n, dtype=bool)
        self.next = 0  # the episode the next reset starts (modulo n)

    def take(self) -> int:
        index = self.next % self.suite.n_episodes
        self.next += 1
        return index

    def store(self, index: int, batch) -> None:
        if self.recorded[index]:
            return
        for key in self.outcomes:
            if key == "visited_share":
                self.outcomes[key][index] = batch.visited[0].sum() / batch.visited.shape[1]
            else:
                self.outcomes[key][index] = batch.results[key][0]
        self.recorded[index] = True

    def results(self, name: str, layout: dict) -> EpisodeResults:
        missing = np.flatnonzero(~self.recorded)
        check(
            len(missing) == 0,
            f"{len(missing)} of the suite's {self.suite.n_episodes} episodes were not played to their end "
            f"(first: episode {missing[:1].tolist()}); play each until terminated or truncated",
        )
        outcomes = {key: value.copy() for key, value in self.outcomes.items()}
        return suite_results(name, self.suite, self.dataset, outcomes, 0.0, layout)


class _Episode:
    """One suite episode in play, stepped by the runner's batch code at one row."""

    def __init__(self, core, suite: Suite, index: int):
        self.given = _Given()
        self.batch = _Batch(self.given, core, suite, np.array([index]), None)
        self.index, self.t, self.done = index, 0, False
        self.dropout = suite.faults.dropout_probability

    def observation(self) -> np.ndarray:
        return self.batch.core.observation(self.batch.state)[0]

    def step(self, moves) -> tuple[float, bool, bool]:
        self.given.actions = np.asarray(moves, dtype=np.int64).reshape(1, -1)
        reward, terminated, truncated, flying = self.batch.step(self.given, self.t, self.dropout)
        self.batch.record(self.t, reward, terminated, truncated, flying)
        self.t += 1
        self.done = bool(terminated[0] or truncated[0])
        return float(reward[0]), bool(terminated[0]), bool(truncated[0])

    def info(self) -> dict:
        state = self.batch.state
        info = {
            "episode": self.index,
            "found": int(state.found[0].sum()),
            "steps": int(state.steps[0]),
            "map_id": int(state.map_index[0]),
        }
        if state.alive is not None:
            info.update(alive=state.alive[0].copy(), moves=state.moves[0].copy(), collisions=int(state.collisions[0]))
        return info

    def action_mask(self) -> np.ndarray:
        return self.batch.core.action_mask(self.batch.state)[0]


class SuiteReplayEnv(gym.Env):
    """The suite's episodes, in order, one per ``reset()`` (see the module docstring).

    Spaces as ``PlumeTraceEnv``'s for the suite's task (``action_mode`` "multi" or "joint");
    ``core`` is the suite's core (every map of the dataset), so the plumetrace wrappers
    (``FeatureObservation``) work on it. Info: ``episode`` (index in the suite), ``found``,
    ``steps``, ``map_id`` (and with faults ``alive``, ``moves``, ``collisions``)."""

    metadata = {"render_modes": []}

    def __init__(self, suite, dataset=None, action_mode: str = "multi", _record: _Record | None = None):
        check(action_mode in ACTION_MODES, f"action_mode {action_mode!r} is not one of {', '.join(ACTION_MODES)}")
        self.suite, self.dataset = resolve_suite(suite, dataset)
        self.core = suite_core(self.suite, self.dataset)
        self.n_agents = self.core.n_agents
        self.action_mode = action_mode
        self.action_space = action_space(self.n_agents, action_mode)
        self.observation_space = observation_space(self.core)
        self.record = _record if _record is not None else _Record(self.suite, self.dataset)
        self.episode: _Episode | None = None
        # the suite's cap as the spec's, which wrappers such as TimeAwareObservation read
        self.spec = gym.envs.registration.EnvSpec("plumetrace/SuiteReplay", max_episode_steps=self.suite.max_steps)

    @property
    def n_episodes(self) -> int:
        return self.suite.n_episodes

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        index = None
        if options is not None:
            check(isinstance(options, dict), f"options {options!r} must be a dict (or None)")
            index = options.get("episode")
        if index is None:
            index = self.record.take()
        check(
            isinstance(index, (int, np.integer)) and 0 <= index < self.n_episodes,
            f"episode {index!r} must be an integer in 0..{self.n_episodes - 1}",
        )
        self.episode = _Episode(self.core, self.suite, int(index))
        return self.episode.observation(), self.episode.info()

    def step(self, action):
        episode = self.episode
        check(episode is not None, "call reset() before step()")
        check(not episode.done, "the episode has ended (terminated or truncated); call reset() before step()")
        reward, terminated, truncated = episode.step(action_moves(action, self.n_agents, self.action_mode))
        if episode.done:
            self.record.store(episode.index, episode.batch)
        return episode.observation(), reward, terminated, truncated, episode.info()

    def action_masks(self) -> np.ndarray:
        """The moves that stay on the grid: (N, 6) bool, or (6**N,) in joint mode (MaskablePPO)."""
        check(self.episode is not None, "call reset() before action_masks()")
        per_drone = self.episode.action_mask()
        return joint_mask(per_drone) if self.action_mode == "joint" else per_drone

    @property
    def complete(self) -> bool:
        """Whether every episode of the suite has been played to its end."""
        return bool(self.record.recorded.all())

    def episode_results(self, name: str = "policy") -> EpisodeResults:
        """The per-episode outcomes, as ``run_suite`` gives them; refused until every episode has
        been played to its end."""
        return self.record.results(name, {"batch_size": 1, "workers": 1, "keyed_policy_draws": False, "replay": True})


class SuiteReplayVectorEnv(gym.vector.VectorEnv):
    """The suite's episodes on ``num_envs`` rows (see the module docstring): observations
    (num_envs, obs_size), actions (num_envs, N) or, joint, (num_envs,); next-step autoreset (the
    step after an episode ends returns the next episode's first observation, reward 0, both
    flags False, and ignores that row's action)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, suite, num_envs: int = 1, dataset=None, action_mode: str = "multi"):
        check(
            isinstance(num_envs, (int, np.integer)) and num_envs >= 1, f"num_envs {num_envs!r} must be an integer >= 1"
        )
        first = SuiteReplayEnv(suite, dataset, action_mode)
        self.envs = [first] + [
            SuiteReplayEnv(first.suite, first.dataset, action_mode, _record=first.record) for _ in range(num_envs - 1)
        ]
        self.core = first.core
        self.n_agents, self.action_mode, self.suite = first.n_agents, action_mode, first.suite
        self.num_envs = int(num_envs)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._ended = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        out = [env.reset(seed=None, options=None) for env in self.envs]
        self._ended[:] = False
        return np.stack([o for o, _ in out]), self._infos([i for _, i in out])

    def step(self, actions):
        obs, infos = [], []
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        for r, env in enumerate(self.envs):
            if self._ended[r]:
                o, i = env.reset()
            else:
                o, rewards[r], terminated[r], truncated[r], i = env.step(actions[r])
            obs.append(o)
            infos.append(i)
        self._ended = terminated | truncated
        return np.stack(obs), rewards, terminated, truncated, self._infos(infos)

    def _infos(self, infos: list[dict]) -> dict:
        out = {}
        for key in infos[0]:
            out[key] = np.array([i[key] for i in infos])
            out[f"_{key}"] = np.ones(self.num_envs, dtype=bool)
        return out

    def action_masks(self) -> np.ndarray:
        return np.stack([env.action_masks() for env in self.envs])

    @property
    def complete(self) -> bool:
        return self.envs[0].complete

    def episode_results(self, name: str = "policy") -> EpisodeResults:
        layout = {"batch_size": self.num_envs, "workers": 1, "keyed_policy_draws": False, "replay": True}
        return self.envs[0].record.results(name, layout)
