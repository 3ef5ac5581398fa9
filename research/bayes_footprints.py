"""Where a source can show at all: per map, the cells at which a reading could reveal each
source (why the realistic sensor's search is a blind one). A research script: it carries its own
sweep planner (numba) to estimate what a search planned in advance could achieve.

    .venv/bin/python research/bayes_footprints.py                      # the test maps
    .venv/bin/python research/bayes_footprints.py --dataset wind90.npz --split test
    .venv/bin/python research/bayes_footprints.py --bayes 500 --quiet  # the planner's paths, localization free

A cell can reveal source s when a reading there can be positive (paper sensor: its true
concentration C > 0; realistic sensor: C >= floor / (1 + 0.10 x 6), the floor being 1e-3 of the
map's largest C and the noise at most k = 0.10 times a draw capped at 6, from the sensor model
``SensorConfig.named``) and s makes at least ``--share`` of C there (5 %: the paper noise's
lower level; a smaller share hides in the noise of the other source's plume); the source's own
cell always counts (a drone on it finds it). Prints per map the two counts, and the mean of the
smaller one: the cells a searcher must hit, out of the grid's, before it learns anything of the
harder source.

``--floor``: a lower bound on the mean steps of any searcher that learns of the harder source
only by hitting one of those cells (the realistic sensor: a zero rules out only the hypotheses
whose cells it hits; not the paper sensor, whose exact zeros rule out whole upwind cones). Over
the dataset's maps, p_c = P(cell c can reveal the harder source). N drones have stood on at most
N (t + 1) cells after t steps, so P(T > t) >= 1 - (the sum of the N (t + 1) largest p_c), and
E[T] >= the sum over t of that. Use many maps (``plumetrace maps generate --n-maps 2000``): with
few, a handful of cells covers them all and the bound says little. The bound double-counts maps
whose cells overlap, so it is loose; ``--floor`` also prints the same sum for a greedy cover (each
next cell the one that reveals the most maps not yet revealed): what a searcher that could jump
to any cell would need, an estimate (greedy is within 1 - 1/e of the best cover), and the first
cells that cover picks.

``--sweep K --prior maps2000.npz``: what a sweep achieves when it can only be planned in advance
(the realistic sensor before a drone reads a source's footprint: every reading is a zero, so
nothing adapts the search). N drones from K random start sets fly a path planned against the
footprints of the prior dataset's maps (``sweep``: each drone in turn heads for the cell that
reveals the most prior footprints not yet revealed, per moves ** 0.5, a goal kept while it is
unvisited unless another is 1.25x better; every unvisited cell also weighs ``--fallback``, so
that once the prior's footprints are all read the sweep covers the nearest cells next instead
of stalling). On the maps evaluated, a source counts as found when its footprint is first read
plus the moves from there to it, as if it were located at once and the drone never left the
sweep (``sweep_find_step``). So the estimate is optimistic about the localization and
pessimistic in that the path is greedy; it says what a searcher that sweeps as the maps'
distribution suggests would need, not what any searcher needs. ``--rollout H`` takes the
greedy path's myopia out of that: each move is the one of the six after which the greedy sweep,
followed for H more joint steps, reads the prior footprints soonest (``rollout_sweep``; one step
of policy improvement, numba). The sweep also ignores what a positive reading of the first
source says about the second; by the sources' independence that is little beyond its zeros.
A footprint is where a reading *could* be positive; ``--readings`` counts it as read only where
the sensor model does read positive along the trail (its noise, floor and misses; the realistic
sensor's footprint edges lie near the floor, where most readings are zeros).

``--bayes E``: the Bayesian planner's own paths on the first E episodes of the default suite,
scored as the sweep is (``free_localization``): what the planner pays to locate a source after
reading its footprint is the rest of its steps.
"""

from __future__ import annotations

import argparse

import numba
import numpy as np


