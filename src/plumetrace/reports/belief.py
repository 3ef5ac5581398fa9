"""Drawing the Bayesian planner's belief beside the swarm's path (``plumetrace simulate
--policy bayes``): at a few moments of the episode, the marginal probability that a source sits
in each cell, summed over height and shown from above (x right, y up, in cells), with the
agents' paths so far, the true sources, the wind and a legend.

    belief_figure(dataset, map_id, path, history, out="belief.png")

``history`` is the policy's ``belief_history``: one (n_cells,) array of P(source at cell) per
step, for the source(s) not yet confirmed (policies.bayes). Reads data only; drawn on
matplotlib's Agg canvas (no pyplot), drones in the palette of every figure (envs.render).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plumetrace.envs import render as draw
from plumetrace.errors import check
from plumetrace.files import atomic_write
from plumetrace.scenarios.dataset import MapDataset

SOURCE_STYLE = dict(marker="*", ms=13, mfc="none", mec="red", mew=1.6, ls="none")


def moments(n_steps: int, n_panels: int = 4) -> list[int]:
    """Steps to draw: the first, the last and evenly spaced ones between (distinct)."""
    check(n_steps >= 1, "the belief history is empty")
    return sorted({int(round(t)) for t in np.linspace(0, n_steps - 1, min(n_panels, n_steps))})


def belief_figure(
    dataset: MapDataset,
    map_id: int,
    path: np.ndarray,
    history: list[np.ndarray],
    out: str | Path = "belief.png",
    n_panels: int = 4,
    title: str | None = None,
) -> Path:
    """Write a PNG with one top-down belief panel per chosen moment; returns its path."""
    fig = belief_fig(dataset, map_id, path, history, n_panels, title)
    out = Path(out)
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    return out


def belief_fig(dataset: MapDataset, map_id: int, path, history, n_panels: int = 4, title: str | None = None):
    """The matplotlib Figure of belief_figure."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    map_id = dataset.check_map_id(map_id)
    nx, ny, nz = dataset.grid.shape
    path = np.asarray(path)
    steps = moments(len(history), n_panels)
    fig = Figure(figsize=(3.7 * len(steps), 4.3), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(steps), squeeze=False)[0]
    cells = dataset.cells[map_id]
    wind = dataset.config.wind_direction
    extent = (-0.5, nx - 0.5, -0.5, ny - 0.5)
    for ax, t in zip(axes, steps):
        top = np.asarray(history[t]).reshape(nx, ny, nz).sum(axis=2)
        im = ax.imshow(
            top.T, origin="lower", cmap="viridis", vmin=0.0, vmax=max(float(top.max()), 1e-12), extent=extent
        )
        upto = path[: min(t, len(path) - 1) + 1]
        for a in range(upto.shape[1]):
            colour = draw.agent_colour(a)
            ax.plot(upto[:, a, 0], upto[:, a, 1], "-", lw=1.4, color=colour)
            ax.plot(upto[-1, a, 0], upto[-1, a, 1], "o", ms=6, color=colour, mec="white", mew=0.8)
        ax.plot(cells[:, 0], cells[:, 1], **SOURCE_STYLE)
        draw.draw_wind_2d(ax, wind, avoid=np.vstack([cells[:, :2], upto[-1, :, :2]]), extent=extent)
        ax.set_title(f"step {t}: max P {top.max():.2f}", fontsize=9)
        ax.set_xlabel("x (cells)")
        ax.set_ylabel("y (cells)")
        bar = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    bar.set_label("P(source in column)", fontsize=8)  # the last panel's bar names them all
    handles = [
        Line2D([], [], color=draw.agent_colour(a), lw=1.4, marker="o", mec="white", label=f"drone {a} (path, now)")
        for a in range(path.shape[1])
    ]
    handles.append(Line2D([], [], label="true sources", **SOURCE_STYLE))
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 6), fontsize=8, frameon=False)
    fig.suptitle(
        title or f"belief of the sources not yet found, summed over height; map {map_id}, {draw.wind_label(wind)}",
        fontsize=10,
    )
    return fig
