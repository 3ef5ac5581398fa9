"""Trajectory figures in the style of the paper's Fig. 5: the swarm's 3-D paths over the plume.

Stable entry points (``plumetrace simulate`` calls them):

    rec = record_episode(core, actions_or_callback, seed=0)          # paths (T+1, N, 3) cells
    trajectory_figure(dataset, map_id, rec.paths, rec.found_steps, out="episode.png")
    trajectory_animation(dataset, map_id, rec.paths, rec.found_steps, out="episode.gif")

``paths`` are cell coordinates (i, j, k) per step and agent, the start included; ``found_steps``
gives, per source of the map, the step at which it was first found (-1 or None: never). The
plume is drawn as a faint scatter coloured by log10 concentration (with a colour bar), sources
as stars (green once found), paths coloured by agent (or by time, ``colour_by="time"``) in the
one drone palette (envs.render.agent_colour), and the wind as an arrow on the ground with its
heading.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plumetrace.envs import render as draw
from plumetrace.errors import check
from plumetrace.files import atomic_write
from plumetrace.scenarios.dataset import MapDataset


@dataclass(frozen=True)
class Recording:
    """One recorded episode (n_envs = 1) of the core."""

    map_id: int
    """Dataset id of the episode's map."""
    paths: np.ndarray
    """(T+1, N, 3) int64 cells, the start first."""
    readings: np.ndarray
    """(T+1, N) sensor readings at those cells."""
    rewards: np.ndarray
    """(T,) reward of each joint step."""
    found_steps: np.ndarray
    """(M,) step at which each source was first found, -1 if never."""
    terminated: bool
    """Whether every source was found."""
    truncated: bool
    """Whether the step cap ended the episode."""


def record_episode(
    core, actions, seed: int = 0, map_index=None, starts=None, noise_k=None, max_steps: int | None = None
) -> Recording:
    """Run one episode through ``core`` (a PlumeCore) and record it.

    ``actions`` is either a sequence of joint actions ((T, N) array-like; the episode stops when
    it runs out) or a callback ``f(observation (obs_size,), state) -> (N,) actions``. Stops at
    termination, truncation, or after ``max_steps`` steps. Randomness: one Generator seeded
    with ``seed`` (as ``PlumeTraceEnv.reset(seed=seed)`` would use).
    """
    rng = np.random.default_rng(seed)
    state = core.reset(
        1,
        rng,
        map_index=None if map_index is None else [map_index],
        starts=None if starts is None else np.asarray(starts)[None],
        noise_k=None if noise_k is None else [noise_k],
    )
    if callable(actions):
        policy: Callable = actions
        limit = core.config.max_steps
    else:
        table = np.asarray(actions, dtype=np.int64).reshape(-1, core.n_agents)
        policy = lambda obs, st, t=[0]: table[st.steps[0]]  # noqa: E731
        limit = len(table)
    if max_steps is not None:
        limit = min(limit, int(max_steps))
    paths, readings, rewards = [state.positions[0].copy()], [state.readings[0].copy()], []
    found_steps = np.full(core.n_sources, -1, dtype=np.int64)
    terminated = truncated = False
    while len(rewards) < limit and not (terminated or truncated):
        joint = np.asarray(policy(core.observation(state)[0], state), dtype=np.int64).reshape(1, core.n_agents)
        before = state.found[0].copy()
        reward, term, trunc = core.step(state, joint, rng)
        found_steps[state.found[0] & ~before] = int(state.steps[0])
        paths.append(state.positions[0].copy())
        readings.append(state.readings[0].copy())
        rewards.append(float(reward[0]))
        terminated, truncated = bool(term[0]), bool(trunc[0])
    return Recording(
        map_id=int(core.map_ids[state.map_index[0]]),
        paths=np.stack(paths),
        readings=np.stack(readings),
        rewards=np.asarray(rewards),
        found_steps=found_steps,
        terminated=terminated,
        truncated=truncated,
    )


