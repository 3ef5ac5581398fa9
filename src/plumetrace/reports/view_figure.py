"""The episode view's plotly figures (reports.view): the 3-D scene at step 0 (the plume's
isosurfaces, the no-fly cells, the wind arrow, the sources, each drone's whole path, its path so
far and its position now, the belief's and the puffs' empty traces) and the side panels (each
drone's reading per step, the belief's largest cell P and the mass of its cells drawn), with their
layouts and the indices of the traces that the page moves per step.

It is apart from reports.view, which checks the trace, builds the page's data and writes the
page, because it holds only the plotly drawing of that data.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from plumetrace.envs import render as draw
from plumetrace.reports.view_page import plotly_modules
from plumetrace.scenarios.dataset import MapDataset

if TYPE_CHECKING:
    from plumetrace.reports.view import EpisodeTrace

MAX_PLUME_CELLS = 160_000
"""Plume cells given to the isosurface; a larger grid is subsampled evenly."""
DECADES = 3.0
"""Decades of concentration below the map's peak that the isosurfaces span."""
DEAD_COLOUR = "#7f7f7f"
FOUND_COLOUR = "#2ca02c"
UNFOUND_COLOUR = "#d62728"


def _plume_trace(go, field: np.ndarray, dx: float):
    """Isosurfaces of log10 concentration over the top DECADES below the peak, or None (no plume)."""
    peak = float(field.max())
    if not peak > 0:
        return None
    stride = max(1, math.ceil((field.size / MAX_PLUME_CELLS) ** (1 / 3)))
    sub = field[::stride, ::stride, ::stride]
    top = math.log10(peak)
    value = np.log10(np.maximum(sub, peak * 10 ** -(DECADES + 1))).astype(np.float32)
    idx = np.indices(sub.shape, dtype=np.float32) * np.float32(stride * dx)
    return go.Isosurface(
        x=idx[0].ravel(),
        y=idx[1].ravel(),
        z=idx[2].ravel(),
        value=value.ravel(),
        isomin=top - DECADES,
        isomax=top - 0.25,
        surface_count=4,
        opacity=0.22,
        caps=dict(x_show=False, y_show=False, z_show=False),
        colorscale="Viridis",
        colorbar=dict(title=dict(text="log10 C (g/m^3)", side="right"), len=0.45, x=0.92, y=0.75, thickness=12),
        name="plume",
        showlegend=True,
        hoverinfo="skip",
        scene="scene",
    )


def _wind_traces(go, shape, wind_direction: float, dx: float) -> list:
    heading = np.array([math.cos(math.radians(wind_direction)), math.sin(math.radians(wind_direction))])
    nx, ny, _ = shape
    centre = np.array([(nx - 1) / 2, (ny - 1) / 2]) * dx
    length = 0.3 * min(nx, ny) * dx
    tail = centre - heading * length / 2
    tip = centre + heading * length / 2
    label = draw.wind_label(wind_direction)
    return [
        go.Scatter3d(
            x=[tail[0], tip[0]],
            y=[tail[1], tip[1]],
            z=[0, 0],
            mode="lines+text",
            text=[label, ""],
            textposition="bottom center",
            line=dict(color="#333", width=6),
            name=label,
            legendgroup="wind",
            hoverinfo="name",
        ),
        go.Cone(
            x=[tip[0]],
            y=[tip[1]],
            z=[0],
            u=[heading[0]],
            v=[heading[1]],
            w=[0],
            anchor="tail",
            sizemode="absolute",
            sizeref=0.12 * length,
            colorscale=[[0, "#333"], [1, "#333"]],
            showscale=False,
            name=label,
            legendgroup="wind",
            showlegend=False,
            hoverinfo="skip",
        ),
    ]


def _no_fly_trace(go, blocked, dx: float):
    cells = np.argwhere(np.asarray(blocked, dtype=bool))
    if len(cells) == 0:
        return None
    xyz = (cells * dx).astype(np.float32)
    return go.Scatter3d(
        x=xyz[:, 0],
        y=xyz[:, 1],
        z=xyz[:, 2],
        mode="markers",
        marker=dict(symbol="square", size=5, color="#555", opacity=0.35),
        name=f"no-fly cells ({len(cells)})",
        hoverinfo="name",
    )


