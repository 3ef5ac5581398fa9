"""Drawing the task: a text grid ("ansi") and a 3-D matplotlib view ("rgb_array").

Used by the shells' ``render()`` and by ``plumetrace.reports.trajectory``. Matplotlib is used
through its object API with the Agg canvas only (no pyplot, no global state, no display).
"""

from __future__ import annotations

import numpy as np

SHADES = " .:-=+*#%@"
AGENT_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink",
                 "tab:olive", "tab:cyan", "tab:gray", "tab:red")
PLUME_FLOOR = 1e-4
"""Cells below this fraction of the map's maximum are left out of the plume scatter."""


def ansi_view(field: np.ndarray, source_cells: np.ndarray, found: np.ndarray, positions: np.ndarray,
              header: str = "") -> str:
    """Top-down text view (x to the right, y upwards): plume shade of the column's largest
    concentration (log scale), sources ``S`` (``*`` once found), agents by index (0-9)."""
    nx, ny, _ = field.shape
    column = field.max(axis=2)
    peak = column.max()
    shade = np.zeros((nx, ny), dtype=np.int64)
    if peak > 0:
        with np.errstate(divide="ignore"):
            level = np.log10(np.where(column > 0, column / peak, 1e-300))
        shade = np.clip(np.ceil((level + 6) / 6 * (len(SHADES) - 1)), 0, len(SHADES) - 1).astype(np.int64)
    grid = [[SHADES[shade[i, j]] for i in range(nx)] for j in range(ny)]
    for (i, j, _), f in zip(source_cells, found):
        grid[j][i] = "*" if f else "S"
    for a, (i, j, _) in enumerate(positions):
        grid[j][i] = str(a % 10)
    lines = ["".join(row) for row in reversed(grid)]
    border = "+" + "-" * nx + "+"
    body = [border] + ["|" + line + "|" for line in lines] + [border]
    agents = "  ".join(f"{a}:({i},{j},{k})" for a, (i, j, k) in enumerate(positions))
    return "\n".join(([header] if header else []) + body + [agents]) + "\n"


def new_axes(figsize=(6.4, 4.8), dpi=100):
    """A figure with one 3-D axes on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    return fig, ax


def draw_plume(ax, field: np.ndarray, cell_size: float = 1.0, alpha: float = 0.15, cmap: str = "viridis") -> None:
    """Faint scatter of the cells with a concentration above PLUME_FLOOR of the maximum, coloured
    by log10 of the concentration."""
    peak = field.max()
    if peak <= 0:
        return
    cells = np.argwhere(field > PLUME_FLOOR * peak)
    values = np.log10(field[tuple(cells.T)])
    ax.scatter(*(cells.T * cell_size), c=values, cmap=cmap, alpha=alpha, s=8, marker="s",
               edgecolors="none", depthshade=False)


def draw_sources(ax, source_cells: np.ndarray, found=None, cell_size: float = 1.0) -> None:
    """Sources as stars: red while unfound, green once found."""
    found = np.zeros(len(source_cells), dtype=bool) if found is None else np.asarray(found)
    colours = np.where(found, "tab:green", "red")
    ax.scatter(*(np.asarray(source_cells).T * cell_size), c=list(colours), marker="*", s=260,
               edgecolors="black", linewidths=0.8, depthshade=False, label="sources")


def draw_paths(ax, paths: np.ndarray, cell_size: float = 1.0, colour_by: str = "agent") -> None:
    """Agents' paths (T, N, 3) in cells: lines per agent, coloured by agent or by time; start as
    a circle, last position as a triangle."""
    paths = np.asarray(paths, dtype=np.float64) * cell_size
    n_steps, n_agents, _ = paths.shape
    for a in range(n_agents):
        p = paths[:, a]
        colour = AGENT_COLOURS[a % len(AGENT_COLOURS)]
        if colour_by == "time" and n_steps > 1:
            ax.scatter(*p.T, c=np.arange(n_steps), cmap="plasma", s=10, depthshade=False)
            ax.plot(*p.T, color="gray", linewidth=0.6, alpha=0.6)
        else:
            ax.plot(*p.T, color=colour, linewidth=1.5, label=f"drone {a}")
        ax.scatter(*p[0], color=colour, marker="o", s=40, edgecolors="black", depthshade=False)
        ax.scatter(*p[-1], color=colour, marker="^", s=60, edgecolors="black", depthshade=False)


def set_limits(ax, grid_shape, cell_size: float = 1.0) -> None:
    for setter, n, name in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), grid_shape, "xyz"):
        setter(0, (n - 1) * cell_size)
    ax.set_xlabel("x (m, downwind)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")


def figure_to_rgb(fig) -> np.ndarray:
    """The figure's pixels, (H, W, 3) uint8."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def scene_rgb(field: np.ndarray, source_cells: np.ndarray, found, trail: np.ndarray, cell_size: float = 1.0,
              title: str = "") -> np.ndarray:
    """One 3-D frame: plume, sources, and the agents' trails (T, N, 3)."""
    fig, ax = new_axes()
    draw_plume(ax, field, cell_size)
    draw_sources(ax, source_cells, found, cell_size)
    draw_paths(ax, trail, cell_size)
    set_limits(ax, field.shape, cell_size)
    if title:
        ax.set_title(title)
    return figure_to_rgb(fig)
