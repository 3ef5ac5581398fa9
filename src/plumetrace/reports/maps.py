"""Figures and tables of map datasets: the paper's Fig. 1 and a table of maps and sources.

Reads datasets only (no training code). Figures are drawn on matplotlib's Agg canvas directly
(no pyplot, no global backend switch), so they render on machines without a display.

Fig. 1 of the paper: (a) a 3-D scatter of the plume, every cell coloured by log10 of its
concentration; (b) a filled contour plot of log10 C on one horizontal layer (the paper: z = 14 m).
Concentrations span hundreds of decades (the Gaussian tails are kept in float64), so both panels
show about ``decades`` decades below the map's peak (rounded out to whole decades); cells below
that are left out of (a) and drawn in the lowest band of (b).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the "3d" projection)

from plumetrace.envs import render as draw
from plumetrace.errors import check
from plumetrace.files import atomic_write
from plumetrace.scenarios.dataset import MapDataset
from plumetrace.scenarios.generate import GridConfig

DEFAULT_DECADES = 8.0
SOURCE_STYLE = dict(marker="*", s=220, c="red", edgecolors="black", linewidths=0.8, zorder=5)


def layer_of(dataset: MapDataset, height: float | None, map_id: int) -> int:
    """Grid layer k of a height in metres (nearest layer); None: the first source's layer."""
    grid = dataset.grid
    if height is None:
        return int(dataset.cells[map_id, 0, 2])
    top = (grid.nz - 1) * grid.cell_size
    check(np.isfinite(height) and 0 <= height <= top, f"height {height!r} m is outside the grid's 0..{top:g} m")
    return int(np.rint(height / grid.cell_size))


def _source_label(n: int, src) -> str:
    return f"S{n}: u={src.wind_speed:g} m/s, Q={src.emission_rate:g} g/s, H={src.height:g} m, {src.stability}"


def _log_range(field: np.ndarray, decades: float) -> tuple[float, float] | None:
    peak = float(field.max())
    if not peak > 0:
        return None
    top = float(np.ceil(np.log10(peak)))
    return float(np.floor(np.log10(peak) - decades)), top


