"""Map figures (trajectory, belief, Fig. 1): axes named x/y/z whatever the wind, a wind arrow
along the heading with its degrees on every one, one drone palette, and the belief's legend."""

from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.offsetbox import AnchoredOffsetbox
from matplotlib.patches import FancyArrowPatch
from matplotlib.text import Text

from plumetrace.envs import render as draw
from plumetrace.physics import Source
from plumetrace.reports.belief import belief_fig, belief_figure
from plumetrace.reports.maps import fig1
from plumetrace.reports.trajectory import trajectory_figure
from plumetrace.scenarios import GridConfig
from plumetrace.scenarios.dataset import from_sources
from plumetrace.scenarios.scenario_file import load_scenario

LEAK = Path(__file__).resolve().parents[2] / "examples" / "leak.toml"  # wind towards 30 degrees


def west() -> object:
    """A scenario with the wind towards 270 degrees (-y)."""
    sources = [
        Source(x=7, y=10, height=2, emission_rate=10, wind_speed=4, stability="C"),
        Source(x=3, y=9, height=1, emission_rate=5, wind_speed=4, stability="D"),
    ]
    return from_sources(sources, GridConfig(14, 12, 6), wind_direction=270.0)


PATHS = np.array(
    [[[1, 1, 1], [10, 2, 3], [5, 5, 0]], [[2, 1, 1], [10, 3, 3], [5, 6, 0]], [[2, 2, 1], [9, 3, 3], [6, 6, 0]]]
)


def history(dataset, n=3):
    size = int(np.prod(dataset.grid.shape))
    rng = np.random.default_rng(0)
    return [p / p.sum() for p in rng.random((n, size))]


def figures(dataset):
    return {
        "trajectory": trajectory_figure(dataset, 0, PATHS, [1, -1]),
        "belief": belief_fig(dataset, 0, PATHS, history(dataset)),
        "fig1": fig1(dataset, 0),
    }


def labels(fig) -> list[str]:
    out = []
    for ax in fig.axes:
        out += [ax.get_xlabel(), ax.get_ylabel()] + ([ax.get_zlabel()] if hasattr(ax, "get_zlabel") else [])
    return [t for t in out if t]


def texts(fig) -> list[str]:
    return [t.get_text() for t in fig.findobj(Text)]


def arrow_angles(fig) -> list[float]:
    """The heading in degrees of every wind arrow in ``fig`` (3-D quivers and 2-D boxes)."""
    angles = []
    for artist in fig.findobj(lambda a: a.get_gid() == draw.WIND_GID):
        if isinstance(artist, FancyArrowPatch):
            (x0, y0), (x1, y1) = artist._posA_posB  # tail, tip (points): no public getter
        else:
            (x0, x1), (y0, y1), _ = artist.get_data_3d()  # the shaft on the ground, tail to tip
        angles.append(float(np.rad2deg(np.arctan2(y1 - y0, x1 - x0)) % 360))
    return angles


@pytest.mark.parametrize("which,heading", [("west", 270.0), ("leak", 30.0)])
def test_axes_are_named_by_the_grid_and_the_wind_is_drawn(which, heading):
    dataset = west() if which == "west" else load_scenario(LEAK)
    for name, fig in figures(dataset).items():
        names = labels(fig)
        assert names and not any("downwind" in t for t in names), (name, names)
        assert {"x (m)", "y (m)"} <= set(names) or {"x (cells)", "y (cells)"} <= set(names), (name, names)
        angles = arrow_angles(fig)
        panels = {"trajectory": 1, "belief": 3, "fig1": 2}[name]  # one arrow per map panel
        assert len(angles) == panels, (name, angles)
        for angle in angles:
            assert min(abs(angle - heading), 360 - abs(angle - heading)) < 1.0, (name, angle)
        assert any(f"{heading:g}\N{DEGREE SIGN}" in t for t in texts(fig)), name


def test_the_2d_wind_box_sits_in_the_corner_away_from_the_sources():
    fig = belief_fig(west(), 0, PATHS[:1, :1], history(west(), 1))
    (box,) = [a for a in fig.axes[0].artists if isinstance(a, AnchoredOffsetbox)]
    assert box.loc == 4  # lower right: the sources are at the top, the drone at (1, 1)


def drone_colours(fig) -> dict[int, str]:
    colours = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            if line.get_label().startswith("drone "):
                colours[int(line.get_label().split()[1])] = to_hex(line.get_color())
    return colours


def test_every_figure_and_the_frame_use_one_palette():
    dataset = west()
    trajectory = drone_colours(trajectory_figure(dataset, 0, PATHS))
    fig = belief_fig(dataset, 0, PATHS, history(dataset))
    belief = drone_colours(fig) | {i: c for i, c in enumerate(legend_colours(fig))}
    expected = {a: draw.agent_colour(a) for a in range(PATHS.shape[1])}
    assert trajectory == expected
    assert belief == expected
    # the belief's paths themselves, not only its legend: drone a's path ends at its last cell
    paths = {to_hex(line.get_color()) for line in fig.axes[0].get_lines() if line.get_linestyle() == "-"}
    assert paths == set(expected.values())
    assert [to_hex(tuple(int(v) / 255 for v in draw.agent_rgb(a))) for a in range(3)] == list(expected.values())


def legend_colours(fig) -> list[str]:
    (legend,) = fig.legends
    return [to_hex(h.get_color()) for h in legend.legend_handles if h.get_label().startswith("drone ")]


def test_the_belief_figure_has_a_legend_and_a_named_colour_bar(tmp_path):
    dataset = load_scenario(LEAK)
    fig = belief_fig(dataset, 0, PATHS, history(dataset))
    (legend,) = fig.legends
    entries = [t.get_text() for t in legend.get_texts()]
    assert [e for e in entries if e.startswith("drone ")] == [f"drone {a} (path, now)" for a in range(3)]
    assert "true sources" in entries
    assert "P(source in column)" in labels_of_colour_bars(fig)
    out = belief_figure(dataset, 0, PATHS, history(dataset), out=tmp_path / "b.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def labels_of_colour_bars(fig) -> list[str]:
    return [ax.get_ylabel() for ax in fig.axes if ax.get_label() == "<colorbar>"]


def test_scene_rgb_draws_the_wind():
    field = np.zeros((6, 5, 4))
    field[2, 2, 1] = 1.0
    cells = np.array([[1, 2, 1]])
    still = draw.scene_rgb(field, cells, [False], PATHS[:, :1], wind_direction=0.0)
    turned = draw.scene_rgb(field, cells, [False], PATHS[:, :1], wind_direction=90.0)
    assert still.shape == turned.shape and not np.array_equal(still, turned)