def episode_figure(dataset: MapDataset, map_id: int, trace: EpisodeTrace, data: dict):
    """The plotly Figures at step 0: the 3-D scene and the side panels (readings, belief; None
    without either), and the indices of their moving traces (into ``data['traces']``)."""
    go, _ = plotly_modules("the episode view")
    dx = float(dataset.grid.cell_size)
    shape = tuple(dataset.grid.shape)
    path = np.asarray(trace.path, dtype=np.float64) * dx
    steps, n = path.shape[:2]
    traces: list = []
    moving: dict[str, object] = {}

    plume = _plume_trace(go, dataset.fields[map_id], dx)
    if plume is not None:
        traces.append(plume)
    blocked = getattr(dataset, "blocked", None)
    if blocked is not None:
        no_fly = _no_fly_trace(go, blocked[map_id], dx)
        if no_fly is not None:
            traces.append(no_fly)
    traces += _wind_traces(go, shape, dataset.config.wind_direction, dx)
    for a in range(n):  # the whole path, faint
        traces.append(
            go.Scatter3d(
                x=path[:, a, 0],
                y=path[:, a, 1],
                z=path[:, a, 2],
                mode="lines",
                line=dict(color=data["colours"][a], width=2),
                opacity=0.18,
                name=f"drone {a}: whole path",
                legendgroup=f"drone{a}",
                showlegend=False,
                hoverinfo="skip",
            )
        )
    sources = np.asarray(data["sources"], dtype=np.float64) * dx
    moving["sources"] = len(traces)
    traces.append(
        go.Scatter3d(
            x=sources[:, 0],
            y=sources[:, 1],
            z=sources[:, 2],
            mode="markers",
            marker=dict(symbol="diamond", size=9, color=UNFOUND_COLOUR, line=dict(color="black", width=1)),
            name="sources (green: found)",
            text=[f"source {m}" for m in range(len(sources))],
            hoverinfo="text",
        )
    )
    moving["trails"] = list(range(len(traces), len(traces) + n))
    for a in range(n):
        traces.append(
            go.Scatter3d(
                x=path[:1, a, 0],
                y=path[:1, a, 1],
                z=path[:1, a, 2],
                mode="lines",
                line=dict(color=data["colours"][a], width=5),
                name=f"drone {a}",
                legendgroup=f"drone{a}",
                hoverinfo="skip",
            )
        )
    moving["heads"] = len(traces)
    traces.append(
        go.Scatter3d(
            x=path[0, :, 0],
            y=path[0, :, 1],
            z=path[0, :, 2],
            mode="markers",
            marker=dict(symbol="circle", size=6, color=data["colours"], line=dict(color="black", width=1)),
            name="drones now (x: failed)",
            text=[f"drone {a}" for a in range(n)],
            hoverinfo="text",
        )
    )
    if data["belief"] is not None:
        peak = max(max(p) if p else 0.0 for p in data["belief"]["p"]) or 1.0
        moving["belief"] = len(traces)
        data["belief"]["cmax"] = peak
        marker = dict(
            symbol="square",
            color=[],
            cmin=0.0,
            cmax=peak,
            colorscale=[[0.0, "#fdae61"], [0.5, "#e34a33"], [1.0, "#7f0000"]],
            opacity=0.55,
            colorbar=dict(title=dict(text="belief P", side="right"), len=0.45, x=0.92, y=0.25, thickness=12),
        )
        traces.append(_per_step_markers(go, marker, f"belief: top {data['belief']['k']} cells"))
    if data["puffs"] is not None:
        moving["puffs"] = len(traces)
        marker = dict(symbol="circle", color="#1f77b4", opacity=0.5)
        traces.append(_per_step_markers(go, marker, "puffs (moving plume)"))
    side: list = []
    _reading_traces(go, side, moving, data, steps)
    data["traces"] = moving
    scene_layout, side_layout = _layout(shape, dx, data)
    return go.Figure(data=traces, layout=scene_layout), (go.Figure(data=side, layout=side_layout) if side else None)


def _per_step_markers(go, marker: dict, name: str):
    """An empty 3-D marker trace that the page fills at every step (positions, sizes, text)."""
    return go.Scatter3d(x=[], y=[], z=[], mode="markers", marker={**marker, "size": []}, name=name, hoverinfo="text")