def _check_paths(dataset: MapDataset, map_id: int, paths) -> np.ndarray:
    dataset.check_map_id(map_id)
    paths = np.asarray(paths)
    check(
        paths.ndim == 3 and paths.shape[2] == 3 and paths.shape[0] >= 1,
        f"paths of shape {paths.shape} must be (T, N, 3) cells",
    )
    check(
        bool(np.all((paths >= 0) & (paths < np.array(dataset.grid.shape)))),
        f"paths leave the grid {dataset.grid.shape}",
    )
    return paths


def _found_mask(found_steps, n_sources: int, upto: int | None = None) -> np.ndarray:
    if found_steps is None:
        return np.zeros(n_sources, dtype=bool)
    steps = np.array([-1 if s is None else s for s in found_steps], dtype=np.int64)
    check(steps.shape == (n_sources,), f"found_steps {found_steps!r} must give one step per source ({n_sources})")
    return (steps >= 0) if upto is None else ((steps >= 0) & (steps <= upto))


def _scene(dataset: MapDataset, map_id: int, figsize, dpi):
    fig, ax = draw.new_axes(figsize=figsize, dpi=dpi)
    field = dataset.fields[map_id]
    dx = dataset.grid.cell_size
    peak = field.max()
    if peak > 0:
        cells = np.argwhere(field > draw.PLUME_FLOOR * peak)
        values = np.log10(field[tuple(cells.T)])
        sc = ax.scatter(
            *(cells.T * dx), c=values, cmap="viridis", alpha=0.2, s=10, marker="s", edgecolors="none", depthshade=False
        )
        bar = fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.1)
        if bar.solids is not None:
            bar.solids.set_alpha(1.0)  # the bar in full colour, the scatter faint
        bar.set_label("log10 concentration (g/m^3)")
    draw.set_limits(ax, dataset.grid.shape, dx)
    draw.draw_wind_3d(ax, dataset.grid.shape, dataset.config.wind_direction, dx)
    return fig, ax


def trajectory_figure(
    dataset: MapDataset,
    map_id: int,
    paths,
    found_steps=None,
    out=None,
    colour_by: str = "agent",
    title: str | None = None,
    dpi: int = 120,
    puffs=None,
):
    """Draw the swarm's 3-D paths (T, N, 3 cells) over map ``map_id``'s plume (paper Fig. 5); on a
    moving plume, ``puffs`` (the live puffs' centres (K_t, 3) in metres at every step, as
    ``EpisodeRun.puffs``) draws those of the last step over the steady (mean) plume.

    Saves a PNG to ``out`` (atomically) and returns its Path; with ``out=None`` returns the
    matplotlib Figure instead.
    """
    check(colour_by in ("agent", "time"), f"colour_by {colour_by!r} is not one of agent, time")
    paths = _check_paths(dataset, map_id, paths)
    fig, ax = _scene(dataset, map_id, (7.5, 6.0), dpi)
    dx = dataset.grid.cell_size
    draw.draw_paths(ax, paths, dx, colour_by=colour_by)
    if puffs is not None:
        _puff_scatter(ax, dataset, puffs[-1], f"puffs at step {len(puffs) - 1}")
    draw.draw_sources(ax, dataset.cells[map_id], _found_mask(found_steps, dataset.n_sources), dx)
    if found_steps is not None:
        for cell, step in zip(dataset.cells[map_id], _steps(found_steps)):
            if step >= 0:
                ax.text(*(cell * dx), f"  t={step}", fontsize=8)
    ax.set_title(title if title is not None else f"map {map_id}: {paths.shape[1]} drones, {paths.shape[0] - 1} steps")
    if colour_by == "agent":
        ax.legend(loc="upper left", fontsize=8)
    if out is None:
        return fig
    out = Path(out)
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png", bbox_inches="tight"))
    return out


def _inside(dataset: MapDataset, centres: np.ndarray) -> np.ndarray:
    """The puff centres (K, 3) that lie over the grid (the axes would stretch to the others)."""
    extent = (np.asarray(dataset.grid.shape) - 1) * dataset.grid.cell_size
    keep = ((centres >= 0) & (centres <= extent)).all(axis=1)
    return centres[keep] if len(centres) else np.zeros((0, 3))


