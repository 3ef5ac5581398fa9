"""The rgb_array frame: a fixed shape per env, no blank region, a wind compass that points along
the heading, and the drones in the one palette."""

from pathlib import Path

import numpy as np
import pytest

from plumetrace.envs import PlumeTraceEnv
from plumetrace.envs import render as draw
from plumetrace.scenarios.scenario_file import load_scenario

LEAK = Path(__file__).resolve().parents[2] / "examples" / "leak.toml"  # 20 x 20 x 10 cells, wind 30 deg


def frames(dataset, n_steps=25, seed=0, **kwargs):
    env = PlumeTraceEnv(dataset=dataset, render_mode="rgb_array", **kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [env.render()]
    for _ in range(n_steps):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        out.append(env.render())
        if terminated or truncated:
            break
    return env, out


def panel_of(frame, grid_shape, n_agents):
    px, height, width = draw.frame_size(grid_shape, n_agents)
    assert frame.shape == (height, width, 3)
    return frame[:, width - draw.PANEL_WIDTH :]


@pytest.mark.parametrize("which", ["leak", "small"])
def test_frames_have_a_fixed_shape_and_no_blank_region(which, small_dataset):
    dataset = load_scenario(LEAK) if which == "leak" else small_dataset
    env, shots = frames(dataset, n_agents=3)
    shape = draw.frame_size(dataset.grid.shape, 3)[1:] + (3,)
    assert {f.shape for f in shots} == {shape}
    for frame in shots[:: max(1, len(shots) // 3)]:
        height, width = frame.shape[:2]
        # every quarter of the frame and each half of the panel shows something: the old frame
        # left the part under the side view white when the grid is lower than it is deep
        quarters = [frame[r : r + height // 2, c : c + width // 2] for r in (0, height // 2) for c in (0, width // 2)]
        panel = panel_of(frame, dataset.grid.shape, 3)
        halves = [panel[: height // 2], panel[height // 2 :]]
        for part in quarters + halves:
            assert part.reshape(-1, 3).std(axis=0).max() > 20
        white = np.all(frame == 255, axis=2)
        assert white.mean() < 0.05, "only the thin gaps between the views are white"


def test_the_panel_shows_the_step_and_readings(small_dataset):
    env, shots = frames(small_dataset, n_steps=3)
    panels = [panel_of(f, small_dataset.grid.shape, 2) for f in shots]
    assert not np.array_equal(panels[0], panels[1]), "the step and the readings changed"
    px = draw.frame_size(small_dataset.grid.shape, 2)[0]
    views = [f[:, : small_dataset.grid.nx * px] for f in shots]
    assert any(not np.array_equal(views[0], v) for v in views[1:]), "the drones moved"


def arrow_direction(frame, grid_shape, n_agents) -> np.ndarray:
    """(x, y) of the compass's bright pixels around its centre: the arrowhead pulls it forwards."""
    panel = panel_of(frame, grid_shape, n_agents)
    top, size = draw.COMPASS_TOP, draw.COMPASS_SIZE
    box = panel[top : top + size, 8 : 8 + size]
    rows, cols = np.nonzero(np.all(box == draw.TEXT_RGB, axis=2))
    assert len(rows) > 50
    centre = (size - 1) / 2
    return np.array([cols.mean() - centre, centre - rows.mean()])


@pytest.mark.parametrize("heading", [0.0, 30.0, 90.0, 200.0, 270.0])
def test_the_compass_points_along_the_wind(heading):
    field = np.zeros((6, 5, 4))
    field[3, 2, 1] = 1.0
    frame = draw.frame_rgb(field, np.array([[1, 1, 1]]), [False], np.array([[0, 0, 0]]), wind_direction=heading)
    x, y = arrow_direction(frame, field.shape, 1)
    angle = np.rad2deg(np.arctan2(y, x)) % 360
    assert min(abs(angle - heading), 360 - abs(angle - heading)) < 8, (heading, angle)


def test_the_env_frame_shows_the_maps_wind():
    dataset = load_scenario(LEAK)
    _, shots = frames(dataset, n_steps=1)
    x, y = arrow_direction(shots[0], dataset.grid.shape, 2)
    assert abs(np.rad2deg(np.arctan2(y, x)) - 30.0) < 8


def test_drones_use_the_one_palette(small_dataset):
    env, shots = frames(small_dataset, n_steps=0, n_agents=3)
    frame, px = shots[0], draw.frame_size(small_dataset.grid.shape, 3)[0]
    ny, checked = small_dataset.grid.ny, 0
    for agent, (i, j, _) in enumerate(env.state.positions[0]):
        centre = frame[(ny - 1 - j) * px + px // 2, i * px + px // 2]
        if sum(int(a) == i and int(b) == j for a, b, _ in env.state.positions[0]) == 1:  # not hidden by another
            assert tuple(centre) == tuple(draw.agent_rgb(agent))
            checked += 1
        assert draw.agent_colour(agent) == "#{:02x}{:02x}{:02x}".format(*draw.agent_rgb(agent))
    assert checked >= 2
