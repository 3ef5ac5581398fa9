"""Drawing the task: a text grid ("ansi", "human"), a fast NumPy frame ("rgb_array") and a 3-D
matplotlib view (``scene_rgb``, for figures).

The shells' ``render()`` use ``ansi_view`` and ``frame_rgb`` (a top and a side view drawn with
NumPy alone, about a millisecond a frame, so RecordVideo keeps up with long episodes);
``plumetrace.reports.trajectory`` uses the matplotlib helpers. Matplotlib is used through its
object API with the Agg canvas only (no pyplot, no global state, no display).
"""

from __future__ import annotations

import numpy as np

SHADES = " .:-=+*#%@"
AGENT_COLOURS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
    "tab:red",
)
PLUME_FLOOR = 1e-4
"""Cells below this fraction of the map's maximum are left out of the plume scatter."""


def ansi_view(
    field: np.ndarray, source_cells: np.ndarray, found: np.ndarray, positions: np.ndarray, header: str = ""
) -> str:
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


AGENT_RGB = np.array(
    [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (188, 189, 34),
        (23, 190, 207),
        (127, 127, 127),
        (214, 39, 40),
    ],
    dtype=np.uint8,
)
_RAMP = np.array([(18, 18, 36), (33, 102, 140), (94, 201, 98), (253, 231, 37)], dtype=np.float64)


def _shade(view: np.ndarray) -> np.ndarray:
    """(a, b) concentrations -> (a, b, 3) uint8 on a log scale over six decades below the peak."""
    peak = view.max()
    level = np.zeros(view.shape)
    if peak > 0:
        with np.errstate(divide="ignore"):
            level = np.clip((np.log10(np.where(view > 0, view / peak, 1e-300)) + 6.0) / 6.0, 0.0, 1.0)
    pos = level * (len(_RAMP) - 1)
    lo = np.minimum(pos.astype(np.int64), len(_RAMP) - 2)
    t = (pos - lo)[..., None]
    return (_RAMP[lo] * (1 - t) + _RAMP[lo + 1] * t).astype(np.uint8)


def frame_rgb(
    field: np.ndarray,
    source_cells: np.ndarray,
    found,
    positions: np.ndarray,
    visited: np.ndarray | None = None,
    cell_px: int | None = None,
) -> np.ndarray:
    """One frame (H, W, 3) uint8 drawn with NumPy: left the top view (x right, y up; the plume
    as each column's largest concentration), right the side view (x right, z up; each row's
    largest across y). ``visited`` (N, nx * ny * nz) bool, the cells each drone has been on, as
    small dots in its colour; drones (``positions``, (N, 3)) as squares with a white rim; sources
    as crosses (red until found, then green). The cost does not grow with the episode's length."""
    nx, ny, nz = field.shape
    positions = np.asarray(positions).reshape(-1, 3)
    px = cell_px or int(max(4, min(24, 384 // max(nx, ny, nz))))
    dot = max(1, px // 4)
    seen = None if visited is None else np.asarray(visited, dtype=bool).reshape(-1, nx, ny, nz)
    panels = []
    for axis, b in ((2, ny), (1, nz)):
        view = _shade(field.max(axis=axis))  # (nx, ny|nz, 3)
        img = np.repeat(np.repeat(view.transpose(1, 0, 2)[::-1], px, axis=0), px, axis=1).copy()
        cols = (0, 1) if axis == 2 else (0, 2)

        def box(i, j, size, colour, img=img, b=b):
            r0 = (b - 1 - j) * px + (px - size) // 2
            c0 = i * px + (px - size) // 2
            img[r0 : r0 + size, c0 : c0 + size] = colour

        if seen is not None:
            lo = (px - dot) // 2
            for agent in range(seen.shape[0]):
                mask = seen[agent].any(axis=axis).T[::-1]  # (b, nx), rows top-down
                grid = np.zeros((b * px, nx * px), dtype=bool)
                grid[lo::px, lo::px] = mask  # the dot's top-left pixel per seen cell
                for dr in range(dot):
                    for dc in range(dot):
                        if dr or dc:
                            grid[lo + dr :: px, lo + dc :: px] |= mask
                img[grid] = AGENT_RGB[agent % len(AGENT_RGB)]
        for (i, j, k), f in zip(np.asarray(source_cells), np.asarray(found, dtype=bool)):
            cell = (i, j) if axis == 2 else (i, k)
            r0, c0 = (b - 1 - cell[1]) * px, cell[0] * px
            colour = (40, 200, 60) if f else (230, 30, 30)
            idx = np.arange(px)
            img[r0 + idx, c0 + idx] = colour
            img[r0 + idx, c0 + px - 1 - idx] = colour
        for agent, cell in enumerate(positions):
            i, j = int(cell[cols[0]]), int(cell[cols[1]])
            box(i, j, max(2, px - 2), (255, 255, 255))
            box(i, j, max(1, px - 4), AGENT_RGB[agent % len(AGENT_RGB)])
        panels.append(img)
    height = max(p.shape[0] for p in panels)
    gap = np.full((height, max(2, px // 2), 3), 255, dtype=np.uint8)
    padded = [np.vstack([p, np.full((height - p.shape[0], p.shape[1], 3), 255, dtype=np.uint8)]) for p in panels]
    return np.ascontiguousarray(np.hstack([padded[0], gap, padded[1]]))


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
    ax.scatter(
        *(cells.T * cell_size), c=values, cmap=cmap, alpha=alpha, s=8, marker="s", edgecolors="none", depthshade=False
    )


def draw_sources(ax, source_cells: np.ndarray, found=None, cell_size: float = 1.0) -> None:
    """Sources as stars: red while unfound, green once found."""
    found = np.zeros(len(source_cells), dtype=bool) if found is None else np.asarray(found)
    colours = np.where(found, "tab:green", "red")
    ax.scatter(
        *(np.asarray(source_cells).T * cell_size),
        c=list(colours),
        marker="*",
        s=260,
        edgecolors="black",
        linewidths=0.8,
        depthshade=False,
        label="sources",
    )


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
    for setter, n in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), grid_shape):
        setter(0, (n - 1) * cell_size)
    ax.set_xlabel("x (m, downwind)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")


def figure_to_rgb(fig) -> np.ndarray:
    """The figure's pixels, (H, W, 3) uint8."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def scene_rgb(
    field: np.ndarray, source_cells: np.ndarray, found, trail: np.ndarray, cell_size: float = 1.0, title: str = ""
) -> np.ndarray:
    """One 3-D frame: plume, sources, and the agents' trails (T, N, 3)."""
    fig, ax = new_axes()
    draw_plume(ax, field, cell_size)
    draw_sources(ax, source_cells, found, cell_size)
    draw_paths(ax, trail, cell_size)
    set_limits(ax, field.shape, cell_size)
    if title:
        ax.set_title(title)
    return figure_to_rgb(fig)
