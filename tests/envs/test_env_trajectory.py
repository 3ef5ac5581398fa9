"""Recording episodes and drawing the paper's Fig. 5-style trajectory figure and animation."""

import numpy as np
import pytest
from PIL import Image

from plumetrace.envs.core import EnvConfig, PlumeCore
from plumetrace.errors import PlumetraceError
from plumetrace.reports.trajectory import record_episode, trajectory_animation, trajectory_figure


def test_record_actions_matches_core(small_dataset):
    core = PlumeCore(small_dataset, EnvConfig(n_agents=2, max_steps=40))
    actions = np.random.default_rng(0).integers(6, size=(30, 2))
    rec = record_episode(core, actions, seed=4)
    rng = np.random.default_rng(4)
    state = core.reset(1, rng)
    np.testing.assert_array_equal(rec.paths[0], state.positions[0])
    for t in range(len(rec.rewards)):
        reward, *_ = core.step(state, actions[t][None], rng)
        np.testing.assert_array_equal(rec.paths[t + 1], state.positions[0])
        np.testing.assert_array_equal(rec.readings[t + 1], state.readings[0])
        assert rec.rewards[t] == reward[0]
    assert rec.paths.shape == (len(rec.rewards) + 1, 2, 3)


def test_record_callback_until_all_found(small_dataset):
    core = PlumeCore(small_dataset, EnvConfig(n_agents=1, max_steps=200), map_ids=[2])
    sources = core.source_cells[0]
    start = next(c for c in np.ndindex(*small_dataset.grid.shape) if not (sources == c).all(axis=1).any())

    def go_to_next_source(obs, state):  # privileged, only to produce a finished episode
        d = sources[np.flatnonzero(~state.found[0])[0]] - state.positions[0, 0]
        axis = int(np.argmax(np.abs(d)))
        return [2 * axis + (0 if d[axis] > 0 else 1)]

    rec = record_episode(core, go_to_next_source, seed=0, starts=[start])
    assert rec.terminated and not rec.truncated
    assert (rec.found_steps >= 1).all() and rec.found_steps.max() == len(rec.rewards)
    assert rec.rewards.sum() == 10 * len(sources) - (len(rec.rewards) - len(sources))
    assert rec.map_id == 2


def test_figure_and_animation_files(small_dataset, tmp_path):
    core = PlumeCore(small_dataset, EnvConfig(n_agents=3, max_steps=12))
    rec = record_episode(core, np.random.default_rng(1).integers(6, size=(12, 3)), seed=1)
    png = trajectory_figure(small_dataset, rec.map_id, rec.paths, rec.found_steps, out=tmp_path / "f" / "fig.png")
    assert png.is_file() and Image.open(png).format == "PNG"
    fig = trajectory_figure(small_dataset, rec.map_id, rec.paths, colour_by="time")
    assert fig.axes
    gif = trajectory_animation(small_dataset, rec.map_id, rec.paths, [3, None], out=tmp_path / "a.gif", max_frames=4)
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == 4
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.gif", "f", "fig.png"], "no temporary files left"


def test_bad_paths_rejected(small_dataset):
    with pytest.raises(PlumetraceError, match="must be \\(T, N, 3\\)"):
        trajectory_figure(small_dataset, 0, np.zeros((5, 3)))
    with pytest.raises(PlumetraceError, match="leave the grid"):
        trajectory_figure(small_dataset, 0, np.full((2, 1, 3), 50))
    with pytest.raises(PlumetraceError, match="map id 9"):
        trajectory_figure(small_dataset, 9, np.zeros((2, 1, 3)))
    with pytest.raises(PlumetraceError, match="one step per source"):
        trajectory_figure(small_dataset, 0, np.zeros((2, 1, 3), dtype=int), found_steps=[1])