def _puff_scatter(ax, dataset: MapDataset, centres: np.ndarray, label: str):
    """The puffs as small grey dots over the mean plume."""
    shown = _inside(dataset, np.asarray(centres, dtype=np.float64).reshape(-1, 3))
    return ax.scatter(*shown.T, s=6, c="0.35", alpha=0.6, edgecolors="none", depthshade=False, label=label)


def _steps(found_steps) -> list[int]:
    return [-1 if s is None else int(s) for s in found_steps]


def trajectory_animation(
    dataset: MapDataset,
    map_id: int,
    paths,
    found_steps=None,
    out="trajectory.gif",
    fps: int = 8,
    max_frames: int = 120,
    dpi: int = 80,
    puffs=None,
) -> Path:
    """An animated GIF of the episode (matplotlib PillowWriter): the paths grow step by step and
    sources turn green when found; on a moving plume the puffs (``puffs``, as trajectory_figure's)
    move with the steps. Long episodes are subsampled to ``max_frames`` frames (the last step is
    always shown). Written atomically; returns the Path."""
    from matplotlib.animation import FuncAnimation

    paths = _check_paths(dataset, map_id, paths)
    check(isinstance(max_frames, int) and max_frames >= 2, f"max_frames {max_frames!r} must be an integer >= 2")
    check(fps >= 1, f"fps {fps!r} must be >= 1")
    fig, ax = _scene(dataset, map_id, (6.4, 5.2), dpi)
    dx = dataset.grid.cell_size
    xyz = paths.astype(np.float64) * dx
    n_steps, n_agents, _ = paths.shape
    frames = np.unique(np.linspace(0, n_steps - 1, min(n_steps, max_frames)).round().astype(np.int64))
    lines = [
        ax.plot([], [], [], color=draw.agent_colour(a), linewidth=1.5, label=f"drone {a}")[0] for a in range(n_agents)
    ]
    heads = [
        ax.plot([], [], [], marker="^", markersize=8, color=line.get_color(), markeredgecolor="black")[0]
        for line in lines
    ]
    cells = dataset.cells[map_id]
    stars = ax.scatter(*(cells.T * dx), c=["red"] * len(cells), marker="*", s=260, edgecolors="black", depthshade=False)
    check(puffs is None or len(puffs) == n_steps, f"puffs: {0 if puffs is None else len(puffs)} steps for {n_steps}")
    cloud = None if puffs is None else _puff_scatter(ax, dataset, puffs[0], "puffs")
    ax.legend(loc="upper left", fontsize=7)

    def update(t):
        for a, (line, head) in enumerate(zip(lines, heads)):
            line.set_data_3d(*xyz[: t + 1, a].T)
            head.set_data_3d(*xyz[t : t + 1, a].T)
        if cloud is not None:
            cloud._offsets3d = tuple(_inside(dataset, puffs[t]).T)
        found = _found_mask(found_steps, dataset.n_sources, upto=int(t))
        stars.set_facecolor(np.where(found, "tab:green", "red").tolist())
        ax.set_title(f"map {map_id}: step {t}, found {int(found.sum())}/{len(found)}")
        return [*lines, *heads, stars]

    anim = FuncAnimation(fig, update, frames=frames, blit=False)
    out = Path(out)
    atomic_write(out, lambda tmp: anim.save(tmp, writer=_gif_writer(fps)), suffix=".gif")
    return out


def _gif_writer(fps: int):
    """A PillowWriter that writes nothing when the drawing stops on an error or an interrupt: its
    ``finish`` runs on the way out either way, and encoding the frames drawn so far took seconds
    (a SIGTERM waited for them) to write a file that is deleted next."""
    import sys

    from matplotlib.animation import PillowWriter

    class GifWriter(PillowWriter):
        def finish(self):
            if sys.exc_info()[0] is None:
                super().finish()

    return GifWriter(fps=fps)
