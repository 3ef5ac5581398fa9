"""THE dynamics of plume tracing, written once and batched over parallel episodes.

Every shell (Gymnasium, PettingZoo, vector) and every runner (evaluation, training) steps this
core; none has task logic of its own. The Gymnasium shell steps one episode through
:class:`plumetrace.envs.single.SingleEpisode`, the core's one-episode path: the same rules in
plain Python. Arrays have a leading axis of episodes E and, where it applies, agents N. All
randomness comes from the Generator passed in. The settings (EnvConfig), the action set and the
batch's arrays (CoreState) are declared in envs/config.py and re-exported here.

Actions (per agent): 0 Forward (+x), 1 Backward (-x), 2 Left (+y), 3 Right (-y), 4 Up (+z),
5 Down (-z); one cell, and a move off the grid leaves the agent where it is.

Rules (docs/envs.md, "The task contract"): a source is found when an agent stands on its cell
after a joint step (start cells do not count; a blocked move that leaves an agent on a source
cell is a step there, so it counts); the found set is shared. One global reward per joint step:
+10 for each source found for the first time in that step, otherwise -1 ("default").
"paper_literal" also pays 0 while an agent stands on an already-found source; as a global reward
that makes parking on a found source better than searching, and learners find that out. An
episode terminates when all sources are found and is truncated at ``max_steps``.

The hidden-count task (``EnvConfig.task = "declare"``, envs/declare.py, docs/hidden-count.md):
a seventh action DECLARE ends the episode; it is not ended by the last find, and a declaration
with sources left costs ``miss_penalty`` per missed source. Maps with a varying count have
padding source slots (scenarios/dataset.py); they start found, in either task.

Faults (``EnvConfig.faults``, envs/faults.py, docs/faults.md) and no-fly cells (the maps'
``blocked`` cells) are off by default; the core branches once per step on ``self.faulty``, so
the fault-free step is the plain one above. The plume is the maps' steady field unless
``EnvConfig.puffs`` sets a moving one (envs/moving.py): the puffs then advance one step per
joint step, before the readings.
"""

from __future__ import annotations

import numpy as np

from plumetrace.envs import moving
from plumetrace.envs.config import ACTION_NAMES as ACTION_NAMES
from plumetrace.envs.config import MOVES, OBS_PER_AGENT, CoreState, EnvConfig
from plumetrace.envs.config import N_ACTIONS as N_ACTIONS
from plumetrace.envs.config import REWARD_RULES as REWARD_RULES
from plumetrace.envs.declare import declarations, move_table
from plumetrace.envs.faults import FAILED_READING, collision_pairs, draw_failure_steps, undo_shared_moves
from plumetrace.envs.reset_inputs import given_fail_steps, given_map_index, given_noise_k, given_starts
from plumetrace.errors import check
from plumetrace.physics.puffs import puff_step
from plumetrace.scenarios.dataset import MapDataset

FIND_REWARD = 10.0
STEP_PENALTY = -1.0