def fig1(dataset: MapDataset, map_id: int, height: float | None = None, decades: float = DEFAULT_DECADES) -> Figure:
    """The paper's Fig. 1 for one map: 3-D scatter (a) and contour at a height (b)."""
    m = dataset.check_map_id(map_id)
    check(np.isfinite(decades) and decades > 0, f"decades {decades!r} must be > 0")
    k = layer_of(dataset, height, m)
    field, sources = dataset.fields[m], dataset.sources(m)
    fig = Figure(figsize=(13, 5.5), layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(
        f"map {m} ({dataset.config.scheme}, wind towards {dataset.config.wind_direction:g} deg)\n"
        + "; ".join(_source_label(n + 1, s) for n, s in enumerate(sources)),
        fontsize=9,
    )
    log_range = _log_range(field, decades)
    wind = dataset.config.wind_direction
    _scatter_panel(fig, dataset.grid, field, sources, log_range, wind)
    _contour_panel(fig, dataset.grid, field, sources, log_range, k, decades, wind)
    return fig


def _extent(grid: GridConfig) -> list[float]:
    """The grid's far edge along x, y, z in metres (the last cell's coordinates)."""
    return [(n - 1) * grid.cell_size for n in grid.shape]


def _scatter_panel(fig: Figure, grid: GridConfig, field: np.ndarray, sources, log_range, wind: float) -> None:
    """Panel (a): every cell within ``log_range`` coloured by log10 C, the sources and the wind."""
    x, y, z = grid.points()
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax3.set_title("(a) 3-D scatter of the plume")
    if log_range is not None:
        lo, hi = log_range
        keep = field >= 10.0**lo
        points = ax3.scatter(
            x[keep],
            y[keep],
            z[keep],
            c=np.log10(field[keep]),
            cmap="viridis",
            vmin=lo,
            vmax=hi,
            s=10,
            alpha=0.6,
            depthshade=False,
        )
        fig.colorbar(points, ax=ax3, shrink=0.7, pad=0.1, label="log10 C (g/m^3)")
    for s in sources:
        ax3.scatter([s.x], [s.y], [s.height], **SOURCE_STYLE)
    extent = _extent(grid)
    ax3.set(
        xlim=(0, extent[0]), ylim=(0, extent[1]), zlim=(0, extent[2]), xlabel="x (m)", ylabel="y (m)", zlabel="z (m)"
    )
    draw.draw_wind_3d(ax3, grid.shape, wind, grid.cell_size)


def _contour_panel(
    fig: Figure, grid: GridConfig, field: np.ndarray, sources, log_range, k: int, decades: float, wind: float
) -> None:
    """Panel (b): filled contours of log10 C on layer ``k`` (or a note when it is all below the
    range), the sources, labelled, and the wind's arrow."""
    x, y, _ = grid.points()
    extent = _extent(grid)
    ax2 = fig.add_subplot(1, 2, 2)
    z_m = k * grid.cell_size
    ax2.set_title(f"(b) contour at z = {z_m:g} m")
    layer = field[:, :, k]
    if log_range is not None and layer.max() >= 10.0 ** log_range[0]:
        lo, hi = log_range
        values = np.log10(np.maximum(layer, 10.0**lo))
        levels = np.arange(lo, hi + 0.25, 0.5 if hi - lo <= 12 else 1.0)
        filled = ax2.contourf(x[:, :, k], y[:, :, k], values, levels=levels, cmap="viridis", extend="neither")
        fig.colorbar(filled, ax=ax2, label="log10 C (g/m^3)")
    else:
        ax2.text(
            0.5,
            0.5,
            f"no concentration within {decades:g} decades\nof the peak on this layer",
            ha="center",
            va="center",
            transform=ax2.transAxes,
        )
    for n, s in enumerate(sources):
        ax2.scatter([s.x], [s.y], **SOURCE_STYLE)
        left = s.x > 0.6 * max(extent[0], grid.cell_size)  # labels near the right edge go left
        ax2.annotate(
            f"S{n + 1} (H={s.height:g} m)",
            (s.x, s.y),
            textcoords="offset points",
            xytext=(-6 if left else 6, 6),
            ha="right" if left else "left",
            fontsize=8,
        )
    ax2.set(xlim=(0, extent[0]), ylim=(0, extent[1]), xlabel="x (m)", ylabel="y (m)", aspect="equal")
    xy = [(s.x, s.y) for s in sources]
    draw.draw_wind_2d(ax2, wind, avoid=xy, extent=(0, extent[0], 0, extent[1]))


def save_fig1(
    dataset: MapDataset,
    map_id: int,
    path: str | Path,
    height: float | None = None,
    decades: float = DEFAULT_DECADES,
    dpi: int = 110,
) -> Path:
    """Render fig1 to a PNG at ``path``, atomically (no half-written file on failure)."""
    fig = fig1(dataset, map_id, height=height, decades=decades)
    path = Path(path)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))
    return path


def info_table(dataset: MapDataset, scenario: bool = False) -> str:
    """A text table: the generator settings, then one row per source of every map. A scenario
    file's one map was not drawn, so its header names no seed and no split sizes."""
    c, g = dataset.config, dataset.grid
    where = f"on a {g.nx}x{g.ny}x{g.nz} grid of {g.cell_size:g} m cells"
    wind = f"scheme {c.scheme}, wind towards {c.wind_direction:g} deg"
    header = (
        f"scenario: 1 map {where}, {dataset.n_sources} sources; {wind}"
        if scenario
        else f"{dataset.n_maps} maps {where}, {_count(c)} sources each; {wind}, "
        f"seed {c.seed}; train maps {c.n_train}, test maps {dataset.n_maps - c.n_train}"
    )
    lines = [
        header,
        f"{'map':>4} {'split':<5} {'src':>3} {'cell (i,j,k)':<14} {'H m':>6} {'Q g/s':>7} "
        f"{'u m/s':>6} {'class':<5} {'peak C g/m^3':>13}",
    ]
    for m in range(dataset.n_maps):
        split = "train" if m < c.n_train else "test"
        peak = float(dataset.fields[m].max())
        for n, (cell, s) in enumerate(zip(dataset.cells[m], dataset.sources(m))):
            cell_txt = "(" + ",".join(str(int(v)) for v in cell) + ")"
            peak_txt = f"{peak:13.4g}" if n == 0 else ""
            lines.append(
                f"{m:>4} {split:<5} {n + 1:>3} {cell_txt:<14} {s.height:>6g} {s.emission_rate:>7g} "
                f"{s.wind_speed:>6g} {s.stability:<5} {peak_txt}".rstrip()
            )
    return "\n".join(lines)


def _count(config) -> str:
    """A dataset's sources per map: "2", or "1-4" when each map draws its count."""
    return f"{config.n_sources}-{config.max_sources}" if config.varying else str(config.n_sources)