def footprints(dataset, map_id: int, sensor: str, share: float) -> list[np.ndarray]:
    """Flat indices of the cells that can reveal each source of the map (see the module docstring)."""
    from plumetrace.envs.sensors import Z_BOUND, SensorConfig
    from plumetrace.physics.plume import single_plume

    model = SensorConfig.named(sensor)
    x, y, z = dataset.grid.points()
    fields = [
        single_plume(s, x, y, z, dataset.config.scheme, dataset.config.wind_direction).ravel()
        for s in dataset.sources(map_id)
    ]
    total = np.sum(fields, axis=0)
    floor = max(model.detection_floor, model.relative_floor * total.max()) / (1 + model.noise_high * float(Z_BOUND))
    readable = (total > 0) & (total >= floor)
    own_cells = np.ravel_multi_index(tuple(dataset.cells[map_id].T), dataset.grid.shape)
    out = []
    for c, cell in zip(fields, own_cells):
        seen = readable & (c > 0) & (c >= share * total)
        seen[cell] = True  # a drone on it finds it
        out.append(np.flatnonzero(seen))
    return out


def hitting_floor(cells: list[np.ndarray], n_cells: int, n_agents: int) -> float:
    """Lower bound on E[T] (see the module docstring) from per-map sets of revealing cells
    (a list of flat index arrays)."""
    p = np.zeros(n_cells)
    for c in cells:
        p[c] += 1.0 / len(cells)
    return expected_steps(np.minimum(np.cumsum(np.sort(p)[::-1]), 1.0), n_agents)


def greedy_cover(cells: list[np.ndarray], n_cells: int) -> tuple[np.ndarray, list[int]]:
    """Share of maps revealed after k greedily chosen cells (k = 1, 2, ...) and the cells."""
    hits = [[] for _ in range(n_cells)]
    for i, c in enumerate(cells):
        for x in c:
            hits[x].append(i)
    hits = [np.array(h, np.int64) for h in hits]
    revealed = np.zeros(len(cells), bool)
    share, chosen = [], []
    while not revealed.all():
        gain = np.array([(~revealed[h]).sum() for h in hits])
        c = int(gain.argmax())
        revealed[hits[c]] = True
        share.append(revealed.mean())
        chosen.append(c)
    return np.array(share), chosen