def _reading_traces(go, traces: list, moving: dict, data: dict, steps: int) -> None:
    n = data["agents"]
    t = np.arange(steps)
    if data["readings"] is not None:
        readings = np.asarray(data["readings"]).reshape(steps, n)
        for a in range(n):
            traces.append(
                go.Scatter(
                    x=t,
                    y=readings[:, a],
                    mode="lines",
                    line=dict(color=data["colours"][a], width=1.3),
                    name=f"drone {a} reading",
                    legendgroup=f"drone{a}",
                    showlegend=False,
                    xaxis="x",
                    yaxis="y",
                    hovertemplate=f"drone {a}: step %{{x}}, reading %{{y:.3g}}<extra></extra>",
                )
            )
        moving["now"] = len(traces)
        traces.append(
            go.Scatter(
                x=[0] * n,
                y=readings[0].tolist(),
                mode="markers",
                marker=dict(color=data["colours"], size=8, line=dict(color="black", width=1)),
                name="readings now",
                showlegend=False,
                xaxis="x",
                yaxis="y",
                hoverinfo="x+y",
            )
        )
    if data["belief"] is not None:
        b = data["belief"]
        for key, label, colour in (("peak", "largest cell P", "#d62728"), ("mass", f"mass of top {b['k']}", "#ff7f0e")):
            traces.append(
                go.Scatter(
                    x=np.arange(len(b[key])),
                    y=b[key],
                    mode="lines",
                    line=dict(color=colour, width=1.5),
                    name=f"belief: {label}",
                    xaxis="x2",
                    yaxis="y2",
                )
            )


def _layout(shape, dx: float, data: dict) -> dict:
    nx, ny, nz = shape
    has_readings, has_belief = data["readings"] is not None, data["belief"] is not None
    steps = data["steps"]
    shapes = []
    top = [0.56, 1.0] if has_belief else [0.0, 1.0]
    low = [0.0, 0.42] if has_readings else [0.0, 1.0]
    axes = []
    if has_readings:
        axes.append(("x", "y"))
    if has_belief:
        axes.append(("x2", "y2"))
    for xa, ya in axes:  # the step cursor, then found events and failures on each panel
        shapes.append(_vline(0, xa, ya, "#000", "solid", 1.5))
        for step in data["found"]:
            if step >= 0:
                shapes.append(_vline(step, xa, ya, FOUND_COLOUR, "dash", 1.2))
        for step in data["fail"]:
            if step >= 0:
                shapes.append(_vline(step, xa, ya, DEAD_COLOUR, "dot", 1.2))
    data["cursors"] = [i for i, s in enumerate(shapes) if s["line"]["dash"] == "solid"]
    scene = dict(
        template="plotly_white",
        margin=dict(l=0, r=0, t=10, b=10),
        legend=dict(x=0.0, y=1.0, bgcolor="rgba(255,255,255,0.7)", font=dict(size=11)),
        scene=dict(
            domain=dict(x=[0.0, 0.9], y=[0.0, 1.0]),
            xaxis=dict(title="x (m)", range=[-0.5 * dx, (nx - 0.5) * dx]),
            yaxis=dict(title="y (m)", range=[-0.5 * dx, (ny - 0.5) * dx]),
            zaxis=dict(title="z (m)", range=[0, (nz - 0.5) * dx]),
            aspectmode="manual",  # the grid's proportions, whatever the traces hold
            aspectratio=dict(x=1.0, y=ny / nx, z=nz / nx),
            camera=dict(eye=dict(x=-1.4, y=-1.5, z=0.9)),
            uirevision="keep",
        ),
        uirevision="keep",
        hovermode="closest",
    )
    side = dict(
        template="plotly_white",
        margin=dict(l=60, r=10, t=10, b=60),
        legend=dict(orientation="h", x=0.0, y=-0.1, yanchor="top", font=dict(size=11)),
        shapes=shapes,
        uirevision="keep",
        hovermode="closest",
    )
    if has_readings:
        side["xaxis"] = dict(domain=[0.0, 1.0], range=[0, max(steps, 1)], anchor="y", title="step")
        side["yaxis"] = dict(domain=top, anchor="x", title="reading (g/m^3)")
    if has_belief:
        side["xaxis2"] = dict(domain=[0.0, 1.0], range=[0, max(steps, 1)], anchor="y2", title="step")
        side["yaxis2"] = dict(domain=low, anchor="x2", title="belief", range=[0, 1.02])
    return scene, side


def _vline(x: float, xref: str, yref: str, colour: str, dash: str, width: float) -> dict:
    return dict(
        type="line",
        x0=x,
        x1=x,
        xref=xref,
        y0=0,
        y1=1,
        yref=f"{yref} domain",
        line=dict(color=colour, dash=dash, width=width),
    )
