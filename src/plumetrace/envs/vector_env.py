"""Gymnasium VectorEnv over the batched core: E episodes stepped by whole-array operations.

Next-step autoreset (Gymnasium 1.x, ``AutoresetMode.NEXT_STEP``): when episode i ends in a
step, the following ``step()`` ignores action i and starts a new episode in that row, returning
its first observation with reward 0 and both flags False. Internally every row is stepped and
the finished rows are then re-drawn by ``PlumeCore.reset_where``, so there is no Python loop
over episodes.

    envs = gymnasium.make_vec("plumetrace/PlumeTrace-v0", num_envs=1024,
                              vectorization_mode="vector_entry_point")

The step cap is ``max_steps``; ``max_episode_steps`` (what ``gymnasium.make_vec`` passes from the
registration, 5000) stands in for it only when ``max_steps`` is not given, and ``spec`` reports
the cap the env really has.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from plumetrace.envs.build import EnvSettings, build_core, episode_options
from plumetrace.envs.core import EnvConfig
from plumetrace.envs.declare import DEFAULT_MISS_PENALTY
from plumetrace.envs.gym_env import ACTION_MODES, action_space, joint_mask, observation_space, success
from plumetrace.errors import PlumetraceError, check, check_size

STEP_COPIES = 4
"""Arrays of a row's size a step holds at once besides the state (observation, infos, masks,
the core's temporaries): the memory per env is the state's bytes plus this many observations."""


class PlumeTraceVectorEnv(VectorEnv):
    """num_envs parallel plume-tracing episodes; the other keyword arguments are PlumeTraceEnv's.

    Observations (num_envs, obs_size) float64; actions (num_envs, N) in 0..5 (with one drone
    also (num_envs,), the shape of its Discrete(6) batch; with ``action_mode="joint"``:
    (num_envs,) in 0..6**N-1, as PlumeTraceEnv's), any other shape refused; infos are dicts of
    arrays with ``found``, ``steps``, ``map_id``, ``is_success`` (and ``action_mask``; with faults
    ``alive``, ``moves`` and ``collisions``), each with its ``_key`` mask, as Gymnasium's vector
    envs do. ``num_envs`` is refused before anything is allocated when its arrays would not fit
    in the memory this machine has. With ``task="declare"`` (docs/hidden-count.md) a drone's
    actions are 0..6 (6 DECLARE; joint: base 7) and ``is_success`` needs the declaration.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    autoreset_mode = AutoresetMode.NEXT_STEP
    """What Gymnasium's vector wrappers read (as SyncVectorEnv's attribute); the env only has this mode."""

    def __init__(
        self,
        num_envs: int = 1,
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
        max_episode_steps: int | None = None,
        action_mode: str = "multi",
        faults=None,
        plume=None,
        task: str = "paper",
        miss_penalty: float = DEFAULT_MISS_PENALTY,
    ):
        check(
            isinstance(num_envs, (int, np.integer)) and num_envs >= 1, f"num_envs {num_envs!r} must be an integer >= 1"
        )
        check(action_mode in ACTION_MODES, f"action_mode {action_mode!r} is not one of {', '.join(ACTION_MODES)}")
        check(
            render_mode is None,
            f"render_mode {render_mode!r}: the vector env does not render; use PlumeTraceEnv for frames",
        )
        if max_steps is None:  # gymnasium.make_vec passes the registration's cap this way
            max_steps = EnvConfig.max_steps if max_episode_steps is None else max_episode_steps
        settings = EnvSettings(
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
        self.core = build_core(settings)
        check_num_envs(self.core, int(num_envs))
        self.num_envs = int(num_envs)
        self.n_agents = self.core.n_agents
        self.action_mask_in_info = bool(action_mask_in_info)
        self.render_mode = None
        self.single_observation_space = observation_space(self.core)
        self.action_mode = action_mode
        self.n_actions = self.core.n_actions
        self.single_action_space = action_space(self.n_agents, action_mode, self.n_actions)
        self._digits = self.n_actions ** np.arange(self.n_agents, dtype=np.int64)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.state = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    _spec = None

    @property
    def spec(self):
        """The EnvSpec gymnasium.make_vec records, with the env's own step cap as its max_episode_steps."""
        return self._spec

    @spec.setter
    def spec(self, value) -> None:
        self._spec = None if value is None else dataclasses.replace(value, max_episode_steps=self.core.config.max_steps)

    def reset(self, *, seed=None, options: dict | None = None):
        """Reset every row (or, with ``options={"reset_mask": mask}``, only the masked rows).

        ``seed`` is an int or, as ``SyncVectorEnv`` takes it, a list of ``num_envs`` ints, which
        seeds the one Generator of the batch with ``SeedSequence(list)`` (the same list gives the
        same episodes; a row's episode is not the one a single env gets from that row's seed).
        ``options`` also take ``map_index``, ``starts`` and ``noise_k`` as the other shells do:
        one value for every reset row, or one per reset row."""
        if isinstance(seed, (list, tuple)):
            check(
                len(seed) == self.num_envs
                and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 0 for v in seed),
                f"seed list {list(seed)!r} must hold {self.num_envs} integers >= 0 (one per env)",
            )
            self._np_random = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(v) for v in seed])))
            self._np_random_seed = int(seed[0])
        else:
            check(
                seed is None or (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0),
                f"seed {seed!r} must be an integer >= 0, a list of {self.num_envs} of them, or None",
            )
            super().reset(seed=seed)
        opts = episode_options(options, extra=("reset_mask",))
        mask = (options or {}).get("reset_mask")
        if self.state is None or mask is None:
            self.state = self.core.reset(self.num_envs, self.np_random, **opts)
            self._autoreset[:] = False
        else:
            mask = np.asarray(mask)
            check(
                mask.dtype == bool and mask.shape == (self.num_envs,),
                f"reset_mask of shape {mask.shape} ({mask.dtype}) must be ({self.num_envs},) bool",
            )
            self.core.reset_where(self.state, mask, self.np_random, **opts)
            self._autoreset[mask] = False
        return self.core.observation(self.state), self._infos()

    def step(self, actions):
        check(self.state is not None, "call reset() before step()")
        actions = np.asarray(actions)
        E, n = self.num_envs, self.n_agents
        if self.action_mode == "joint":
            check(
                actions.shape == (E,) and actions.dtype.kind in "iu",
                f"actions of shape {actions.shape} ({actions.dtype}) must be ({E},) integer joint actions",
            )
            joint = actions.astype(np.int64, copy=False)
            A = self.n_actions
            check(bool(np.all((joint >= 0) & (joint < A**n))), f"joint actions must be in 0..{A**n - 1}")
            actions = (joint[:, None] // self._digits[None, :]) % A
        if actions.shape != (E, n) and not (n == 1 and actions.shape == (E,)):
            allowed = f"({E}, {n})" + (f" or ({E},)" if n == 1 else "")
            raise PlumetraceError(f"actions of shape {actions.shape} must be {allowed} (num_envs, n_agents)")
        check(actions.dtype.kind in "iu", f"actions ({actions.dtype}) must be integers in 0..{self.n_actions - 1}")
        actions = actions.astype(np.int64, copy=False).reshape(E, n)
        reward, terminated, truncated = self.core.step(self.state, actions, self.np_random)
        restart = self._autoreset
        if restart.any():
            self.core.reset_where(self.state, restart, self.np_random)
            reward[restart] = 0.0
            terminated[restart] = False
            truncated[restart] = False
        self._autoreset = terminated | truncated
        return self.core.observation(self.state), reward, terminated, truncated, self._infos()

    def action_masks(self) -> np.ndarray:
        """Bool masks of the moves that stay on the grid, as PlumeTraceEnv.action_masks:
        (num_envs, N, 6), or (num_envs, 6**N) with ``action_mode="joint"``."""
        check(self.state is not None, "call reset() before action_masks()")
        masks = self.core.action_mask(self.state)
        return np.stack([joint_mask(m) for m in masks]) if self.action_mode == "joint" else masks

    def _infos(self) -> dict:
        s = self.state
        found = self.core.found_count(s)
        info = {"found": found, "steps": s.steps.copy(), "map_id": self.core.map_ids[s.map_index]}
        # every source found (and, declare task, declared); SB3 reads it at the end
        info["is_success"] = success(self.core, found, s.map_index, s.declared)
        if self.action_mask_in_info:
            info["action_mask"] = self.core.action_mask(s).astype(np.int8)  # 1 = legal
        if self.core.faulty:
            info.update(alive=s.alive.copy(), moves=s.moves.copy(), collisions=s.collisions.copy())
        if self.core.moving:  # the anemometer: the wandering wind's heading, degrees from +x
            info["wind_heading"] = self.core.wind_heading(s)
        ones = np.ones(self.num_envs, dtype=bool)
        return {**info, **{f"_{key}": ones for key in info}}


def bytes_per_env(core) -> int:
    """Memory one env row holds: a one-row state's arrays plus STEP_COPIES observations."""
    state = core.reset(1, np.random.default_rng(0))  # a throwaway row: only its size is read
    held = sum(v.nbytes for v in vars(state).values() if isinstance(v, np.ndarray))
    return int(held + STEP_COPIES * 8 * core.config.obs_size)


def check_num_envs(core, num_envs: int) -> None:
    """Refuse a num_envs whose arrays would not fit in this machine's memory, before allocating,
    naming the largest that fits (errors.check_size, as train and simulate check their sizes)."""
    per_env = bytes_per_env(core)
    check_size("num_envs", num_envs, lambda n: n * per_env)