class PlumeCore:
    """Batched dynamics over a fixed set of maps.

    Speed: the grid is handled as flat cell indices. Lookup tables built once per core give,
    for every (cell, action), the flat step and the coordinate step (0 when the move would leave
    the grid), and, for every (map, cell), the concentration and whether any source sits there.
    A step is then a handful of gathers over (E, N) arrays; the exact found-set update runs only
    on the rows where some agent stands on a source cell.
    """

    def __init__(self, dataset: MapDataset, config: EnvConfig | None = None, map_ids=None, track_visits: bool = False):
        self.config = config or EnvConfig()
        check(isinstance(self.config, EnvConfig), f"config {self.config!r} must be an EnvConfig")
        self.dataset = dataset
        self.map_ids = np.arange(dataset.n_maps) if map_ids is None else np.asarray(map_ids, dtype=np.int64).reshape(-1)
        check(len(self.map_ids) >= 1, "the env needs at least one map")
        for m in self.map_ids:
            dataset.check_map_id(int(m))
        self.grid_shape = np.array(dataset.grid.shape, dtype=np.int64)
        nx, ny, nz = dataset.grid.shape
        self.strides = np.array([ny * nz, nz, 1], dtype=np.int64)
        self.fields = np.ascontiguousarray(dataset.fields[self.map_ids].reshape(len(self.map_ids), -1))
        self.field_max = self.fields.max(axis=1)
        self.source_cells = dataset.cells[self.map_ids]  # (n_maps, M, 3)
        self.source_flat = self.source_cells @ self.strides  # (n_maps, M)
        self.n_sources = dataset.n_sources
        padding = dataset.padding[self.map_ids]
        self.padding = padding if padding.any() else None
        """(n_maps, M) bool: the source slots past each map's count (they start found); None
        when every map has M sources."""
        self.source_counts = dataset.source_counts[self.map_ids]
        """(n_maps,) int64: each core map's own source count."""
        self.declare = self.config.task == "declare"
        """Whether this is the hidden-count task (DECLARE, envs/declare.py)."""
        self.n_actions = self.config.n_actions
        self.track_visits = track_visits
        self.n_cells = int(self.fields.shape[1])
        blocked = getattr(dataset, "blocked", None)
        self.blocked = (
            None if blocked is None else np.ascontiguousarray(blocked[self.map_ids].reshape(len(self.map_ids), -1))
        )  # (n_maps, cells) no-fly cells
        self.faults = self.config.faults
        self.faulty = self.faults.enabled or self.blocked is not None
        """Whether steps take the fault path (faults on, or no-fly cells in the maps)."""
        check(
            self.faults.failures <= self.config.n_agents,
            f"faults failures={self.faults.failures} exceed the swarm's {self.config.n_agents} drones",
        )
        self.moving = self.config.puffs is not None
        check(
            not self.moving or self.config.puffs.scheme == dataset.config.scheme,
            f"puffs scheme {getattr(self.config.puffs, 'scheme', None)!r} must be the maps' sigma scheme "
            f"{dataset.config.scheme!r}",
        )
        """Whether the plume is the moving one (puffs) rather than the maps' steady fields."""
        self.map_sources = [dataset.sources(int(m)) for m in self.map_ids] if self.moving else None
        """With puffs: each core map's Source records."""
        self._build_tables()

    def _build_tables(self) -> None:
        coords = np.stack(np.unravel_index(np.arange(self.n_cells), tuple(self.grid_shape)), axis=-1)
        moves = move_table(MOVES, self.config.task)  # (A, 3): DECLARE stays put
        new = coords[:, None, :] + moves[None]  # (cells, A, 3)
        inside = ((new >= 0) & (new < self.grid_shape)).all(axis=-1)  # (cells, A)
        self.flat_step = np.where(inside, moves @ self.strides, 0).reshape(-1)
        """(cells * A,) the flat-index change of each (cell, action); 0 where the move would leave the grid."""
        self._coord_step = np.where(inside, moves.sum(axis=1), 0).reshape(-1)  # -1, 0 or +1
        self._action_axis = np.abs(moves).argmax(axis=1)  # (A,) which coordinate a move changes
        self._fields_flat = self.fields.reshape(-1)  # (maps * cells,)
        on_source = np.zeros(self.fields.shape, dtype=bool)
        np.put_along_axis(on_source, self.source_flat, True, axis=1)
        self._on_source = on_source.reshape(-1)
        self.inside = inside
        """(cells, 6) bool: the moves that stay on the grid."""
        self._offsets: dict[tuple[int, int], np.ndarray] = {}
        self._coords = coords
        if self.blocked is not None:
            targets = np.arange(self.n_cells)[:, None] + self.flat_step.reshape(self.n_cells, self.n_actions)
            allowed = inside[None] & ~self.blocked[:, targets]  # (maps, cells, A)
            self._allowed = allowed
            self._map_flat_step = np.where(allowed, self.flat_step.reshape(self.n_cells, self.n_actions), 0).reshape(-1)
            free = ~self.blocked
            self._n_free = free.sum(axis=1)
            check(bool(np.all(self._n_free >= 1)), "every map needs at least one cell that is not blocked")
            self._free_cells = np.argsort(~free, axis=1, kind="stable")  # free cells first, in order

    @property
    def n_agents(self) -> int:
        return self.config.n_agents

    def flat(self, positions: np.ndarray) -> np.ndarray:
        """Flat cell index (...,) of cell coordinates (..., 3)."""
        s0, s1, _ = (int(s) for s in self.strides)
        out = positions[..., 0] * s0
        out += positions[..., 1] * s1
        out += positions[..., 2]
        return out

    def reset(
        self,
        n_envs: int,
        rng: np.random.Generator,
        map_index=None,
        starts=None,
        noise_k=None,
        fail_steps=None,
        sense=None,
        puff_rngs=None,
    ) -> CoreState:
        """A fresh batch; map_index, starts (E, N, 3), noise_k (E,), with faults fail_steps (E, N),
        and with puffs each episode's puff Generator (``puff_rngs``, a list of E Generators or
        SeedSequences) are drawn when not given. ``sense(state)`` -> (E, N) readings replaces the
        core's sensor draws (the evaluation runner keys its noise per episode)."""
        check(isinstance(n_envs, (int, np.integer)) and n_envs >= 1, f"n_envs {n_envs!r} must be an integer >= 1")
        n_agents = self.config.n_agents
        state = CoreState(
            map_index=np.zeros(n_envs, dtype=np.int64),
            positions=np.zeros((n_envs, n_agents, 3), dtype=np.int64),
            found=np.zeros((n_envs, self.n_sources), dtype=bool),
            steps=np.zeros(n_envs, dtype=np.int64),
            noise_k=np.zeros(n_envs),
            readings=np.zeros((n_envs, n_agents)),
            visited=np.zeros((n_envs, self.n_cells), dtype=bool) if self.track_visits else None,
        )
        if self.declare:
            state.declared = np.zeros(n_envs, dtype=bool)
        if self.faulty:
            state.alive = np.ones((n_envs, n_agents), dtype=bool)
            state.fail_steps = np.zeros((n_envs, n_agents), dtype=np.int64)
            state.moves = np.zeros((n_envs, n_agents), dtype=np.int64)
            state.collisions = np.zeros(n_envs, dtype=np.int64)
            state.heard = np.zeros((n_envs, n_agents, OBS_PER_AGENT))
            state.age = np.zeros((n_envs, n_agents), dtype=np.int64)
        self.reset_where(
            state, np.ones(n_envs, dtype=bool), rng, map_index, starts, noise_k, fail_steps, sense, puff_rngs
        )
        return state

    def reset_where(
        self,
        state: CoreState,
        mask: np.ndarray,
        rng: np.random.Generator,
        map_index=None,
        starts=None,
        noise_k=None,
        fail_steps=None,
        sense=None,
        puff_rngs=None,
    ) -> None:
        """Start new episodes in the rows where mask is True (for autoreset).

        Draw order (for reproducibility): map indices, start cells, noise levels, (with puffs)
        the puff seeds, the first readings, then (with faults) the failure steps; only the ones
        not given are drawn."""
        rows = np.flatnonzero(mask)
        n = len(rows)
        if n == 0:
            return
        if map_index is None:
            map_index = rng.integers(len(self.map_ids), size=n)
        else:
            map_index = given_map_index(map_index, n, len(self.map_ids))
        starts = self._draw_starts(map_index, rng) if starts is None else self._given_starts(starts, map_index)
        if noise_k is None:
            noise_k = self.config.sensor.draw_noise_level(n, rng)
        else:
            noise_k = given_noise_k(noise_k, n)
        state.map_index[rows] = map_index
        state.positions[rows] = starts
        state.found[rows] = False if self.padding is None else self.padding[map_index]
        state.steps[rows] = 0
        if state.declared is not None:
            state.declared[rows] = False
        state.noise_k[rows] = noise_k
        flat = self.flat(state.positions[rows])
        if state.visited is not None:
            state.visited[rows] = False
            state.visited[rows[:, None], flat] = True
        if self.moving:
            puffs = moving.reset_puffs(self, state, rows, map_index, rng, puff_rngs)
        if sense is not None:
            state.readings = sense(state)
        elif self.moving:
            conc = moving.puff_readings(self, puffs, state.positions[rows], map_index)
            state.readings[rows] = self.sense(conc, map_index, state.noise_k[rows], rng)
        else:
            state.readings[rows] = self._read(state.map_index[rows], flat, state.noise_k[rows], rng)
        if self.faulty:
            self._reset_faults(state, rows, rng, fail_steps)

    def _draw_starts(self, map_index: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(n, N, 3) start cells drawn uniformly over each map's cells (its free cells, with no-fly cells)."""
        shape = (len(map_index), self.config.n_agents)
        if self.blocked is not None:
            pick = rng.integers(self._n_free[map_index][:, None], size=shape)
            return self._coords[self._free_cells[map_index[:, None], pick]]
        flat = rng.integers(self.n_cells, size=shape)
        return np.stack(np.unravel_index(flat, tuple(self.grid_shape)), axis=-1)

    def _given_starts(self, starts, map_index: np.ndarray) -> np.ndarray:
        """A caller's start cells, checked against the grid and the maps' no-fly cells."""
        starts = given_starts(starts, len(map_index), self.config.n_agents, self.grid_shape)
        if self.blocked is not None:
            check(
                not bool(self.blocked[map_index[:, None], self.flat(starts)].any()),
                "start cells must not be blocked (no-fly) cells",
            )
        return starts

    def _reset_faults(self, state: CoreState, rows: np.ndarray, rng, fail_steps) -> None:
        n, n_agents = len(rows), self.config.n_agents
        if fail_steps is None:
            fail_steps = draw_failure_steps(self.faults, n, n_agents, rng)
        else:
            fail_steps = given_fail_steps(fail_steps, n, n_agents)
        state.fail_steps[rows] = fail_steps
        state.alive[rows] = True
        state.moves[rows] = 0
        state.collisions[rows] = 0
        state.heard[rows, :, 0] = state.readings[rows]
        state.heard[rows, :, 1:] = state.positions[rows]
        state.age[rows] = 0

    def read(self, state: CoreState, rows: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Fresh readings (len(rows), N) of this core's sensor at the positions of ``rows`` (indices)."""
        if self.moving:
            conc = self.concentration(state)[rows]
            return self.sense(conc, state.map_index[rows], state.noise_k[rows], rng)
        return self._read(state.map_index[rows], self.flat(state.positions[rows]), state.noise_k[rows], rng)

    def concentration(self, state: CoreState) -> np.ndarray:
        """The true concentration (E, N) at every drone now: the steady field, or the puffs' sum."""
        if self.moving:
            return moving.puff_readings(self, state.puffs, state.positions, state.map_index)
        return self._fields_flat.take(self.flat(state.positions) + (state.map_index * self.n_cells)[:, None])

    def wind_heading(self, state: CoreState) -> np.ndarray:
        """(E,) the heading an anemometer reads now, degrees from +x in [0, 360) (the mean wind's
        when the plume is steady; with puffs it wanders)."""
        return moving.wind_heading(self, state)

    def _read(self, map_index, flat, noise_k, rng) -> np.ndarray:
        cells = flat + (map_index * self.n_cells)[:, None]
        conc = self._fields_flat.take(cells)
        return self.sense(conc, map_index, noise_k, rng)

    def sense(
        self, conc: np.ndarray, map_index: np.ndarray, noise_k: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """Readings (E, N) of this core's sensor for concentrations (E, N) on maps ``map_index`` (E,)."""
        sensor = self.config.sensor
        field_max = self.field_max.take(map_index) if sensor.relative_floor > 0 else None
        return sensor.read(conc, noise_k, field_max, rng)

    def _agent_offsets(self, n_envs: int, n_agents: int) -> np.ndarray:
        """(E, N) offsets of each agent's x coordinate in positions.reshape(-1), cached."""
        key = (n_envs, n_agents)
        if key not in self._offsets:
            if len(self._offsets) > 8:
                self._offsets.clear()
            self._offsets[key] = np.arange(n_envs * n_agents, dtype=np.int64).reshape(n_envs, n_agents) * 3
        return self._offsets[key]

    def step(self, state: CoreState, actions: np.ndarray, rng: np.random.Generator, dropped=None, sense=None):
        """Apply joint actions (E, N); returns reward (E,), terminated (E,), truncated (E,).

        ``sense(state)`` -> (E, N) readings replaces the core's sensor draws; with faults,
        ``dropped`` (E, N) bool gives the lost messages instead of drawing them."""
        actions = np.asarray(actions)
        if not (state.positions.flags.c_contiguous and state.positions.dtype == np.int64):
            state.positions = np.ascontiguousarray(state.positions, dtype=np.int64)
        positions = state.positions
        n_envs, n_agents = positions.shape[:2]
        check(actions.shape == (n_envs, n_agents), f"actions of shape {actions.shape} must be ({n_envs}, {n_agents})")
        check(
            actions.dtype.kind in "iu"
            and (actions.size == 0 or (actions.min() >= 0 and actions.max() < self.n_actions)),
            f"actions must be integers in 0..{self.n_actions - 1}",
        )
        actions = actions.astype(np.int64, copy=False)
        if self.faulty:
            return self._step_faults(state, actions, rng, dropped, sense)
        flat = self.flat(positions)  # (E, N)
        table = flat * self.n_actions
        table += actions
        coord_index = self._action_axis.take(actions)
        coord_index += self._agent_offsets(n_envs, n_agents)
        pos_flat = positions.reshape(-1)  # a view: positions is contiguous
        pos_flat[coord_index] += self._coord_step.take(table)
        flat += self.flat_step.take(table)
        cells = flat + (state.map_index * self.n_cells)[:, None]
        reward = np.full(n_envs, STEP_PENALTY)
        on_source = self._on_source.take(cells)
        if on_source.any():
            self._update_found(state, flat, on_source, reward)
        if self.declare:
            declarations(self, state, actions, reward)
        terminated, truncated = self._end_step(state, flat, cells, rng, sense)
        return reward, terminated, truncated

    def _end_step(self, state: CoreState, flat, cells, rng, sense):
        """Count the step, the episode flags, visits and the new readings (both step paths)."""
        state.steps += 1
        if self.declare:
            terminated = state.declared.copy()
        else:
            terminated = state.found[:, 0].copy()
            for m in range(1, self.n_sources):
                terminated &= state.found[:, m]
        truncated = state.steps >= self.config.max_steps
        truncated &= ~terminated
        if state.visited is not None:
            state.visited.reshape(-1)[flat + (np.arange(len(flat)) * self.n_cells)[:, None]] = True
        if self.moving:
            puff_step(state.puffs, self.config.puffs)
        if sense is not None:
            state.readings = sense(state)
        elif self.moving:
            state.readings = self.sense(self.concentration(state), state.map_index, state.noise_k, rng)
        else:
            state.readings = self.sense(self._fields_flat.take(cells), state.map_index, state.noise_k, rng)
        return terminated, truncated

    def _step_faults(self, state: CoreState, actions, rng, dropped, sense):
        """The step with faults or no-fly cells (see envs/faults.py for the rules)."""
        n_envs = state.positions.shape[0]
        flat = self.flat(state.positions)
        base = (state.map_index * self.n_cells)[:, None]
        acting = state.alive & (state.fail_steps != state.steps[:, None] + 1)  # a failing drone does not move
        if self.blocked is not None:
            delta = self._map_flat_step.take((flat + base) * self.n_actions + actions)
        else:
            delta = self.flat_step.take(flat * self.n_actions + actions)
        new = flat + np.where(acting, delta, 0)
        if self.faults.collision_rule == "forbid":
            new = undo_shared_moves(flat, new)
        moved = new != flat
        state.positions[...] = self._coords[new]
        state.moves += moved
        pairs = collision_pairs(new, state.alive)
        state.collisions += pairs
        cells = new + base
        reward = np.full(n_envs, STEP_PENALTY)
        on_source = self._on_source.take(cells) & acting  # only a drone that flew this step finds
        if on_source.any():
            self._update_found(state, np.where(acting, new, -1), on_source, reward)
        if self.faults.collision_rule == "penalise":
            reward -= self.faults.collision_penalty * pairs
        if self.declare:
            declarations(self, state, actions, reward, acting)
        terminated, truncated = self._end_step(state, new, cells, rng, sense)
        state.alive = acting
        if self.faults.battery_moves > 0:
            state.alive &= state.moves < self.faults.battery_moves  # empty right after the last move
        if dropped is None and self.faults.dropout_probability > 0:
            dropped = rng.random(state.alive.shape) < self.faults.dropout_probability
        self._deliver(state, dropped)
        return reward, terminated, truncated

    def _deliver(self, state: CoreState, dropped) -> None:
        """The swarm's picture after a step: live drones' messages arrive unless dropped; a dead
        drone shows FAILED_READING at the cell it stopped in."""
        arrived = state.alive if dropped is None else state.alive & ~np.asarray(dropped, dtype=bool)
        state.age += 1
        state.age[arrived] = 0
        state.heard[arrived, 0] = state.readings[arrived]
        state.heard[arrived, 1:] = state.positions[arrived]
        dead = ~state.alive
        state.heard[dead, 0] = FAILED_READING
        state.heard[dead, 1:] = state.positions[dead]

    def _update_found(self, state: CoreState, flat, on_source, reward) -> None:
        """The found-set update and reward, on the rows where an agent stands on a source cell."""
        rows = np.flatnonzero(on_source.any(axis=1))
        sources = self.source_flat[state.map_index[rows]]  # (R, M)
        hit = (flat[rows][:, :, None] == sources[:, None, :]).any(axis=1)  # (R, M)
        found = state.found[rows]
        n_new = (hit & ~found).sum(axis=1)
        state.found[rows] = found | hit
        if self.config.reward_rule == "paper_literal":
            reward[rows] = np.where(n_new > 0, FIND_REWARD * n_new, 0.0)  # every hit row is parked or new
        else:
            reward[rows] = np.where(n_new > 0, FIND_REWARD * n_new, STEP_PENALTY)

    def observation(self, state: CoreState) -> np.ndarray:
        """Joint observation (E, obs_size): per agent (reading, x, y, z), then optionally the
        number of sources found. Raw values; scaling belongs to wrappers or networks.

        With faults on, the per-agent entries are the swarm's picture (the last message of each
        drone that arrived; FAILED_READING for a failed drone, at its cell), followed by N alive
        flags (1/0) and N message ages (steps since that message), then the found count."""
        n_envs, n_agents = state.positions.shape[:2]
        obs = np.empty((n_envs, self.config.obs_size))
        per_agent = obs[:, : n_agents * OBS_PER_AGENT].reshape(n_envs, n_agents, OBS_PER_AGENT)
        if self.config.faults.enabled:
            per_agent[...] = state.heard
            fault = obs[:, n_agents * OBS_PER_AGENT : n_agents * (OBS_PER_AGENT + 2)]
            fault[:, :n_agents] = state.alive
            fault[:, n_agents:] = state.age
        else:
            per_agent[:, :, 0] = state.readings
            per_agent[:, :, 1:] = state.positions
        if self.config.observe_found_count:
            obs[:, -1] = self.found_count(state)
        return obs

    def found_count(self, state: CoreState) -> np.ndarray:
        """Real sources found per episode (E,) int64 (the padding slots of maps with a varying
        count start found and are not counted)."""
        count = found_count(state.found)
        if self.padding is not None:
            count -= self.padding.sum(axis=1)[state.map_index]
        return count

    def own_view(self, state: CoreState, observation: np.ndarray, agent: int) -> np.ndarray:
        """The joint observation (E, obs_size) as drone ``agent`` sees it: its own entry is
        always current (a drone knows its cell and reading; only teammates' messages drop)."""
        if not self.config.faults.enabled:
            return observation.copy()
        n_agents = self.config.n_agents
        view = observation.copy()
        alive = state.alive[:, agent]
        start = agent * OBS_PER_AGENT
        view[:, start] = np.where(alive, state.readings[:, agent], FAILED_READING)
        view[:, start + 1 : start + OBS_PER_AGENT] = state.positions[:, agent]
        view[:, n_agents * (OBS_PER_AGENT + 1) + agent] = np.where(alive, 0, state.age[:, agent])
        return view

    def action_mask(self, state: CoreState) -> np.ndarray:
        """(E, N, A) bool: the moves that stay on the grid (and, with no-fly cells, out of them),
        A = 6, or 7 in the declare task (DECLARE is always allowed).
        A failed drone's row is unchanged: its actions are ignored, whatever they are."""
        if self.blocked is not None:
            return self._allowed[state.map_index[:, None], self.flat(state.positions)]
        return self.inside[self.flat(state.positions)]


def found_count(found: np.ndarray) -> np.ndarray:
    """Sources found per episode, (E,) int64, from the (E, M) mask (a loop over the few
    sources: NumPy's reductions over a short last axis are slow)."""
    count = found[:, 0].astype(np.int64)
    for m in range(1, found.shape[1]):
        count += found[:, m]
    return count
