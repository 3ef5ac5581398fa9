"""One episode of a policy on one map, with the swarm's path recorded: the suite of that one
episode, the run and its record (what ``plumetrace simulate`` draws and writes to episode.json)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from plumetrace.envs.faults import draw_failure_steps, resolve_profile
from plumetrace.envs.moving import puff_track
from plumetrace.errors import check, check_sizes
from plumetrace.evaluation.runner import EpisodeResults, run_suite
from plumetrace.evaluation.suite import Suite, draw_starts
from plumetrace.physics.puffs import PuffConfig
from plumetrace.scenarios.dataset import MapDataset
from plumetrace.seeding import Streams


def one_episode_suite(
    dataset: MapDataset,
    map_id: int,
    n_agents: int,
    max_steps: int,
    seed: int,
    sensor: str = "paper",
    label: str = "scenario",
    faults="none",
    puffs: PuffConfig | None = None,
) -> Suite:
    """A one-episode suite on ``map_id``: start cells (off the no-fly cells), noise seed and the
    failure steps of ``faults`` (a profile name, TOML file or FaultConfig) from ``seed``, on the
    moving plume ``puffs`` (None: steady)."""
    dataset.check_map_id(map_id)
    check(isinstance(n_agents, int) and n_agents >= 1, f"agents {n_agents!r} must be an integer >= 1")
    check(isinstance(max_steps, int) and max_steps >= 1, f"max_steps {max_steps!r} must be an integer >= 1")
    check(n_agents <= dataset.grid.n_cells, f"agents {n_agents} exceed the grid's {dataset.grid.n_cells} cells")
    # the recorded path (int64 cells) and the runner's per-step arrays of the one episode
    check_sizes(
        {"agents": n_agents, "max_steps": max_steps},
        lambda agents, max_steps: float(max_steps + 1) * agents * 3 * 8 * 4 + agents * dataset.grid.n_cells,
    )
    profile, fault_config = resolve_profile(faults)
    check(
        fault_config.failures <= n_agents,
        f"fault profile {profile!r} fails {fault_config.failures} drones; the swarm has only {n_agents}",
    )
    streams = Streams(seed)
    starts = draw_starts(dataset, np.array([map_id]), n_agents, streams.generator("starts"))
    noise_seed = streams.generator("noise").integers(0, 2**63 - 1, size=1, dtype=np.int64)
    fail_steps = (
        draw_failure_steps(fault_config, 1, n_agents, streams.generator("eval")) if fault_config.enabled else None
    )
    return Suite(
        dataset_checksum=dataset.checksum(),
        dataset_label=label,
        map_ids=np.array([map_id]),
        starts=starts,
        noise_seeds=noise_seed,
        max_steps=max_steps,
        n_agents=n_agents,
        sensor=sensor,
        split="all",
        seed=seed,
        grid_shape=tuple(dataset.grid.shape),
        faults=fault_config,
        fault_profile=profile if fault_config.enabled else "none",
        fail_steps=fail_steps,
        puffs=puffs,
    )


def found_steps(path: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Step at which each source (M, 3) was first stood on after a move in ``path`` (T+1, N, 3); -1 never."""
    on = (path[1:, :, None, :] == cells[None, None]).all(-1).any(1)  # (T, M)
    return np.where(on.any(0), on.argmax(0) + 1, -1)


class EpisodeRun(NamedTuple):
    """One recorded episode: the runner's results, the path (T+1, N, 3), the step each source was
    found at (-1 never), the episode's record (a JSON-ready dict) and, on a moving plume, the live
    puffs' centres (K_t, 3) metres at each step (None on the steady plume)."""

    results: EpisodeResults
    path: np.ndarray
    found: np.ndarray
    record: dict
    puffs: list | None = None


def simulate_episode(policy, suite: Suite, dataset: MapDataset, name: str) -> EpisodeRun:
    """Run the one episode of ``suite`` with its path recorded."""
    map_id = int(suite.map_ids[0])
    results = run_suite(policy, suite, dataset, progress=False, record_paths=True, name=name)
    path = results.paths[0]
    found = found_steps(path, dataset.cells[map_id])
    record = {
        "policy": name,
        "map_id": map_id,
        "dataset": suite.dataset_label,
        "success": bool(results.success[0]),
        "steps": int(results.steps[0]),
        "oracle_steps": int(results.oracle_steps[0]),
        "reward": float(results.reward[0]),
        "found_steps": found.tolist(),
        "path": path.tolist(),
    }
    if suite.puffs is not None:
        record["plume"] = {"model": "puff", "meander": suite.puffs.meander}
    if suite.faults.enabled:
        record.update(
            faults=suite.fault_profile,
            fail_steps=suite.fail_steps[0].tolist(),
            alive=int(results.alive[0]),
            collisions=int(results.collisions[0]),
            moves=int(results.moves[0]),
        )
    puffs = None
    if suite.puffs is not None:  # the puffs do not depend on the drones: replay them from the seed
        puffs = puff_track(dataset, map_id, suite.puffs, int(suite.noise_seeds[0]), len(path) - 1)
    return EpisodeRun(results, path, found, record, puffs)
