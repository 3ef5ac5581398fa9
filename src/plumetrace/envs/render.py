"""Drawing the task: a text grid ("ansi", "human"), a fast NumPy frame ("rgb_array") and a 3-D
matplotlib view (``scene_rgb``, for figures).

The shells' ``render()`` use ``ansi_view`` and ``frame_rgb`` (a top view above a side view and a
panel with the step, the sources found, a wind compass and each drone's reading, drawn with NumPy
alone, so RecordVideo keeps up with long episodes); ``plumetrace.reports`` uses the matplotlib
helpers, and every figure and frame takes drone i's colour from ``agent_rgb``/``agent_colour``.
Matplotlib is used through its object API with the Agg canvas only (no pyplot, no global state,
no display).
"""

from __future__ import annotations

import numpy as np

SHADES = " .:-=+*#%@"
AGENT_RGB = np.array(  # matplotlib's tab10 with red last: red marks the sources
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
"""The one drone palette: drone i has colour i (mod 10) in every figure and frame."""
PLUME_FLOOR = 1e-4
"""Cells below this fraction of the map's maximum are left out of the plume scatter."""


def agent_rgb(agent: int) -> np.ndarray:
    """Drone ``agent``'s colour as (3,) uint8, for NumPy frames."""
    return AGENT_RGB[int(agent) % len(AGENT_RGB)]


def agent_colour(agent: int) -> str:
    """Drone ``agent``'s colour as a matplotlib colour ("#rrggbb"), the same as agent_rgb."""
    return "#" + "".join(f"{int(v):02x}" for v in agent_rgb(agent))


def wind_label(wind_direction: float) -> str:
    """How figures name the wind: the heading it blows towards, degrees counter-clockwise from +x."""
    return f"wind towards {float(wind_direction) % 360:g}\N{DEGREE SIGN}"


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


_RAMP = np.array([(18, 18, 36), (33, 102, 140), (94, 201, 98), (253, 231, 37)], dtype=np.float64)
DECADES = 6
"""The frame's plume shading spans this many decades below the map's peak."""
PANEL_RGB = (18, 18, 36)  # the ramp's low end, so the info panel reads as part of the map
TEXT_RGB = (235, 235, 235)
DIM_RGB = (150, 150, 175)
FOUND_RGB = (40, 200, 60)
UNFOUND_RGB = (230, 30, 30)
PANEL_WIDTH = 216
"""Pixels of the info panel beside the views (24 characters of the frame's font)."""
_FONT_ROWS = {  # 3 x 5 pixel glyphs, row by row: enough for the panel's upper-case text and numbers
    "0": "111 101 101 101 111", "1": "010 110 010 010 111", "2": "111 001 111 100 111",
    "3": "111 001 111 001 111", "4": "101 101 111 001 001", "5": "111 100 111 001 111",
    "6": "111 100 111 101 111", "7": "111 001 001 010 010", "8": "111 101 111 101 111",
    "9": "111 101 111 001 111", "A": "010 101 111 101 101", "B": "110 101 110 101 110",
    "C": "011 100 100 100 011", "D": "110 101 101 101 110", "E": "111 100 110 100 111",
    "F": "111 100 110 100 100", "G": "011 100 101 101 011", "H": "101 101 111 101 101",
    "I": "111 010 010 010 111", "J": "001 001 001 101 010", "K": "101 101 110 101 101",
    "L": "100 100 100 100 111", "M": "101 111 111 101 101", "N": "110 101 101 101 101",
    "O": "010 101 101 101 010", "P": "110 101 110 100 100", "Q": "010 101 101 110 011",
    "R": "110 101 110 101 101", "S": "011 100 010 001 110", "T": "111 010 010 010 010",
    "U": "101 101 101 101 111", "V": "101 101 101 101 010", "W": "101 101 111 111 101",
    "X": "101 101 010 101 101", "Y": "101 101 010 010 010", "Z": "111 001 010 100 111",
    ".": "000 000 000 000 010", "-": "000 000 111 000 000", "+": "000 010 111 010 000",
    "/": "001 001 010 100 100", ":": "000 010 000 010 000", "=": "000 111 000 111 000",
    "(": "010 100 100 100 010", ")": "010 001 001 001 010", " ": "000 000 000 000 000",
}  # fmt: skip
_FONT = {ch: np.array([[c == "1" for c in row] for row in rows.split()]) for ch, rows in _FONT_ROWS.items()}
_SCALE = 2  # font pixels per glyph pixel
_LINE = 7 * _SCALE  # a text line's height, spacing included
COMPASS_TOP, COMPASS_SIZE = 8 + 3 * _LINE + 2, 120
"""Where the wind compass sits in the panel: its top row and its side in pixels (left edge at 8)."""


def _shade(view: np.ndarray) -> np.ndarray:
    """(a, b) concentrations -> (a, b, 3) uint8 on a log scale over DECADES decades below the peak."""
    peak = view.max()
    level = np.zeros(view.shape)
    if peak > 0:
        with np.errstate(divide="ignore"):
            level = np.clip((np.log10(np.where(view > 0, view / peak, 1e-300)) + DECADES) / DECADES, 0.0, 1.0)
    return _ramp(level)


def _ramp(level: np.ndarray) -> np.ndarray:
    """Levels in 0..1 -> uint8 colours of the plume ramp."""
    pos = level * (len(_RAMP) - 1)
    lo = np.minimum(pos.astype(np.int64), len(_RAMP) - 2)
    t = (pos - lo)[..., None]
    return (_RAMP[lo] * (1 - t) + _RAMP[lo + 1] * t).astype(np.uint8)


def _text(img: np.ndarray, row: int, col: int, text: str, colour=TEXT_RGB) -> None:
    """Write ``text`` (upper-cased; unknown characters as blanks) with its top-left at (row, col), clipped."""
    glyphs = [_FONT.get(ch, _FONT[" "]) for ch in text.upper()]
    if not glyphs:
        return
    spacer = np.zeros((5, 1), dtype=bool)
    bits = np.hstack([part for g in glyphs for part in (g, spacer)]).repeat(_SCALE, 0).repeat(_SCALE, 1)
    h, w = min(bits.shape[0], img.shape[0] - row), min(bits.shape[1], img.shape[1] - col)
    if h > 0 and w > 0:
        img[row : row + h, col : col + w][bits[:h, :w]] = colour


def _line(img: np.ndarray, start, end, colour, width: int = 2) -> None:
    """A straight line of ``width`` pixels between two (row, col) points, clipped to the image."""
    n = int(max(abs(end[0] - start[0]), abs(end[1] - start[1]))) * 2 + 2
    _dots(img, np.linspace(start[0], end[0], n), np.linspace(start[1], end[1], n), colour, width)


def _dots(img: np.ndarray, rows, cols, colour, width: int) -> None:
    """Squares of ``width`` pixels centred on the points (rows, cols), clipped to the image."""
    rows, cols = np.rint(rows).astype(np.int64), np.rint(cols).astype(np.int64)
    for dr in range(-(width // 2), width - width // 2):
        for dc in range(-(width // 2), width - width // 2):
            r, c = rows + dr, cols + dc
            keep = (r >= 0) & (r < img.shape[0]) & (c >= 0) & (c < img.shape[1])
            img[r[keep], c[keep]] = colour


def _compass(img: np.ndarray, top: int, left: int, size: int, wind_direction: float) -> None:
    """A ring with a tick and "+X" at heading 0 and an arrow along the wind heading, drawn in the
    views' orientation (x right, y up): ``size`` pixels square, its top-left at (top, left)."""
    radius = size / 2 - 2
    centre = (top + size / 2, left + size / 2)
    angles = np.linspace(0, 2 * np.pi, int(8 * radius) + 8)
    _dots(img, centre[0] - radius * np.sin(angles), centre[1] + radius * np.cos(angles), DIM_RGB, 1)
    _line(img, (centre[0], centre[1] + radius - 6), (centre[0], centre[1] + radius + 1), DIM_RGB)
    _text(img, int(centre[0]) - 5 * _SCALE // 2, int(centre[1] + radius) + 6, "+X", DIM_RGB)
    theta = np.deg2rad(wind_direction)
    ahead = np.array([-np.sin(theta), np.cos(theta)])  # rows grow downwards: y up is -row
    tip = np.array(centre) + 0.75 * radius * ahead
    _line(img, np.array(centre) - 0.75 * radius * ahead, tip, TEXT_RGB, width=3)
    for side in (-1, 1):
        back = theta + np.pi + side * np.deg2rad(28)
        _line(img, tip, tip + 0.4 * radius * np.array([-np.sin(back), np.cos(back)]), TEXT_RGB, width=3)


def _info_panel(height: int, n_agents: int, found, wind_direction: float, readings, alive, step, label) -> np.ndarray:
    """The panel beside the views: what the frame is (label, step, sources found), the wind as a
    compass, each drone's colour, reading and state, and the plume colour scale filling the rest."""
    img = np.empty((height, PANEL_WIDTH, 3), dtype=np.uint8)
    img[:] = PANEL_RGB
    pad = 8
    found = np.asarray(found, dtype=bool)
    row = pad
    _text(img, row, pad, (f"{label}  " if label else "") + f"STEP {'-' if step is None else int(step)}")
    row += _LINE
    _text(img, row, pad, f"SOURCES FOUND {int(found.sum())}/{len(found)}")
    for n, f in enumerate(found):  # one square per source, in the crosses' colours
        c = pad + n * 14
        img[row + _LINE : row + _LINE + 10, c : c + 10] = FOUND_RGB if f else UNFOUND_RGB
    row = COMPASS_TOP
    _compass(img, row, pad, COMPASS_SIZE, wind_direction)
    row += COMPASS_SIZE + 4
    _text(img, row, pad, f"WIND TO {float(wind_direction) % 360:g} DEG FROM +X")
    row += _LINE + 6
    _text(img, row, pad, "DRONE  READING", DIM_RGB)
    row += _LINE
    for agent in range(n_agents):
        img[row - 1 : row + 11, pad : pad + 12] = (255, 255, 255)
        img[row : row + 10, pad + 1 : pad + 11] = agent_rgb(agent)
        value = "-" if readings is None else f"{float(np.asarray(readings)[agent]):.2E}"
        state = "" if alive is None or bool(np.asarray(alive)[agent]) else "  DOWN"
        _text(img, row, pad + 18, f"{agent} {value}{state}")
        row += _LINE
    row += 4
    _text(img, row, pad, "TOP X-Y  SIDE X-Z", DIM_RGB)
    row += _LINE + 4
    _text(img, row, pad, f"LOG C  PEAK TO -{DECADES}", DIM_RGB)
    row += _LINE
    bar = height - pad - row  # the colour scale takes what is left, so the panel has no blank end
    if bar >= 2:
        img[row : row + bar, pad : pad + 40] = _ramp(np.linspace(1.0, 0.0, bar))[:, None]
        for decade in range(DECADES + 1):
            r = row + int(round(decade / DECADES * (bar - 1)))
            _line(img, (r, pad + 40), (r, pad + 48), DIM_RGB, width=1)
            _text(img, min(max(r - 5, row), row + bar - 10), pad + 52, "PEAK" if decade == 0 else f"-{decade}")
    return img


def frame_size(grid_shape, n_agents: int, cell_px: int | None = None) -> tuple[int, int, int]:
    """(cell pixels, frame height, frame width) of frame_rgb for a grid and swarm: fixed for an env."""
    nx, ny, nz = (int(n) for n in grid_shape)
    px = cell_px or int(max(4, min(24, 384 // max(nx, ny, nz))))
    gap = max(2, px // 2)
    # the panel's text and a colour scale of at least 40 pixels need this height; small grids grow
    need = COMPASS_TOP + COMPASS_SIZE + 4 + 2 * _LINE + 6 + n_agents * _LINE + 4 + 2 * _LINE + 4 + 40 + 8
    if cell_px is None and (ny + nz) * px + gap < need:
        px = -(-(need - gap) // (ny + nz))
        gap = max(2, px // 2)
    return px, (ny + nz) * px + gap, nx * px + gap + PANEL_WIDTH


def frame_rgb(
    field: np.ndarray,
    source_cells: np.ndarray,
    found,
    positions: np.ndarray,
    visited: np.ndarray | None = None,
    cell_px: int | None = None,
    *,
    wind_direction: float = 0.0,
    readings=None,
    alive=None,
    step: int | None = None,
    label: str = "",
) -> np.ndarray:
    """One frame (H, W, 3) uint8 drawn with NumPy: left the top view (x right, y up; the plume as
    each column's largest concentration) above the side view (x right, z up; each row's largest
    across y), sharing their x columns; right a panel with ``label``, the ``step``, the sources
    found, a wind compass (``wind_direction``, degrees from +x), each drone's colour, reading
    (``readings``, (N,)) and whether it is down (``alive``, (N,) bool), and the colour scale.
    ``visited`` (N, nx * ny * nz) bool, the cells each drone has been on, as small dots in its
    colour; drones (``positions``, (N, 3)) as squares with a white rim; sources as crosses (red
    until found, then green). The shape depends on the grid and the swarm's size only (frame_size),
    and the cost does not grow with the episode's length."""
    nx, ny, nz = field.shape
    positions = np.asarray(positions).reshape(-1, 3)
    px, height, _ = frame_size(field.shape, len(positions), cell_px)
    dot = max(1, px // 4)
    seen = None if visited is None else np.asarray(visited, dtype=bool).reshape(-1, nx, ny, nz)
    views = []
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
                img[grid] = agent_rgb(agent)
        for (i, j, k), f in zip(np.asarray(source_cells), np.asarray(found, dtype=bool)):
            cell = (i, j) if axis == 2 else (i, k)
            r0, c0 = (b - 1 - cell[1]) * px, cell[0] * px
            colour = FOUND_RGB if f else UNFOUND_RGB
            idx = np.arange(px)
            img[r0 + idx, c0 + idx] = colour
            img[r0 + idx, c0 + px - 1 - idx] = colour
        for agent, cell in enumerate(positions):
            i, j = int(cell[cols[0]]), int(cell[cols[1]])
            box(i, j, max(2, px - 2), (255, 255, 255))
            box(i, j, max(1, px - 4), agent_rgb(agent))
        views.append(img)
    gap = height - views[0].shape[0] - views[1].shape[0]
    left = np.vstack([views[0], np.full((gap, nx * px, 3), 255, dtype=np.uint8), views[1]])
    panel = _info_panel(height, len(positions), found, wind_direction, readings, alive, step, label)
    return np.ascontiguousarray(np.hstack([left, np.full((height, gap, 3), 255, dtype=np.uint8), panel]))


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
        label="sources (green: found)",
    )


def draw_paths(ax, paths: np.ndarray, cell_size: float = 1.0, colour_by: str = "agent") -> None:
    """Agents' paths (T, N, 3) in cells: lines per agent, coloured by agent or by time; start as
    a circle, last position as a triangle."""
    paths = np.asarray(paths, dtype=np.float64) * cell_size
    n_steps, n_agents, _ = paths.shape
    for a in range(n_agents):
        p = paths[:, a]
        colour = agent_colour(a)
        if colour_by == "time" and n_steps > 1:
            ax.scatter(*p.T, c=np.arange(n_steps), cmap="plasma", s=10, depthshade=False)
            ax.plot(*p.T, color="gray", linewidth=0.6, alpha=0.6)
        else:
            ax.plot(*p.T, color=colour, linewidth=1.5, label=f"drone {a}")
        ax.scatter(*p[0], color=colour, marker="o", s=40, edgecolors="black", depthshade=False)
        ax.scatter(*p[-1], color=colour, marker="^", s=60, edgecolors="black", depthshade=False)


def set_limits(ax, grid_shape, cell_size: float = 1.0) -> None:
    """The grid's extent and its axes' names: x, y, z in metres, never "downwind" (the wind is
    along x only at heading 0; draw_wind_3d shows where it blows)."""
    for setter, n in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), grid_shape):
        setter(0, (n - 1) * cell_size)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")


WIND_GID = "wind"
"""The gid of every figure's wind arrow (for tests and SVG users)."""


def _heading(wind_direction: float) -> np.ndarray:
    theta = np.deg2rad(float(wind_direction))
    return np.array([np.cos(theta), np.sin(theta)])


def draw_wind_3d(ax, grid_shape, wind_direction: float, cell_size: float = 1.0) -> None:
    """The wind as a black arrow on the ground (z = 0) through the grid's centre, along the
    heading (foreshortened with the floor, so it reads right in any view), named with its heading
    in the axes' upper right corner."""
    extent = (np.asarray(grid_shape[:2], dtype=np.float64) - 1) * cell_size
    centre, ahead = extent / 2, _heading(wind_direction) * 0.3 * max(float(extent.min()), cell_size)
    tail = centre - ahead
    # drawn over the plume: depth sorting would hide the arrow under ground-level plume cells
    ax.computed_zorder = False
    tip = centre + ahead
    (shaft,) = ax.plot(*np.stack([tail, tip]).T, [0.0, 0.0], color="black", linewidth=2.0, zorder=8)
    shaft.set_gid(WIND_GID)
    # the head's barbs lie on the ground too, 26 degrees either side of the shaft
    back = 0.35 * np.linalg.norm(ahead)
    barbs = [tip - back * _heading(float(wind_direction) + side) for side in (-26.0, 26.0)]
    ax.plot(*np.stack([barbs[0], tip, barbs[1]]).T, [0.0] * 3, color="black", linewidth=2.0, zorder=8)
    label = f"{wind_label(wind_direction)}\n(black arrow on the ground)"
    ax.text2D(0.99, 0.99, label, transform=ax.transAxes, fontsize=8, ha="right", va="top")


def draw_wind_2d(ax, wind_direction: float, avoid=(), extent=None) -> None:
    """A wind arrow above its heading in degrees, in a white box in a corner of a 2-D top view
    (x right, y up, equal aspect); drawn in points, so it keeps its angle whatever the axes'
    shape. The corner is the one farthest from the points ``avoid`` ((n, 2) data coordinates,
    e.g. the sources and drones) within ``extent`` (x0, x1, y0, y1; default the axes' limits)."""
    from matplotlib.offsetbox import AnchoredOffsetbox, DrawingArea, TextArea, VPacker
    from matplotlib.patches import FancyArrowPatch

    x0, x1, y0, y1 = extent if extent is not None else (*ax.get_xlim(), *ax.get_ylim())
    corners = {"upper right": (x1, y1), "upper left": (x0, y1), "lower right": (x1, y0), "lower left": (x0, y0)}
    points = np.asarray(avoid, dtype=np.float64).reshape(-1, 2)
    scale = np.array([max(abs(x1 - x0), 1e-9), max(abs(y1 - y0), 1e-9)])

    def clearance(corner: str) -> float:
        return float(np.min(np.linalg.norm((points - corners[corner]) / scale, axis=1))) if len(points) else 0.0

    size = 24.0  # points
    area = DrawingArea(size, size)
    half = _heading(wind_direction) * size * 0.42
    centre = np.array([size / 2, size / 2])
    area.add_artist(
        FancyArrowPatch(
            centre - half, centre + half, arrowstyle="-|>", mutation_scale=10, lw=1.6, color="black", gid=WIND_GID
        )
    )
    label = TextArea(f"wind {float(wind_direction) % 360:g}\N{DEGREE SIGN}", textprops=dict(fontsize=7))
    box = AnchoredOffsetbox(
        loc=max(corners, key=clearance),
        child=VPacker(children=[area, label], align="center", pad=0, sep=1),
        pad=0.25,
        borderpad=0.4,
        frameon=True,
    )
    box.patch.set(facecolor="white", alpha=0.85, edgecolor="0.5", boxstyle="round,pad=0.2")
    box.set_zorder(6)
    ax.add_artist(box)


def figure_to_rgb(fig) -> np.ndarray:
    """The figure's pixels, (H, W, 3) uint8."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def scene_rgb(
    field: np.ndarray,
    source_cells: np.ndarray,
    found,
    trail: np.ndarray,
    cell_size: float = 1.0,
    title: str = "",
    wind_direction: float = 0.0,
) -> np.ndarray:
    """One 3-D frame: plume, sources, the agents' trails (T, N, 3) and the wind arrow."""
    fig, ax = new_axes()
    draw_plume(ax, field, cell_size)
    draw_sources(ax, source_cells, found, cell_size)
    draw_paths(ax, trail, cell_size)
    set_limits(ax, field.shape, cell_size)
    draw_wind_3d(ax, field.shape, wind_direction, cell_size)
    if title:
        ax.set_title(title)
    return figure_to_rgb(fig)
