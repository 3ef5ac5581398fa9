"""The coverage baseline: a boustrophedon sweep of the whole grid, shared among the drones."""

from __future__ import annotations

import numpy as np

from plumetrace.policies.base import TaskInfo, fault_view, split_observation
from plumetrace.policies.classical.common import Frame, Selectable, reckon, stretches, toward


class Lawnmower(Selectable):
    """Boustrophedon sweep of the whole grid, split into N equal consecutive stretches, one per
    agent; an agent first flies to the start of its stretch, then follows it (and starts over
    when done). Ignores the readings: the coverage baseline."""

    def __init__(self, task: TaskInfo, rng: np.random.Generator):
        self.task = task
        self.frame = Frame(task)
        order = self.frame.sweep_order()
        n = task.n_agents
        self.path = stretches(order, n)  # (N, C)
        if task.faults:  # team_paths[k, r]: survivor r's stretch of a sweep split among k drones
            self.team_paths = np.zeros((n + 1, n, len(order)), dtype=np.int64)
            for k in range(1, n + 1):
                self.team_paths[k, :k] = stretches(order, k)

    def initial_state(self, n_envs: int):
        if self.task.faults:
            n = self.task.n_agents
            return {
                "pointer": np.zeros((n_envs, n), dtype=np.int64),
                "team": np.full(n_envs, n, dtype=np.int64),
                "guess": np.zeros((n_envs, n, 3), dtype=np.int64),
                "last": np.zeros((n_envs, n), dtype=np.int64),
            }
        return np.zeros((n_envs, self.task.n_agents), dtype=np.int64)

    def act(self, observation, state, episode_start, env_state=None):
        if self.task.faults:
            return self._act_with_faults(observation, state, episode_start), state
        _, pos = split_observation(observation, self.task.n_agents)
        state[episode_start] = 0
        flat = self.frame.flat(pos)
        agents = np.arange(self.task.n_agents)
        target = self.path[agents, state % self.path.shape[1]]
        state += flat == target  # reached: next cell of the stretch
        target = self.path[agents, state % self.path.shape[1]]
        return toward(self.frame.coords[target] - pos), state

    def _act_with_faults(self, observation, state: dict, episode_start) -> np.ndarray:
        """The sweep split among the live drones; when one fails, the survivors start over on
        their new, longer stretches. A drone out of contact is steered by dead reckoning."""
        _, pos = split_observation(observation, self.task.n_agents)
        alive, current = fault_view(observation, self.task.n_agents)
        pos = reckon(pos, current | ~alive | episode_start[:, None], state["guess"], state["last"], self.frame.shape)
        pointer = state["pointer"]
        pointer[episode_start] = 0
        team = alive.sum(axis=1)
        pointer[team != state["team"]] = 0
        state["team"] = team
        rank = np.maximum(np.cumsum(alive, axis=1) - 1, 0)
        k = np.maximum(team, 1)[:, None]
        length = self.team_paths.shape[2]
        flat = self.frame.flat(pos)
        target = self.team_paths[k, rank, pointer % length]
        pointer += flat == target
        target = self.team_paths[k, rank, pointer % length]
        actions = toward(self.frame.coords[target] - pos)
        state["guess"], state["last"] = pos, actions
        return actions