def expected_steps(covered: np.ndarray, n_agents: int) -> float:
    """Sum over t of P(T > t) >= 1 - covered[N (t + 1) - 1] (covered: share after k cells)."""
    steps = np.arange(len(covered) // n_agents + 1)
    k = np.minimum(n_agents * (steps + 1), len(covered)) - 1
    return float(np.clip(1.0 - covered[k], 0.0, None).sum())


def sweep(
    prior: list[np.ndarray],
    shape,
    starts: np.ndarray,
    steps: int,
    power: float = 0.5,
    commitment: float = 1.25,
    fallback: float = 1e-3,
) -> np.ndarray:
    """Flat cells (steps + 1, N) read by N drones starting at ``starts`` (N, 3) on a sweep
    planned against the footprints ``prior`` (flat index arrays; see the module docstring);
    ``fallback``: the weight every unvisited cell has besides them."""
    return rollout_sweep(prior, shape, starts, steps, -1, power, commitment, fallback)


def rollout_sweep(
    prior: list[np.ndarray],
    shape,
    starts: np.ndarray,
    steps: int,
    horizon: int,
    power: float = 0.5,
    commitment: float = 1.25,
    fallback: float = 1e-3,
) -> np.ndarray:
    """Like ``sweep``, but each drone's move is the one of its (up to) six moves after which
    the greedy sweep, followed for ``horizon`` more joint steps, reveals the prior footprints
    soonest (the least sum of their hit times, a footprint not hit counting as hit just after
    the horizon): one step of policy improvement over the greedy path (rollout), each move at
    least as good as the greedy one by that measure. ``horizon`` < 0: the greedy sweep."""
    shape = tuple(int(v) for v in shape)
    n_cells = int(np.prod(shape))
    coords = np.stack(np.unravel_index(np.arange(n_cells), shape), axis=-1).astype(np.int64)
    sizes = np.array([len(c) for c in prior], np.int64)
    fp_ptr = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    fp_cells = np.concatenate(prior).astype(np.int64)
    owner = np.repeat(np.arange(len(prior), dtype=np.int64), sizes)
    order = np.argsort(fp_cells, kind="stable")
    cell_ptr = np.concatenate([[0], np.cumsum(np.bincount(fp_cells, minlength=n_cells))]).astype(np.int64)
    trail = np.zeros((steps + 1, len(starts)), np.int64)
    _rollout_sweep(
        np.array(starts, np.int64),
        coords,
        np.array(shape, np.int64),
        cell_ptr,
        owner[order],
        fp_ptr,
        fp_cells,
        int(steps),
        int(horizon),
        float(power),
        float(commitment),
        float(fallback),
        trail,
    )
    return trail


@numba.njit
def _read(cell, t, weight, alive, visited, cell_ptr, cell_fps, fp_ptr, fp_cells, end):
    """Read a (zero) at cell at time t; returns the gain sum(end - t) over the footprints it hits."""
    visited[cell] = True
    gain = 0.0
    for k in range(cell_ptr[cell], cell_ptr[cell + 1]):
        i = cell_fps[k]
        if alive[i]:
            alive[i] = False
            gain += end - t
            for j in range(fp_ptr[i], fp_ptr[i + 1]):
                weight[fp_cells[j]] -= 1.0
    return gain


@numba.njit
def _greedy_goal(p, goal, weight, visited, coords, power, commitment, fallback):
    best, g = -1.0, -1
    for c in range(coords.shape[0]):
        if visited[c]:
            continue
        d = abs(coords[c, 0] - p[0]) + abs(coords[c, 1] - p[1]) + abs(coords[c, 2] - p[2])
        v = (weight[c] + fallback) / max(d, 1) ** power
        if c == goal:
            v *= commitment
        if v > best:
            best, g = v, c
    return g


@numba.njit
def _step_towards(p, g, coords):
    axis, gap = 0, 0
    for k in range(3):
        if abs(coords[g, k] - p[k]) > abs(gap):
            axis, gap = k, coords[g, k] - p[k]
    if gap != 0:
        p[axis] += 1 if gap > 0 else -1


@numba.njit
def _flat(p, shape):
    return (p[0] * shape[1] + p[1]) * shape[2] + p[2]


@numba.njit
def _rollout_sweep(
    pos, coords, shape, cell_ptr, cell_fps, fp_ptr, fp_cells, steps, horizon, power, commitment, fallback, trail
):
    n_cells, N = coords.shape[0], pos.shape[0]
    weight = np.zeros(n_cells)
    for j in range(fp_cells.shape[0]):
        weight[fp_cells[j]] += 1.0
    alive = np.ones(fp_ptr.shape[0] - 1, np.bool_)
    visited = np.zeros(n_cells, np.bool_)
    goals = np.full(N, -1, np.int64)
    for a in range(N):
        trail[0, a] = _flat(pos[a], shape)
        _read(trail[0, a], 0, weight, alive, visited, cell_ptr, cell_fps, fp_ptr, fp_cells, 0.0)
    moves = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    for t in range(1, steps + 1):
        end = float(t + horizon + 1)
        for a in range(N):
            g0 = _greedy_goal(pos[a], goals[a], weight, visited, coords, power, commitment, fallback)
            greedy = pos[a].copy()
            if g0 >= 0:
                _step_towards(greedy, g0, coords)
            best_cell, best_gain, best_goal = greedy.copy(), -1.0, g0
            for m in range(-1, 6 if horizon >= 0 else -1):  # -1: the greedy move, first, so that it wins ties
                cand = greedy.copy() if m < 0 else pos[a] + moves[m]
                if m >= 0 and ((cand < 0).any() or (cand >= shape).any() or (cand == greedy).all()):
                    continue
                w, al, vi, ps, gs = weight.copy(), alive.copy(), visited.copy(), pos.copy(), goals.copy()
                ps[a] = cand
                gs[a] = g0 if m < 0 else -1  # a move off the greedy path drops its goal
                gain = _read(_flat(cand, shape), t, w, al, vi, cell_ptr, cell_fps, fp_ptr, fp_cells, end)
                for s in range(horizon + 1):
                    for b in range(N):
                        if s == 0 and b <= a:
                            continue
                        g = _greedy_goal(ps[b], gs[b], w, vi, coords, power, commitment, fallback)
                        gs[b] = g
                        if g >= 0:
                            _step_towards(ps[b], g, coords)
                        gain += _read(_flat(ps[b], shape), t + s, w, al, vi, cell_ptr, cell_fps, fp_ptr, fp_cells, end)
                if gain > best_gain:
                    best_gain, best_cell, best_goal = gain, cand.copy(), g0 if m < 0 else -1
            pos[a] = best_cell
            goals[a] = best_goal
            trail[t, a] = _flat(pos[a], shape)
            _read(trail[t, a], t, weight, alive, visited, cell_ptr, cell_fps, fp_ptr, fp_cells, end)
    return trail


def positive_readings(dataset, map_id: int, sensor: str, trail: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(steps + 1, N) bool: which readings along a trail of flat cells the sensor model reads as
    positive on the map (its noise with one k for the episode, its floor and its misses)."""
    from plumetrace.envs.sensors import SensorConfig

    model = SensorConfig.named(sensor)
    field = dataset.fields[map_id].reshape(-1).astype(np.float64)
    steps = trail.shape[0]
    k = np.full(steps, model.draw_noise_level(1, rng)[0])
    return model.read(field[trail], k, np.full(steps, field.max()), rng) > 0


def sweep_find_step(
    trail: np.ndarray, footprint: np.ndarray, source: np.ndarray, shape, positive: np.ndarray | None = None
) -> float:
    """The step a source is reached on a sweep's trail (steps + 1, N) if it is located when its
    footprint (flat cells) is first read: that step plus the moves from there to the source
    cell (3,); inf if the trail never reads it. ``positive`` (steps + 1, N): only readings
    that are positive count, besides standing on the source cell (a find)."""
    read = np.isin(trail, footprint)
    if positive is not None:
        read &= positive | (trail == np.ravel_multi_index(tuple(source), tuple(shape)))
    if not read.any():
        return float("inf")
    t = int(np.flatnonzero(read.any(axis=1))[0])
    cells = trail[t][read[t]]
    moves = np.abs(np.stack(np.unravel_index(cells, tuple(shape)), axis=-1) - source).sum(axis=1)
    return float(t + moves.min())


def free_localization(dataset, res, sensor: str) -> dict:
    """The planner's own paths scored as ``--sweep`` scores a sweep: each source found when its
    footprint is first read plus the moves from there to it (localization at no cost), an
    episode done at the later of its sources; ``read``: wherever a reading could be positive,
    ``positive``: where the sensor model reads positive (simulated along the path, seed 0).
    Mean over the successful episodes."""
    shape, rng, cache = dataset.grid.shape, np.random.default_rng(0), {}
    read, positive = [], []
    for path, m, ok in zip(res.paths, res.map_ids, res.success):
        if not ok:
            continue
        m = int(m)
        if m not in cache:
            cache[m] = footprints(dataset, m, sensor, 0.05)
        flat = np.ravel_multi_index(tuple(np.moveaxis(path, -1, 0)), shape)  # (T + 1, N)
        pos = positive_readings(dataset, m, sensor, flat, rng)
        read.append(max(sweep_find_step(flat, c, s, shape) for c, s in zip(cache[m], dataset.cells[m])))
        positive.append(max(sweep_find_step(flat, c, s, shape, pos) for c, s in zip(cache[m], dataset.cells[m])))
    return {
        "read": float(np.mean(read)),
        "positive": float(np.mean(positive)),
        "found": float(np.mean(res.steps[res.success.astype(bool)])),
    }


def parse_args(p: argparse.ArgumentParser) -> argparse.Namespace:
    p.add_argument("--dataset", help="a map dataset file (default: the paper dataset)")
    p.add_argument("--split", default="test", choices=("train", "test", "all"))
    p.add_argument("--share", type=float, default=0.05, help="share of the concentration a source must make (0.05)")
    p.add_argument("--floor", action="store_true", help="also print the hitting bound (see above) for --agents drones")
    p.add_argument("--agents", type=int, default=2)
    p.add_argument("--quiet", action="store_true", help="no per-map table")
    p.add_argument(
        "--sweep",
        type=int,
        default=0,
        metavar="K",
        help="also print the sweep estimate (see above) over K random start sets",
    )
    p.add_argument(
        "--prior", help="the map dataset file the sweep is planned against (--sweep; e.g. 2,000 generated maps)"
    )
    p.add_argument("--prior-maps", type=int, default=1000, help="its first maps used (1000)")
    p.add_argument("--sensor", default="realistic", choices=("paper", "realistic"), help="for --sweep and --bayes")
    p.add_argument("--steps", type=int, default=1000, help="the sweep's length (--sweep; the episode cap)")
    p.add_argument(
        "--rollout",
        type=int,
        default=0,
        metavar="H",
        help="--sweep: each move by rollout of the greedy sweep over H joint steps (0: greedy)",
    )
    p.add_argument(
        "--readings",
        action="store_true",
        help="--sweep: a footprint counts as read only where the sensor model reads positive "
        "(its noise, floor and misses), not wherever a reading could be positive",
    )
    p.add_argument(
        "--fallback",
        type=float,
        default=1e-3,
        help="--sweep: weight of every unvisited cell besides the prior footprints, so that a sweep "
        "that has read them all covers the nearest cells next (1e-3; 0: none)",
    )
    p.add_argument(
        "--bayes",
        type=int,
        default=0,
        metavar="E",
        help="also score the Bayesian planner's paths on the default suite's first E episodes",
    )
    args = p.parse_args()
    if args.sweep and not args.prior:
        p.error("--sweep needs --prior (a map dataset file to plan the sweep against)")
    for name in ("sweep", "prior_maps", "steps", "rollout", "fallback", "bayes"):
        if getattr(args, name) < (1 if name in ("prior_maps", "steps") else 0):
            p.error(
                f"--{name.replace('_', '-')} {getattr(args, name)} must be >= "
                f"{1 if name in ('prior_maps', 'steps') else 0}"
            )
    return args


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    args = parse_args(p)

    from plumetrace.errors import PlumetraceError
    from plumetrace.scenarios import default_dataset, load

    try:  # a missing or malformed file: a one-line usage error
        dataset = load(args.dataset) if args.dataset else default_dataset()
        prior_set = load(args.prior) if args.sweep else None
    except PlumetraceError as exc:
        p.error(str(exc))
    maps = dataset.split_ids(args.split)
    print_footprints(args, dataset, maps)
    if args.sweep:
        print_sweep(args, dataset, prior_set, maps)
    if args.bayes:
        print_planner(args, dataset)


def print_footprints(args, dataset, maps) -> None:
    """The per-map table and the harder source's footprint size per sensor (with the bounds)."""
    if not args.quiet:
        print("| map | paper: cells per source | realistic: cells per source |\n|---:|---|---|")
    harder = {"paper": [], "realistic": []}
    for m in maps:
        row = {}
        for sensor in harder:
            row[sensor] = footprints(dataset, int(m), sensor, args.share)
            harder[sensor].append(min(row[sensor], key=len))
        if not args.quiet:
            print(f"| {int(m)} | {[len(c) for c in row['paper']]} | {[len(c) for c in row['realistic']]} |")
    cells = dataset.grid.n_cells
    for sensor, sets in harder.items():
        sizes = [len(c) for c in sets]
        line = (
            f"{sensor}: the harder source shows at {np.mean(sizes):.1f} of {cells} cells on average "
            f"(median {np.median(sizes):.0f}, {len(sizes)} maps)"
        )
        if args.floor:
            share, chosen = greedy_cover(sets, cells)
            first = [tuple(int(v) for v in np.unravel_index(c, dataset.grid.shape)) for c in chosen[:8]]
            line += (
                f"; N = {args.agents}: hitting bound {hitting_floor(sets, cells, args.agents):.1f} steps, "
                f"greedy cover {expected_steps(share, args.agents):.1f} steps ({len(chosen)} cells reveal "
                f"every map; the first: {first})"
            )
        print(line)


def print_sweep(args, dataset, prior_set, maps) -> None:
    """The sweep estimate over ``--sweep`` random start sets (see the module docstring)."""
    prior = [
        c
        for m in prior_set.split_ids("all")[: args.prior_maps]
        for c in footprints(prior_set, int(m), args.sensor, args.share)
    ]
    rng, noise = np.random.default_rng(0), np.random.default_rng(1)
    shape, cells = dataset.grid.shape, dataset.grid.n_cells
    evaluated = {int(m): footprints(dataset, int(m), args.sensor, args.share) for m in maps}
    first, both = [], []
    for _ in range(args.sweep):
        starts = np.stack(np.unravel_index(rng.integers(0, cells, args.agents), shape), axis=-1)
        trail = (
            rollout_sweep(prior, shape, starts, args.steps, args.rollout, fallback=args.fallback)
            if args.rollout
            else sweep(prior, shape, starts, args.steps, fallback=args.fallback)
        )
        for m in maps:
            positive = positive_readings(dataset, int(m), args.sensor, trail, noise) if args.readings else None
            at = [
                sweep_find_step(trail, c, src, shape, positive) for c, src in zip(evaluated[int(m)], dataset.cells[m])
            ]
            first.append(min(at))
            both.append(max(at))
    first, both = np.array(first), np.array(both)
    done = np.isfinite(both)
    kind = f"rollout sweep (horizon {args.rollout})" if args.rollout else "sweep"
    kind += ", simulated readings" if args.readings else ""
    print(
        f"{args.sensor} {kind} ({len(prior)} prior footprints, {args.sweep} start sets x {len(maps)} maps, "
        f"N = {args.agents}): first source reached at {first[np.isfinite(first)].mean():.1f} steps, both at "
        f"{both[done].mean():.1f} (median {np.median(both):.0f}); {100 * (~done).mean():.1f} % not within "
        f"{args.steps} steps, {np.minimum(both, args.steps).mean():.1f} counting those as {args.steps}"
    )


def print_planner(args, dataset) -> None:
    """``free_localization`` of the Bayesian planner on the default suite's first ``--bayes``
    episodes (``--agents``, ``--sensor``)."""
    from plumetrace.evaluation.runner import run_suite, suite_task
    from plumetrace.evaluation.suite import make_suite
    from plumetrace.policies.bayes import BayesPolicy

    suite = make_suite(dataset, n_episodes=args.bayes, n_agents=args.agents, sensor=args.sensor)
    res = run_suite(BayesPolicy(suite_task(suite, dataset)), suite, dataset, progress=False, record_paths=True)
    print(
        f"the Bayesian planner's paths ({args.sensor}, {res.n_episodes} episodes, N = {args.agents}): "
        + ", ".join(f"{k} {v:.1f}" for k, v in free_localization(dataset, res, args.sensor).items())
    )


if __name__ == "__main__":
    main()
