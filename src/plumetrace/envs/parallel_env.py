"""PettingZoo shell: the swarm as a ``ParallelEnv`` over PlumeCore with n_envs = 1.

Agents are "drone_0".."drone_{N-1}"; each takes a Discrete(6) move and receives the joint
observation (the paper's mesh radio) and the shared global reward. ``state()`` is the global
state: positions (N*3), found mask (M), readings (N) (with faults also the alive flags, N). The
found set is shared, so every drone terminates (or is truncated) in the same step and all are
removed from ``agents`` together. Dict-per-agent data exists only here, at the PettingZoo edge.

With ``faults`` (docs/faults.md): a drone that fails (or whose battery is empty) is terminated
in that step and leaves ``agents``; the others go on (all failed: the episode is over). Each
drone's observation is the swarm's joint picture with its own entry current (a drone knows its
own cell and reading; only teammates' messages drop out).

With ``task="declare"`` (the hidden count, docs/hidden-count.md) each drone's space is
Discrete(7): 6 DECLARE ends the episode for the whole swarm (any live drone may take it).

``max_cycles`` is PettingZoo's name for the step cap and an alias of ``max_steps``. Render modes
as PlumeTraceEnv: "rgb_array", "ansi" and "human" (the text grid printed to stdout at every
reset and step); ``render(mode)`` takes the optional mode RLlib's PettingZoo wrappers pass.
``observation_space`` and ``action_space`` of a name that is not one of ``possible_agents``
raise UnknownAgentError: a KeyError, as PettingZoo's own envs raise from their dict of spaces,
whose one-line message names the agent and the allowed ones. The
PettingZoo-style module with ``env()``, ``raw_env()`` and ``parallel_env()`` is
``plumetrace.envs.plumetrace_v0``.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from plumetrace.envs import render as draw
from plumetrace.envs.build import episode_options, shell_core
from plumetrace.envs.declare import DEFAULT_MISS_PENALTY
from plumetrace.envs.gym_env import (
    RENDER_MODES,
    _is_integer,
    check_render_mode,
    global_state,
    observation_space,
    state_space,
)
from plumetrace.errors import PlumetraceError, check


class UnknownAgentError(PlumetraceError, KeyError):
    """An agent name the env does not have: a KeyError (PettingZoo's envs look spaces up in a
    dict of agents) that reads as one line (a PlumetraceError)."""

    __str__ = BaseException.__str__  # KeyError's own would quote the message


class PlumeTraceParallelEnv(ParallelEnv):
    """Plume tracing for PettingZoo; takes the same keyword arguments as PlumeTraceEnv."""

    metadata = {"name": "plumetrace_v0", "render_modes": list(RENDER_MODES), "render_fps": 4, "is_parallelizable": True}

    def __init__(
        self,
        n_agents: int = 2,
        dataset=None,
        split: str | None = None,
        map_ids=None,
        sensor="paper",
        max_steps: int | None = None,
        reward_rule: str = "default",
        observe_found_count: bool = False,
        action_mask_in_info: bool = False,
        render_mode: str | None = None,
        scenario=None,
        max_cycles: int | None = None,
        faults=None,
        plume=None,
        task: str = "paper",
        miss_penalty: float = DEFAULT_MISS_PENALTY,
    ):
        check(
            max_steps is None or max_cycles is None or max_steps == max_cycles,
            f"max_steps {max_steps!r} and max_cycles {max_cycles!r} name the same cap; give one",
        )
        max_steps = max_cycles if max_cycles is not None else (5000 if max_steps is None else max_steps)
        self.core = shell_core(
            render_mode,
            RENDER_MODES,
            n_agents=n_agents,
            dataset=dataset,
            split=split,
            map_ids=map_ids,
            sensor=sensor,
            max_steps=max_steps,
            reward_rule=reward_rule,
            observe_found_count=observe_found_count,
            scenario=scenario,
            faults=faults,
            plume=plume,
            task=task,
            miss_penalty=miss_penalty,
        )
        self.action_mask_in_info = bool(action_mask_in_info)
        self.render_mode = render_mode
        self.possible_agents = [f"drone_{i}" for i in range(self.core.n_agents)]
        self.agents: list[str] = []
        self._observation_space = observation_space(self.core)
        self._action_spaces = {a: spaces.Discrete(self.core.n_actions) for a in self.possible_agents}
        self.state_space = state_space(self.core)
        self.np_random, _ = seeding.np_random(None)
        self.core_state = None
        self._seen = None

    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        self._check_agent(agent)
        return self._action_spaces[agent]

    def _check_agent(self, agent) -> None:
        if agent not in self._action_spaces:
            raise UnknownAgentError(f"agent {agent!r} is not one of {', '.join(self.possible_agents)}")

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``options`` as for PlumeTraceEnv.reset (map_index, starts, noise_k)."""
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        self.core_state = self.core.reset(1, self.np_random, **episode_options(options))
        self.agents = list(self.possible_agents)
        if self.render_mode == "rgb_array":  # the cells each drone has been on, for the frame
            self._seen = np.zeros((self.core.n_agents, self.core.n_cells), dtype=bool)
            self._seen[np.arange(self.core.n_agents), self.core.flat(self.core_state.positions[0])] = True
        if self.render_mode == "human":
            self.render()
        return self._observations(), self._infos()

    def _joint_action(self, actions) -> np.ndarray:
        """(1, N) int64 moves of a dict of live agent -> move; anything else is refused (the
        messages are built only then: this runs every step). A failed drone's action is ignored
        by the core; 0 stands in for it."""
        if not isinstance(actions, dict):
            raise PlumetraceError(f"actions {actions!r} must be a dict of agent -> move")
        if len(actions) != len(self.agents) or any(a not in actions for a in self.agents):
            missing = [a for a in self.agents if a not in actions]
            check(not missing, f"no action given for {missing}")
            unknown = sorted(str(a) for a in actions if a not in self.agents)
            check(not unknown, f"actions for {unknown} name no live agent (agents: {', '.join(self.agents)})")
        moves = {}
        for agent, move in actions.items():
            move = move.reshape(-1)[0] if isinstance(move, np.ndarray) and move.size == 1 else move
            if not (_is_integer(move) and 0 <= move < self.core.n_actions):
                raise PlumetraceError(f"action {move!r} of {agent} must be an integer in 0..{self.core.n_actions - 1}")
            moves[agent] = int(move)
        return np.array([[moves.get(a, 0) for a in self.possible_agents]], dtype=np.int64)

    def step(self, actions: dict):
        check(self.agents, "the episode is over (or reset() was never called); call reset()")
        joint = self._joint_action(actions)
        reward, terminated, truncated = self.core.step(self.core_state, joint, self.np_random)
        if self._seen is not None:
            self._seen[np.arange(self.core.n_agents), self.core.flat(self.core_state.positions[0])] = True
        agents = self.agents
        obs, infos = self._observations(), self._infos()
        rewards = {a: float(reward[0]) for a in agents}
        failed = self._failed()
        terminations = {a: bool(terminated[0]) or a in failed for a in agents}
        truncations = {a: bool(truncated[0]) and a not in failed for a in agents}
        if terminated[0] or truncated[0]:
            self.agents = []
        else:
            self.agents = [a for a in agents if a not in failed]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _failed(self) -> set[str]:
        """Agents whose drone has failed (faults only)."""
        alive = self.core_state.alive
        if alive is None:
            return set()
        return {a for a, up in zip(self.possible_agents, alive[0]) if not up}

    def state(self) -> np.ndarray:
        """Global state: positions (N*3), found mask (M), readings (N), float64."""
        check(self.core_state is not None, "call reset() before state()")
        return global_state(self.core, self.core_state)

    def _observations(self) -> dict:
        joint = self.core.observation(self.core_state)
        if not self.core.config.faults.enabled:
            return {a: joint[0].copy() for a in self.agents}
        return {
            a: self.core.own_view(self.core_state, joint, i)[0]
            for i, a in enumerate(self.possible_agents)
            if a in self.agents
        }

    def _infos(self) -> dict:
        s = self.core_state
        info = {
            "found": int(self.core.found_count(s)[0]),
            "steps": int(s.steps[0]),
            "map_id": int(self.core.map_ids[s.map_index[0]]),
        }
        if self.core.faulty:
            info["collisions"] = int(s.collisions[0])
        if self.core.moving:  # the anemometer: the wandering wind's heading, degrees from +x
            info["wind_heading"] = float(self.core.wind_heading(s)[0])
        # np.int8, 1 = legal: the mask convention of Gymnasium's Discrete.sample and PettingZoo's tests
        mask = self.core.action_mask(self.core_state)[0].astype(np.int8) if self.action_mask_in_info else None
        per_agent = {}
        for i, a in enumerate(self.possible_agents):
            if a in self.agents:
                extra = {"action_mask": mask[i].copy()} if mask is not None else {}
                if self.core.faulty:
                    extra.update(alive=bool(s.alive[0, i]), moves=int(s.moves[0, i]))
                per_agent[a] = dict(info, **extra)
        return per_agent

    def render(self, mode: str | None = None):
        check_render_mode(mode, self.render_mode)
        if self.render_mode is None or self.core_state is None:
            return None
        s = self.core_state
        field = self.core.fields[s.map_index[0]].reshape(tuple(self.core.grid_shape))
        cells = self.core.source_cells[s.map_index[0]]
        header = f"step {int(s.steps[0])}  found {int(s.found[0].sum())}/{len(s.found[0])}"
        if self.render_mode in ("ansi", "human"):
            text = draw.ansi_view(field, cells, s.found[0], s.positions[0], header)
            if self.render_mode == "ansi":
                return text
            print(text, end="")
            return None
        return draw.frame_rgb(
            field,
            cells,
            s.found[0],
            s.positions[0],
            self._seen,
            wind_direction=self.core.dataset.config.wind_direction,
            readings=s.readings[0],
            alive=None if s.alive is None else s.alive[0],
            step=int(s.steps[0]),
            label=f"MAP {int(self.core.map_ids[s.map_index[0]])}",
        )

    def close(self) -> None:
        pass


def parallel_env(**kwargs) -> PlumeTraceParallelEnv:
    """PettingZoo-style constructor."""
    return PlumeTraceParallelEnv(**kwargs)
