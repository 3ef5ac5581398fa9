"""``plumetrace simulate``: one episode of a policy on one map, drawn as a 3-D trajectory figure
(PNG), an animated GIF of the swarm and, for the Bayesian planner, its belief; the episode's
record goes to episode.json, and with --html the interactive view (cli.view) to that file."""

from __future__ import annotations

import json
from pathlib import Path

from plumetrace.cli.common import (
    add_plume_arguments,
    add_policy_arguments,
    build_policy,
    check_writable_folder,
    dataset_from,
    plume_from,
    policy_name,
)
from plumetrace.envs.sensors import SENSOR_MODELS


def register(sub) -> None:
    p = sub.add_parser("simulate", help="run one episode and draw the swarm's paths (PNG + GIF)")
    add_episode_arguments(p)
    p.add_argument(
        "--out",
        default="out/simulate",
        metavar="FOLDER",
        help="FOLDER for trajectory.png, trajectory.gif, episode.json (default: out/simulate)",
    )
    p.add_argument(
        "--html",
        metavar="FILE",
        help="also write the interactive 3-D view of the episode to FILE (.html, one offline file; "
        "the [view] extra; docs/view.md)",
    )
    p.set_defaults(run=run)


def add_episode_arguments(p) -> None:
    """The arguments of one episode (policy, map or scenario, swarm, cap, seed, sensor, faults),
    shared by ``simulate`` and ``view``."""
    add_policy_arguments(p, exclusive=True)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--map", type=int, help="map id in the dataset")
    where.add_argument(
        "--scenario", metavar="FILE", help="scenario file (TOML with [[sources]]) or a map dataset file (.npz)"
    )
    p.add_argument("--dataset", metavar="FILE", help="map dataset file for --map (default: the paper dataset)")
    p.add_argument("--agents", type=int, default=2, help="drones N (default: 2)")
    p.add_argument("--max-steps", type=int, default=1000, help="step cap (default: 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start cells and noise (default: 0)")
    p.add_argument("--sensor", default="paper", choices=SENSOR_MODELS, help="sensor model (default: paper)")
    p.add_argument(
        "--faults",
        default="none",
        metavar="PROFILE",
        help="UAV faults: none (default), failures, blackouts, battery, harsh or a TOML file (docs/faults.md)",
    )
    add_plume_arguments(p)


def scenario_from(args):
    """The dataset, map id and label the arguments name: a scenario file, a dataset file's first
    map, or --map in --dataset (default: the paper dataset)."""
    if args.scenario:
        path = Path(args.scenario)
        if path.suffix == ".npz":
            return dataset_from(path)[0], 0, str(path)
        from plumetrace.scenarios.scenario_file import load_scenario

        return load_scenario(path), 0, str(path)
    dataset, label = dataset_from(args.dataset)
    return dataset, int(args.map), label


def episode_suite_from(args):
    """The scenario's dataset, its map id and the one-episode suite the arguments name (simulate,
    view)."""
    from plumetrace.evaluation.simulate import one_episode_suite

    dataset, map_id, label = scenario_from(args)
    settings = (args.agents, args.max_steps, args.seed, args.sensor, label, args.faults)
    return dataset, map_id, one_episode_suite(dataset, map_id, *settings, plume_from(args, dataset))


def simulate(args) -> dict[str, Path]:
    """Run the episode and write trajectory.png, trajectory.gif (belief.png) and episode.json to
    args.out, as one set (files.write_set): an interrupted or failed write leaves the previous
    run's set as it was, and episode.json is new only once the figures are."""
    from plumetrace.evaluation.simulate import simulate_episode
    from plumetrace.files import write_set
    from plumetrace.reports.trajectory import trajectory_animation, trajectory_figure

    check_writable_folder("simulate", args.out)
    html = getattr(args, "html", None)
    if html:
        from plumetrace.cli.view import check_html_out

        check_html_out("simulate --html", html)
    dataset, map_id, suite = episode_suite_from(args)
    policy, name = build_policy(args, suite, dataset), policy_name(args)
    if hasattr(policy, "record_belief"):  # the Bayesian planner: also draw its belief
        policy.record_belief = True
    if html:  # the view also shows what each drone read at each step: watch the steps
        from plumetrace.cli.view import Watch

        policy = watch = Watch(policy)
    episode = simulate_episode(policy, suite, dataset, name)
    results, path, found = episode.results, episode.path, episode.found
    out = Path(args.out)
    title = (
        f"{name} on map {map_id}: {'all found' if results.success[0] else 'not all found'} "
        f"in {int(results.steps[0])} steps (oracle {int(results.oracle_steps[0])})"
    )
    paths = {
        "episode": out / "episode.json",
        "figure": out / "trajectory.png",
        "animation": out / "trajectory.gif",
        "belief": out / "belief.png",
    }
    writers = {
        paths["episode"]: lambda tmp: Path(tmp).write_text(json.dumps(episode.record) + "\n", encoding="utf-8"),
        paths["figure"]: lambda tmp: trajectory_figure(
            dataset, map_id, path, found, out=tmp, title=title, puffs=episode.puffs
        ),
        paths["animation"]: lambda tmp: trajectory_animation(
            dataset, map_id, path, found, out=tmp, puffs=episode.puffs
        ),
    }
    if getattr(policy, "belief_history", None):
        from plumetrace.reports.belief import belief_figure

        writers[paths["belief"]] = lambda tmp: belief_figure(dataset, map_id, path, policy.belief_history, out=tmp)
    if html:
        from plumetrace.cli.view import trace_of
        from plumetrace.reports.view import episode_html

        paths["view"] = Path(html)
        page = episode_html(dataset, map_id, trace_of(watch, episode, name), title=title)
        writers[paths["view"]] = lambda tmp: Path(tmp).write_text(page, encoding="utf-8")
    stale = [] if paths["belief"] in writers else [paths.pop("belief")]  # an earlier planner run's belief
    write_set(writers, remove=stale)
    return {kind: paths[kind] for kind in ("figure", "animation", "belief", "view", "episode") if kind in paths}


def run(args) -> int:
    for kind, path in simulate(args).items():
        print(f"{kind}: {path}")
    return 0
