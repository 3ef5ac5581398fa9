"""Gymnasium shell: the whole swarm as one ``gymnasium.Env`` over PlumeCore with n_envs = 1."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from plumetrace.envs import render as draw
from plumetrace.envs.build import shell_core
from plumetrace.envs.core import N_ACTIONS, OBS_PER_AGENT, PlumeCore
from plumetrace.errors import check

RENDER_MODES = ("rgb_array", "ansi")


def reading_bound(core: PlumeCore) -> float:
    """An upper bound on any reading: the largest concentration of the core's maps with the
    largest noise the sensor can draw (its normals stay below 6 in magnitude)."""
    sensor = core.config.sensor
    return float(core.field_max.max() * (1 + 6 * sensor.noise_high) + 6 * sensor.background_std)


def observation_space(core: PlumeCore) -> spaces.Box:
    """Joint observation Box: per agent (reading in 0..reading_bound, x, y, z in grid bounds),
    then optionally the number of sources found (0..M)."""
    n = core.n_agents
    low = np.zeros(core.config.obs_size)
    high = np.full(core.config.obs_size, reading_bound(core))
    per_agent = high[: n * OBS_PER_AGENT].reshape(n, OBS_PER_AGENT)
    per_agent[:, 1:] = core.grid_shape - 1
    if core.config.observe_found_count:
        high[-1] = core.n_sources
    return spaces.Box(low=low, high=high, dtype=np.float64)


def state_space(core: PlumeCore) -> spaces.Box:
    """Global state Box: positions (N*3), found mask (M), readings (N)."""
    n, m = core.n_agents, core.n_sources
    high = np.concatenate([np.tile(core.grid_shape - 1, n), np.ones(m),
                           np.full(n, reading_bound(core))]).astype(np.float64)
    return spaces.Box(low=np.zeros_like(high), high=high, dtype=np.float64)


def global_state(core: PlumeCore, state, row: int = 0) -> np.ndarray:
    """The global state vector of one episode row (see state_space)."""
    return np.concatenate([state.positions[row].reshape(-1).astype(np.float64),
                           state.found[row].astype(np.float64), state.readings[row]])


class PlumeTraceEnv(gym.Env):
    """Multi-source plume tracing with a drone swarm (the paper's task), one episode at a time.

    ## Description
    N drones move on a 3-D grid of cells over the superposed Gaussian plumes of M point sources
    and must visit every source cell. All task logic lives in :class:`PlumeCore`; this class only
    converts to and from Gymnasium's conventions.

    ## Action Space
    ``MultiDiscrete([6] * N)``: one move per drone, 0 Forward (+x), 1 Backward (-x), 2 Left (+y),
    3 Right (-y), 4 Up (+z), 5 Down (-z). A move that would leave the grid keeps the drone where
    it is. With ``action_mask_in_info=True`` the moves that stay on the grid are in
    ``info["action_mask"]`` ((N, 6) np.int8, 1 = legal: Gymnasium's mask convention, so a row
    can go to ``Discrete(6).sample(mask=...)``).

    ## Observation Space
    ``Box`` float64 of length 4N (+1): per drone its sensor reading (g/m^3, >= 0) and its cell
    (x, y, z) in 0..n-1 — the joint observation every drone receives over the mesh radio. With
    ``observe_found_count=True`` the number of sources found so far is appended. Raw values;
    scale them in a wrapper or network layer.

    ## Rewards
    One global reward per joint step: +10 for each source found for the first time in that step,
    otherwise -1 ("default"). "paper_literal" also pays 0 while a drone stands on an already
    found source (read literally from the paper; it makes parking on a found source better than
    searching, see docs/envs.md).

    ## Starting State
    A map drawn uniformly from the chosen maps, every drone on a uniformly drawn cell, the
    sensor's per-episode noise level k drawn. Starting on a source does not count as finding it.

    ## Episode End
    Terminated when every source has been found; truncated after ``max_steps`` joint steps.

    ## Arguments
    ``n_agents``, ``dataset`` (MapDataset or .npz path; default: the paper dataset),
    ``scenario`` (TOML/JSON file of your own sources), ``split``, ``map_ids``, ``sensor``
    ("paper", "ideal", "realistic" or a SensorConfig), ``max_steps``, ``reward_rule``,
    ``observe_found_count``, ``action_mask_in_info``, ``render_mode`` ("rgb_array" or "ansi").

    ## Info
    ``found`` (sources found so far), ``steps`` (joint steps taken), ``map_id`` (dataset id),
    and ``action_mask`` when asked for.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def __init__(self, n_agents: int = 2, dataset=None, split: str | None = None, map_ids=None,
                 sensor="paper", max_steps: int = 5000, reward_rule: str = "default",
                 observe_found_count: bool = False, action_mask_in_info: bool = False,
                 render_mode: str | None = None, scenario=None):
        self.core = shell_core(render_mode, RENDER_MODES, n_agents=n_agents, dataset=dataset, split=split,
                               map_ids=map_ids, sensor=sensor, max_steps=max_steps, reward_rule=reward_rule,
                               observe_found_count=observe_found_count, scenario=scenario)
        self.action_mask_in_info = bool(action_mask_in_info)
        self.render_mode = render_mode
        self.n_agents = self.core.n_agents
        self.action_space = spaces.MultiDiscrete(np.full(self.n_agents, N_ACTIONS, dtype=np.int64))
        self.observation_space = observation_space(self.core)
        self.state = None
        self._trail: list[np.ndarray] = []

    @property
    def map_id(self) -> int:
        """Dataset id of the current episode's map."""
        return int(self.core.map_ids[self.state.map_index[0]])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options`` may fix ``map_index`` (into the env's maps), ``starts``
        ((N, 3) cells) and ``noise_k``; the rest is drawn from ``self.np_random``."""
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"map_index", "starts", "noise_k"}
        check(not unknown, f"reset options {sorted(unknown)} are not known (map_index, starts, noise_k)")
        starts = options.get("starts")
        self.state = self.core.reset(
            1, self.np_random,
            map_index=None if options.get("map_index") is None else [options["map_index"]],
            starts=None if starts is None else np.asarray(starts)[None],
            noise_k=None if options.get("noise_k") is None else [options["noise_k"]])
        self._trail = [self.state.positions[0].copy()]
        return self._observation(), self._info()

    def step(self, action):
        check(self.state is not None, "call reset() before step()")
        action = np.asarray(action)
        check(action.size == self.n_agents, f"action {action.tolist()!r} must hold one move per drone ({self.n_agents})")
        actions = action.astype(np.int64).reshape(1, self.n_agents)
        reward, terminated, truncated = self.core.step(self.state, actions, self.np_random)
        self._trail.append(self.state.positions[0].copy())
        return (self._observation(), float(reward[0]), bool(terminated[0]), bool(truncated[0]),
                self._info())

    def _observation(self) -> np.ndarray:
        return self.core.observation(self.state)[0]

    def _info(self) -> dict:
        info = {"found": int(self.state.found[0].sum()), "steps": int(self.state.steps[0]),
                "map_id": self.map_id}
        if self.action_mask_in_info:
            info["action_mask"] = self.core.action_mask(self.state)[0].astype(np.int8)
        return info

    def render(self):
        if self.render_mode is None or self.state is None:
            return None
        field = self.core.fields[self.state.map_index[0]].reshape(tuple(self.core.grid_shape))
        cells = self.core.source_cells[self.state.map_index[0]]
        found = self.state.found[0]
        header = f"map {self.map_id}  step {int(self.state.steps[0])}  found {int(found.sum())}/{len(found)}"
        if self.render_mode == "ansi":
            return draw.ansi_view(field, cells, found, self.state.positions[0], header)
        return draw.scene_rgb(field, cells, found, np.stack(self._trail),
                              self.core.dataset.grid.cell_size, header)
