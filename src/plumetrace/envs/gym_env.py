"""Gymnasium shell: the whole swarm as one ``gymnasium.Env`` over PlumeCore with n_envs = 1."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from plumetrace.envs import render as draw
from plumetrace.envs.build import episode_options, shell_core
from plumetrace.envs.core import N_ACTIONS, OBS_PER_AGENT, PlumeCore
from plumetrace.envs.declare import DEFAULT_MISS_PENALTY
from plumetrace.envs.faults import FAILED_READING
from plumetrace.envs.single import SingleEpisode
from plumetrace.errors import PlumetraceError, check

RENDER_MODES = ("rgb_array", "ansi", "human")
ACTION_MODES = ("multi", "joint")
MAX_JOINT_ACTIONS = 6**8


def reading_bound(core: PlumeCore) -> float:
    """An upper bound on any reading: the largest concentration of the core's maps with the
    largest noise the sensor can draw (its normals stay below 6 in magnitude)."""
    sensor = core.config.sensor
    return float(core.field_max.max() * (1 + 6 * sensor.noise_high) + 6 * sensor.background_std)


def action_space(n_agents: int, action_mode: str, n_actions: int = N_ACTIONS) -> spaces.Space:
    """One env's action space: MultiDiscrete([A] * N) ("multi") or Discrete(A**N) ("joint"), A = 6
    moves (7 with DECLARE in the declare task); one drone acts with Discrete(A) in either mode
    (what single-agent learners take; both forms of its move, 3 and [3], are accepted)."""
    if action_mode == "joint":
        check(
            n_actions**n_agents <= MAX_JOINT_ACTIONS,
            f"action_mode 'joint' with n_agents {n_agents} has {n_actions}**{n_agents} actions; "
            f"at most {MAX_JOINT_ACTIONS} are allowed",
        )
        return spaces.Discrete(n_actions**n_agents)
    if n_agents == 1:
        return spaces.Discrete(n_actions)
    return spaces.MultiDiscrete(np.full(n_agents, n_actions, dtype=np.int64))


def observation_space(core: PlumeCore) -> spaces.Box:
    """Joint observation Box: per agent (reading in 0..reading_bound, x, y, z in grid bounds),
    with faults on N alive flags (0/1) and N message ages (0..max_steps), then optionally the
    number of sources found (0..M). With faults on a reading may be FAILED_READING (-1)."""
    n = core.n_agents
    low = np.zeros(core.config.obs_size)
    high = np.full(core.config.obs_size, reading_bound(core))
    per_agent = high[: n * OBS_PER_AGENT].reshape(n, OBS_PER_AGENT)
    per_agent[:, 1:] = core.grid_shape - 1
    if core.config.faults.enabled:
        low[: n * OBS_PER_AGENT : OBS_PER_AGENT] = FAILED_READING
        high[n * OBS_PER_AGENT : n * (OBS_PER_AGENT + 1)] = 1
        high[n * (OBS_PER_AGENT + 1) : n * (OBS_PER_AGENT + 2)] = core.config.max_steps
    if core.config.observe_found_count:
        high[-1] = core.n_sources
    return spaces.Box(low=low, high=high, dtype=np.float64)


def state_space(core: PlumeCore) -> spaces.Box:
    """Global state Box: positions (N*3), found mask (M), readings (N), and with faults on the
    alive flags (N)."""
    n, m = core.n_agents, core.n_sources
    alive = [np.ones(n)] if core.config.faults.enabled else []
    high = np.concatenate(
        [np.tile(core.grid_shape - 1, n), np.ones(m), np.full(n, reading_bound(core)), *alive]
    ).astype(np.float64)
    return spaces.Box(low=np.zeros_like(high), high=high, dtype=np.float64)


def global_state(core: PlumeCore, state, row: int = 0) -> np.ndarray:
    """The global state vector of one episode row (see state_space)."""
    alive = [state.alive[row].astype(np.float64)] if core.config.faults.enabled else []
    found = state.found[row]
    if core.declare and core.padding is not None:  # a padding slot (found from the start) would tell the count
        found = found & ~core.padding[state.map_index[row]]
    return np.concatenate(
        [
            state.positions[row].reshape(-1).astype(np.float64),
            found.astype(np.float64),
            state.readings[row],
            *alive,
        ]
    )


class PlumeTraceEnv(gym.Env):
    """Multi-source plume tracing with a drone swarm (the paper's task), one episode at a time.

    ## Description
    N drones move on a 3-D grid of cells over the superposed Gaussian plumes of M point sources
    and must visit every source cell. All task logic lives in :class:`PlumeCore`; this class only
    converts to and from Gymnasium's conventions.

    ## Action Space
    ``MultiDiscrete([6] * N)``: one move per drone, 0 Forward (+x), 1 Backward (-x), 2 Left (+y),
    3 Right (-y), 4 Up (+z), 5 Down (-z). A move that would leave the grid keeps the drone where
    it is. One drone (N = 1) acts with ``Discrete(6)`` (a move, or the one-element list). With
    ``action_mode="joint"`` the space is ``Discrete(6**N)`` instead (for SB3 DQN, CleanRL):
    joint action a holds drone i's move as digit i of a in base 6 (``a = sum(move_i * 6**i)``,
    see :func:`joint_to_moves`). ``action_masks()`` gives the moves that stay on the grid as
    bool, (N, 6) or, joint, (6**N,) (sb3-contrib's MaskablePPO calls it); with
    ``action_mask_in_info=True`` the same per-drone mask is in ``info["action_mask"]`` ((N, 6)
    np.int8, 1 = legal: Gymnasium's mask convention, so a row can go to
    ``Discrete(6).sample(mask=...)``). Actions must be integers (a float action is refused, not
    truncated).

    ## Observation Space
    ``Box`` float64 of length 4N (+1): per drone its sensor reading (g/m^3, >= 0) and its cell
    (x, y, z) in 0..n-1 — the joint observation every drone receives over the mesh radio. With
    ``observe_found_count=True`` the number of sources found so far is appended. Raw values;
    scale them in a wrapper or network layer.

    With ``faults`` on (docs/faults.md) the length is 6N (+1): the per-drone entries are the
    last message of each drone that arrived (a failed drone: reading -1, ``FAILED_READING``, at
    the cell it stopped in), then N alive flags (1/0) and N message ages (steps since the
    message; 0 = current), then the found count. This shell is the swarm's ground station: it
    sees what the radio delivered.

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
    With ``task="declare"`` (the hidden count, docs/hidden-count.md) each drone has a seventh
    action, 6 DECLARE: the episode terminates when a live drone takes it (the declaring drone
    stays put), not at the last find, and the declaration costs ``miss_penalty`` per source
    still unfound; ``is_success`` is then every source found and declared, False before the end.
    Stepping an ended episode without ``reset()`` is refused. A failed drone (faults) does not
    end the episode: its actions are ignored from then on and ``info["alive"]`` says so; an
    episode whose drones have all failed runs on to the cap.

    ## Arguments
    ``n_agents``, ``dataset`` (MapDataset or .npz path; default: the paper dataset),
    ``scenario`` (TOML/JSON file of your own sources), ``split``, ``map_ids``, ``sensor``
    ("paper", "ideal", "realistic" or a SensorConfig), ``max_steps``, ``reward_rule``,
    ``observe_found_count``, ``action_mask_in_info``, ``action_mode`` ("multi" or "joint"),
    ``faults`` (a FaultConfig, a profile name or a TOML file: docs/faults.md), ``plume``
    ("steady", the default; "puff", the moving plume of puffs on a meandering wind; or a
    PuffConfig: docs/physics.md), ``task`` ("paper" or "declare") and ``miss_penalty``,
    ``render_mode`` ("rgb_array": a top and a side view drawn with NumPy;
    "ansi": a text grid; "human": the text grid printed to stdout at every reset and step, as
    Gymnasium's human mode does). ``render(mode)`` takes an optional mode (RLlib's PettingZoo
    wrappers pass one): None or the env's own mode renders as usual.

    ## Speed
    One env steps through the core's one-episode path (:class:`SingleEpisode`: the core's rules
    in plain Python, where NumPy's per-call overhead would dominate); ``env.state`` is the core's
    CoreState of the episode, brought up to date when read.

    ## Info
    ``found`` (sources found so far), ``steps`` (joint steps taken), ``map_id`` (dataset id),
    ``is_success`` (every source found: True at a terminating step, which SB3 reads at an
    episode's end), ``action_mask`` when asked for, and with faults ``alive`` ((N,) bool), ``moves`` ((N,)
    moves made) and ``collisions`` (colliding pairs so far); with the moving plume
    ``wind_heading`` (the anemometer: the wandering wind's heading now, degrees from +x).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def __init__(
        self,
        n_agents: int = 2,
        dataset=None,
        split: str | None = None,
        map_ids=None,
        sensor="paper",
        max_steps: int = 5000,
        reward_rule: str = "default",
        observe_found_count: bool = False,
        action_mask_in_info: bool = False,
        render_mode: str | None = None,
        scenario=None,
        action_mode: str = "multi",
        faults=None,
        plume=None,
        task: str = "paper",
        miss_penalty: float = DEFAULT_MISS_PENALTY,
    ):
        check(action_mode in ACTION_MODES, f"action_mode {action_mode!r} is not one of {', '.join(ACTION_MODES)}")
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
        self.n_agents = self.core.n_agents
        self.action_mode = action_mode
        self.n_actions = self.core.n_actions
        self.action_space = action_space(self.n_agents, action_mode, self.n_actions)
        self.observation_space = observation_space(self.core)
        self.episode = SingleEpisode(self.core)
        """The episode and its steps (the core's one-episode path)."""
        self._ready = False
        self._done = False
        self._seen = None

    _spec = None

    @property
    def spec(self):
        """The EnvSpec gym.make gives the env (None when made directly), with the env's own step
        cap as its max_episode_steps; the TimeLimit that gym.make adds reports its own on top."""
        return self._spec

    @spec.setter
    def spec(self, value) -> None:
        self._spec = None if value is None else dataclasses.replace(value, max_episode_steps=self.core.config.max_steps)

    @property
    def state(self):
        """The episode's CoreState (E = 1), up to date; None before reset()."""
        return self.episode.state

    # ------------------------------------------------------------------ Gymnasium API

    @property
    def map_id(self) -> int:
        """Dataset id of the current episode's map."""
        return int(self.core.map_ids[self.episode.map_index])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options`` may fix ``map_index`` (into the env's maps), ``starts``
        ((N, 3) integer cells) and ``noise_k`` (finite, >= 0); the rest is drawn from
        ``self.np_random``. Unknown keys and bad values are refused."""
        super().reset(seed=seed)
        self.episode.reset(self.np_random, **episode_options(options))
        self._ready, self._done = True, False
        if self.render_mode == "rgb_array":  # the cells each drone has been on, for the frame
            self._seen = np.zeros((self.n_agents, self.core.n_cells), dtype=bool)
            self._mark_seen()
        if self.render_mode == "human":
            self.render()
        return self.episode.observation(), self._info()

    def step(self, action):
        check(self._ready, "call reset() before step()")
        check(not self._done, "the episode has ended (terminated or truncated); call reset() before step()")
        moves = action_moves(action, self.n_agents, self.action_mode, self.n_actions)
        reward, terminated, truncated = self.episode.step(moves, self.np_random)
        self._done = terminated or truncated
        if self._seen is not None:
            self._mark_seen()
        if self.render_mode == "human":
            self.render()
        return self.episode.observation(), reward, terminated, truncated, self._info()

    def _mark_seen(self) -> None:
        seen = self._seen
        for i, f in enumerate(self.episode.flat):
            seen[i, f] = True

    def _info(self) -> dict:
        episode = self.episode
        info = {"found": episode.n_found, "steps": episode.steps, "map_id": self.map_id}
        declared = bool(episode.state.declared[0]) if self.core.declare else None
        info["is_success"] = success(self.core, episode.n_found, episode.map_index, declared)
        if self.action_mask_in_info:
            info["action_mask"] = episode.action_mask().astype(np.int8)
        if self.core.faulty:
            state = episode.state
            info.update(alive=state.alive[0].copy(), moves=state.moves[0].copy(), collisions=int(state.collisions[0]))
        if self.core.moving:  # the anemometer: the wandering wind's heading, degrees from +x
            info["wind_heading"] = episode.wind_heading()
        return info

    def action_masks(self) -> np.ndarray:
        """The moves that stay on the grid (and out of no-fly cells), bool: (N, 6) per drone and move or, with
        ``action_mode="joint"``, (6**N,) per joint action (legal when every drone's move is).
        sb3-contrib's MaskablePPO calls this."""
        check(self._ready, "call reset() before action_masks()")
        per_drone = self.episode.action_mask()
        return joint_mask(per_drone) if self.action_mode == "joint" else per_drone

    def render(self, mode: str | None = None):
        check_render_mode(mode, self.render_mode)
        if self.render_mode is None or not self._ready:
            return None
        state, index = self.state, self.episode.map_index
        field = self.core.fields[index].reshape(tuple(self.core.grid_shape))
        cells = self.core.source_cells[index]
        found = state.found[0]
        header = f"map {self.map_id}  step {self.episode.steps}  found {self.episode.n_found}/{len(found)}"
        if self.render_mode in ("ansi", "human"):
            text = draw.ansi_view(field, cells, found, state.positions[0], header)
            if self.render_mode == "ansi":
                return text
            print(text, end="")
            return None
        return draw.frame_rgb(
            field,
            cells,
            found,
            state.positions[0],
            self._seen,
            wind_direction=self.core.dataset.config.wind_direction,
            readings=state.readings[0],
            alive=None if state.alive is None else state.alive[0],
            step=self.episode.steps,
            label=f"MAP {self.map_id}",
        )


def check_render_mode(mode, render_mode) -> None:
    """``render(mode)``'s optional mode (RLlib's PettingZoo wrappers pass their own render_mode):
    None or the env's render_mode; frames of another mode are not kept, so it is refused."""
    check(
        mode is None or mode == render_mode,
        f"render mode {mode!r}: this env renders in its render_mode {render_mode!r} (give None or that)",
    )


def success(core: PlumeCore, n_found, map_index, declared=None):
    """``is_success``: every source of the map found (its own count) and, in the declare task
    (``declared`` given), the search declared: never True before the end, so it tells no count.
    Scalars or arrays (E,) alike."""
    done = np.asarray(n_found) == core.source_counts[map_index]
    if declared is not None:
        done = done & declared
    return done if np.ndim(done) else bool(done)


def action_moves(action, n_agents: int, action_mode: str, n_actions: int = N_ACTIONS) -> list[int]:
    """Per-drone moves of an action of the env's action space; anything else is refused (the
    messages are built only then: this runs every step)."""
    if action_mode == "joint":
        a = action
        if isinstance(a, np.ndarray) and a.size == 1 and a.dtype.kind in "iu":
            a = a.reshape(-1)[0]
        if not (_is_integer(a) and 0 <= a < n_actions**n_agents):
            raise PlumetraceError(
                f"action {action!r} must be an integer in 0..{n_actions**n_agents - 1} "
                f"(joint mode, {n_actions}**{n_agents})"
            )
        return joint_to_moves(int(a), n_agents, n_actions)
    if isinstance(action, np.ndarray):
        if not (action.dtype.kind in "iu" and action.size == n_agents):
            raise PlumetraceError(f"action {action.tolist()!r} ({action.dtype}) {_one_move_each(n_agents, n_actions)}")
        moves = action.reshape(-1).tolist()
    elif isinstance(action, (list, tuple)):
        if not (len(action) == n_agents and all(_is_integer(v) for v in action)):
            raise PlumetraceError(f"action {list(action)!r} {_one_move_each(n_agents, n_actions)}")
        moves = [int(v) for v in action]
    else:
        if not (n_agents == 1 and _is_integer(action)):
            raise PlumetraceError(f"action {action!r} {_one_move_each(n_agents, n_actions)}")
        moves = [int(action)]
    for m in moves:
        if not 0 <= m < n_actions:
            raise PlumetraceError(f"action {moves!r} must hold moves in 0..{n_actions - 1}")
    return moves


def _is_integer(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _one_move_each(n_agents: int, n_actions: int = N_ACTIONS) -> str:
    return f"must hold one move per drone: {n_agents} integers in 0..{n_actions - 1}"


def joint_to_moves(action: int, n_agents: int, n_actions: int = N_ACTIONS) -> list[int]:
    """Per-drone moves of a joint action: drone i's move is digit i of ``action`` in base A (6;
    7 in the declare task)."""
    moves = []
    for _ in range(n_agents):
        action, move = divmod(action, n_actions)
        moves.append(move)
    return moves


def moves_to_joint(moves, n_actions: int = N_ACTIONS) -> int:
    """The joint action of per-drone moves (the inverse of joint_to_moves)."""
    return int(sum(int(m) * n_actions**i for i, m in enumerate(moves)))


def joint_mask(per_drone: np.ndarray) -> np.ndarray:
    """(N, 6) per-drone masks -> (6**N,) joint mask in the order of joint_to_moves."""
    mask = per_drone[-1]
    for i in range(per_drone.shape[0] - 2, -1, -1):
        mask = (mask[:, None] & per_drone[i][None, :]).reshape(-1)
    return mask
