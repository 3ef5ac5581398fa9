"""``plumetrace simulate``: one episode of a policy on one map, drawn as a 3-D trajectory
figure (PNG) and an animated GIF of the swarm (reports.trajectory)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from plumetrace.envs.faults import draw_failure_steps, resolve_profile
from plumetrace.errors import check
from plumetrace.evaluation.runner import run_suite
from plumetrace.evaluation.suite import Suite, draw_starts
from plumetrace.files import write_text
from plumetrace.scenarios.dataset import MapDataset
from plumetrace.seeding import Streams


def one_episode_suite(dataset: MapDataset, map_id: int, n_agents: int, max_steps: int, seed: int,
                      sensor: str = "paper", label: str = "scenario", faults="none") -> Suite:
    """A one-episode suite on ``map_id``: start cells (off the no-fly cells), noise seed and the
    failure steps of ``faults`` (a profile name, TOML file or FaultConfig) from ``seed``."""
    dataset.check_map_id(map_id)
    check(isinstance(n_agents, int) and n_agents >= 1, f"agents {n_agents!r} must be an integer >= 1")
    check(isinstance(max_steps, int) and max_steps >= 1, f"max_steps {max_steps!r} must be an integer >= 1")
    profile, fault_config = resolve_profile(faults)
    check(fault_config.failures <= n_agents,
          f"fault profile {profile!r} fails {fault_config.failures} drones; the swarm has only {n_agents}")
    streams = Streams(seed)
    starts = draw_starts(dataset, np.array([map_id]), n_agents, streams.generator("starts"))
    noise_seed = streams.generator("noise").integers(0, 2**63 - 1, size=1, dtype=np.int64)
    fail_steps = (draw_failure_steps(fault_config, 1, n_agents, streams.generator("eval"))
                  if fault_config.enabled else None)
    return Suite(dataset_checksum=dataset.checksum(), dataset_label=label, map_ids=np.array([map_id]),
                 starts=starts, noise_seeds=noise_seed, max_steps=max_steps, n_agents=n_agents, sensor=sensor,
                 split="all", seed=seed, grid_shape=tuple(dataset.grid.shape), faults=fault_config,
                 fault_profile=profile if fault_config.enabled else "none", fail_steps=fail_steps)


def found_steps(path: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Step at which each source (M, 3) was first stood on after a move in ``path`` (T+1, N, 3); -1 never."""
    on = (path[1:, :, None, :] == cells[None, None]).all(-1).any(1)  # (T, M)
    return np.where(on.any(0), on.argmax(0) + 1, -1)


def _scenario(args) -> tuple[MapDataset, int, str]:
    from plumetrace.scenarios import default_dataset, load

    if args.scenario:
        path = Path(args.scenario)
        if path.suffix == ".npz":
            return load(path), 0, str(path)
        from plumetrace.scenarios.scenario_file import load_scenario

        return load_scenario(path), 0, str(path)
    dataset = load(args.dataset) if args.dataset else default_dataset()
    return dataset, int(args.map), args.dataset or "default"


def simulate(args) -> dict[str, Path]:
    """Run the episode and write trajectory.png, trajectory.gif and episode.json to args.out."""
    from plumetrace.reports.trajectory import trajectory_animation, trajectory_figure

    dataset, map_id, label = _scenario(args)
    suite = one_episode_suite(dataset, map_id, args.agents, args.max_steps, args.seed, args.sensor, label,
                              getattr(args, "faults", "none"))
    from plumetrace.evaluation.commands import _policy_from_args

    policy, name = _policy_from_args(args, suite, dataset)
    if hasattr(policy, "record_belief"):  # the Bayesian planner: also draw its belief
        policy.record_belief = True
    results = run_suite(policy, suite, dataset, progress=False, record_paths=True, name=name)
    path = results.paths[0]
    found = found_steps(path, dataset.cells[map_id])
    out = Path(args.out)
    title = (f"{name} on map {map_id}: {'all found' if results.success[0] else 'not all found'} "
             f"in {int(results.steps[0])} steps (oracle {int(results.oracle_steps[0])})")
    paths = {"figure": trajectory_figure(dataset, map_id, path, found, out=out / "trajectory.png", title=title),
             "animation": trajectory_animation(dataset, map_id, path, found, out=out / "trajectory.gif")}
    record = {"policy": name, "map_id": map_id, "dataset": label, "success": bool(results.success[0]),
              "steps": int(results.steps[0]), "oracle_steps": int(results.oracle_steps[0]),
              "reward": float(results.reward[0]), "found_steps": found.tolist(), "path": path.tolist()}
    if suite.faults.enabled:
        record.update(faults=suite.fault_profile, fail_steps=suite.fail_steps[0].tolist(),
                      alive=int(results.alive[0]), collisions=int(results.collisions[0]), moves=int(results.moves[0]))
    if getattr(policy, "belief_history", None):
        from plumetrace.reports.belief import belief_figure

        paths["belief"] = belief_figure(dataset, map_id, path, policy.belief_history, out=out / "belief.png")
    paths["episode"] = out / "episode.json"
    write_text(paths["episode"], json.dumps(record) + "\n")
    return paths
