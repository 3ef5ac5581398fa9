"""``plumetrace view``: one episode of a policy on one map as an interactive 3-D view, one
self-contained HTML file that opens offline in a browser (reports.view; the [view] extra).

It takes simulate's episode arguments and writes only the page. ``Watch`` (used by ``simulate
--html`` too) records, around any policy, what the page shows beyond the path: each drone's
reading and whether it flies at every step, and the moving plume's puffs; it changes nothing
the policy or the runner does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plumetrace.errors import check


def register(sub) -> None:
    from plumetrace.cli.simulate import add_episode_arguments

    p = sub.add_parser(
        "view",
        help="run one episode and write its interactive 3-D view (one offline HTML file)",
        description="Run one episode (the arguments of `plumetrace simulate`) and write its interactive "
        "3-D view: the plume, sources, wind, no-fly cells, the drones' paths with a time slider and play "
        "button, each drone's reading per step, found events and failures, for --policy bayes the "
        "planner's belief per step and, with --plume puff, the live puffs of each step. One self-contained "
        "HTML file (plotly.js embedded; docs/view.md).",
    )
    add_episode_arguments(p)
    p.add_argument("--out", default="out/view.html", metavar="FILE", help="the page (default: out/view.html)")
    p.add_argument(
        "--top-cells",
        type=int,
        default=48,
        metavar="K",
        help="belief cells drawn per step, the most probable (default: 48)",
    )
    p.set_defaults(run=run)


def check_html_out(flag: str, out: str) -> None:
    """``out`` names an .html file that can be written: checked before any work."""
    from plumetrace.extras import require

    require("plotly", "view", flag)
    path = Path(out)
    check(path.suffix.lower() in (".html", ".htm"), f"{flag} {out!r} must name an .html file")
    check(not path.is_dir(), f"{flag} {out!r} is a folder; it must name an .html file")


class Watch:
    """A policy seen from outside: every attribute is the wrapped policy's (read and set), and
    ``act`` records the core's state before passing the call on. After the run, ``finish()``
    adds the state after the last step. One episode (row 0) is recorded."""

    def __init__(self, policy):
        object.__setattr__(self, "_policy", policy)
        object.__setattr__(self, "_seen", {"readings": [], "alive": [], "puffs": []})
        object.__setattr__(self, "_state", None)

    def __getattr__(self, name):
        return getattr(object.__getattribute__(self, "_policy"), name)

    def __setattr__(self, name, value):
        setattr(object.__getattribute__(self, "_policy"), name, value)

    def act(self, observation, state, episode_start, env_state=None):
        if env_state is not None:
            object.__setattr__(self, "_state", env_state)
            self._see(env_state)
        return object.__getattribute__(self, "_policy").act(observation, state, episode_start, env_state)

    def _see(self, env_state) -> None:
        seen = object.__getattribute__(self, "_seen")
        seen["readings"].append(np.asarray(env_state.readings[0], dtype=np.float64).copy())
        alive = getattr(env_state, "alive", None)
        seen["alive"].append(None if alive is None else np.asarray(alive[0], dtype=bool).copy())
        puffs = getattr(env_state, "puffs", None)
        seen["puffs"].append(None if puffs is None else _live_puffs(puffs))

    def finish(self) -> dict:
        """What was recorded, with the state after the last step: readings (T+1, N), alive
        (T+1, N) or None, puffs (a list per step) or None."""
        state = object.__getattribute__(self, "_state")
        seen = object.__getattribute__(self, "_seen")
        if state is not None and len(seen["readings"]) and seen.get("finished") is None:
            self._see(state)
            seen["finished"] = True
        if not seen["readings"]:
            return {"readings": None, "alive": None, "puffs": None}
        alive = None if any(a is None for a in seen["alive"]) else np.stack(seen["alive"])
        puffs = None if any(p is None for p in seen["puffs"]) else list(seen["puffs"])
        return {"readings": np.stack(seen["readings"]), "alive": alive, "puffs": puffs}


def _live_puffs(puffs) -> np.ndarray:
    """Episode 0's live puffs as (P, 4): x, y, height (metres) and grams."""
    alive = np.asarray(puffs.alive[0], dtype=bool)
    height = np.broadcast_to(np.asarray(puffs.source_h[0], dtype=np.float64)[:, None], alive.shape)
    columns = (puffs.x[0], puffs.y[0], height, puffs.mass[0])
    return np.stack([np.asarray(c, dtype=np.float64)[alive] for c in columns], axis=1)


def _fit(values, steps: int):
    """Per-step records cut or padded (the last repeated) to the path's ``steps`` rows."""
    if values is None or len(values) == 0:
        return None
    values = list(values)[:steps]
    return values + [values[-1]] * (steps - len(values))


def trace_of(watch: Watch, episode, name: str):
    """The reports.view EpisodeTrace of a watched episode (cli.simulate's EpisodeRun)."""
    from plumetrace.reports.view import EpisodeTrace

    seen = watch.finish()
    path = np.asarray(episode.path)
    steps = path.shape[0]
    readings, alive = _fit(seen["readings"], steps), _fit(seen["alive"], steps)
    belief = getattr(watch, "belief_history", None) or None
    return EpisodeTrace(
        path=path,
        found_steps=np.asarray(episode.found),
        readings=None if readings is None else np.stack(readings),
        alive=None if alive is None else np.stack(alive),
        belief=belief,
        puffs=_fit(seen["puffs"], steps),
        policy=name,
    )


def view(args) -> Path:
    """Run the episode and write the page; returns its Path."""
    from plumetrace.cli.common import build_policy, policy_name
    from plumetrace.cli.simulate import episode_suite_from
    from plumetrace.evaluation.simulate import simulate_episode
    from plumetrace.reports.view import write_episode_view

    check_html_out("view --out", args.out)
    check(
        isinstance(args.top_cells, int) and args.top_cells >= 1,
        f"--top-cells {args.top_cells!r} must be an integer >= 1",
    )
    dataset, map_id, suite = episode_suite_from(args)
    policy, name = build_policy(args, suite, dataset), policy_name(args)
    if hasattr(policy, "record_belief"):  # the Bayesian planner: also show its belief
        policy.record_belief = True
    watch = Watch(policy)
    episode = simulate_episode(watch, suite, dataset, name)
    results = episode.results
    title = (
        f"{name} on map {map_id}: {'all found' if results.success[0] else 'not all found'} "
        f"in {int(results.steps[0])} steps (oracle {int(results.oracle_steps[0])})"
        + ("" if suite.puffs is None else f", moving plume (meander {suite.puffs.meander:g} deg)")
    )
    return write_episode_view(args.out, dataset, map_id, trace_of(watch, episode, name), title, args.top_cells)


def run(args) -> int:
    from plumetrace.reports.view import describe

    print(f"view: {describe(view(args))}")
    return 0
