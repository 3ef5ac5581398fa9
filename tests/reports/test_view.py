"""The episode view (reports.view, ``plumetrace view``, ``simulate --html``) without a browser:
the file is self-contained, carries what the page draws, stays small, and watching an episode
changes nothing in it. The page in a real browser: test_view_browser.py."""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("plotly")

from plumetrace.cli import main  # noqa: E402
from plumetrace.reports.view import EpisodeTrace, episode_data, episode_html, write_episode_view  # noqa: E402
from plumetrace.scenarios import load  # noqa: E402


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "small.npz"
    assert main(["maps", "generate", "--out", str(path), "--grid", "8", "7", "5", "--n-maps", "2", "--quiet"]) == 0
    return path


@pytest.fixture(autouse=True)
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)


def page_data(path: Path) -> dict:
    """The page's DATA constant."""
    text = Path(path).read_text(encoding="utf-8")
    match = re.search(r"const DATA = (.*?);</script>", text, re.S)
    assert match, "no DATA in the page"
    return json.loads(match.group(1).replace("<\\/", "</"))


def page_figure(path: Path) -> dict:
    text = Path(path).read_text(encoding="utf-8")
    match = re.search(r"const FIGURE = (.*?);\nconst SIDE", text, re.S)
    assert match, "no FIGURE in the page"
    return json.loads(match.group(1).replace("<\\/", "</"))


def assert_self_contained(text: str) -> None:
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I), "a script loaded from elsewhere"
    assert not re.search(r"<link[^>]*\bhref\s*=\s*[\"']?https?:", text, re.I), "a stylesheet loaded from the net"
    assert "Plotly.newPlot" in text and len(text) > 1_500_000  # plotly.js itself is inside


def one_line_error(capsys, *named):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("plumetrace: error:"), err
    for text in named:
        assert text in err, (text, err)


def test_view_writes_one_offline_file_with_the_episode(dataset_file, capsys):
    args = ["--policy", "greedy", "--scenario", str(dataset_file), "--agents", "3", "--max-steps", "30"]
    assert main(["view", *args, "--faults", "failures", "--sensor", "ideal", "--out", "v/episode.html"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("view: v/episode.html (") and out.rstrip().endswith("MB)")
    page = Path("v/episode.html")
    text = page.read_text(encoding="utf-8")
    assert_self_contained(text)
    assert "plotly.js (gl3d - minified)" in text  # the partial bundle, not the full library
    assert 1.5e6 < page.stat().st_size < 8e6
    data = page_data(page)
    steps, n = data["steps"], data["agents"]
    assert n == 3 and 1 <= steps <= 30
    path = np.array(data["path"]).reshape(steps + 1, n, 3)
    readings = np.array(data["readings"]).reshape(steps + 1, n)
    dataset = load(dataset_file)
    conc = dataset.fields[0][tuple(path.reshape(-1, 3).T)].reshape(steps + 1, n)
    # the ideal sensor reads the field (or 0 under its floor), at every step the start and the last included
    assert np.all((readings == 0) | np.isclose(readings, conc, rtol=1e-3)), (readings, conc)
    assert (readings > 0).any()
    assert sum(s >= 0 for s in data["fail"]) == 1  # the failures profile fails one drone
    assert data["belief"] is None and data["puffs"] is None
    kinds = [t["type"] for t in page_figure(page)["data"]]
    assert kinds.count("isosurface") == 1 and "cone" in kinds


def test_the_vendored_plotly_bundle_is_the_one_its_readme_names():
    import hashlib

    from plumetrace.reports.view_page import GL3D_BUNDLE

    readme = (GL3D_BUNDLE.parent / "README.md").read_text(encoding="utf-8")
    digest = re.search(r"sha256 `([0-9a-f]{64})`", readme).group(1)
    assert hashlib.sha256(GL3D_BUNDLE.read_bytes()).hexdigest() == digest
    version = re.search(r"plotly.js-gl3d-dist-min@([0-9.]+)", readme).group(1)
    assert f"plotly.js (gl3d - minified) v{version}" in GL3D_BUNDLE.read_text(encoding="utf-8")[:200]


def test_a_page_with_traces_outside_the_bundle_embeds_the_full_plotly():
    go = pytest.importorskip("plotly.graph_objects")
    from plumetrace.reports.view_page import plotly_js

    gl3d = plotly_js(go.Figure(go.Scatter3d(x=[0], y=[0], z=[0])), None)
    full = plotly_js(go.Figure(go.Scatter3d(x=[0], y=[0], z=[0])), go.Figure(go.Bar(x=[0], y=[1])))
    assert "(gl3d - minified)" in gl3d[:200] and "(gl3d" not in full[:200] and len(full) > 2 * len(gl3d)


def test_watching_changes_nothing_in_the_episode(dataset_file, tmp_path):
    from plumetrace.cli.view import Watch, trace_of
    from plumetrace.evaluation.runner import make_suite_policy
    from plumetrace.evaluation.simulate import one_episode_suite, simulate_episode

    dataset = load(dataset_file)
    for name in ("greedy", "random", "bayes"):
        if name == "bayes":
            pytest.importorskip("numba")
        suite = one_episode_suite(dataset, 1, 2, 40, 5, "paper", "small", "failures")
        plain = simulate_episode(make_suite_policy(name, suite, dataset, seed=3), suite, dataset, name)
        watch = Watch(make_suite_policy(name, suite, dataset, seed=3))
        if hasattr(watch, "record_belief"):
            watch.record_belief = True  # set on the wrapped planner
        watched = simulate_episode(watch, suite, dataset, name)
        assert watched.record == plain.record, name
        trace = trace_of(watch, watched, name)
        assert trace.readings.shape == trace.alive.shape == watched.path.shape[:2]
        assert (trace.belief is not None) == (name == "bayes")


def test_simulate_html_writes_the_view_beside_the_figures(dataset_file, capsys):
    pytest.importorskip("numba")
    args = ["simulate", "--policy", "bayes", "--scenario", str(dataset_file), "--max-steps", "12", "--out", "sim"]
    assert main([*args, "--html", "sim/view.html"]) == 0
    out = capsys.readouterr().out
    assert "view: sim/view.html" in out and "episode: sim/episode.json" in out
    data = page_data(Path("sim/view.html"))
    record = json.loads(Path("sim/episode.json").read_text())
    assert data["path"] == np.array(record["path"]).reshape(-1).tolist()
    assert data["found"] == record["found_steps"]
    belief = data["belief"]
    assert len(belief["cells"]) == min(record["steps"], 12) and all(len(c) <= belief["k"] for c in belief["cells"])
    assert all(p == sorted(p, reverse=True) for p in belief["p"])  # the most probable first
    assert main(args) == 0 and Path("sim/view.html").exists()  # without --html the page is left alone


@pytest.mark.parametrize(
    "argv,named",
    [
        (["--out", "v.png"], "must name an .html file"),
        (["--out", "."], "must name an .html file"),
        (["--top-cells", "0"], "--top-cells 0 must be an integer >= 1"),
        (["--max-steps", "0"], "max_steps 0 must be an integer >= 1"),
    ],
)
def test_bad_view_input_is_one_line(dataset_file, argv, named, capsys):
    assert main(["view", "--policy", "greedy", "--scenario", str(dataset_file), *argv]) == 2
    one_line_error(capsys, named)
    assert not list(Path(".").glob("*.html"))


def test_simulate_html_must_be_a_page(dataset_file, capsys):
    args = ["simulate", "--policy", "greedy", "--scenario", str(dataset_file), "--out", "sim", "--html", "v.txt"]
    assert main(args) == 2
    one_line_error(capsys, "simulate --html 'v.txt' must name an .html file")
    assert not Path("sim").exists()  # refused before any work


def test_without_plotly_the_view_is_one_line(dataset_file, monkeypatch, capsys):
    for name in [m for m in sys.modules if m == "plotly" or m.startswith("plotly.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "plotly", None)
    argv = ["view", "--policy", "greedy", "--scenario", str(dataset_file), "--out", "v.html"]
    assert main(argv) == 2
    one_line_error(capsys, "view --out needs plotly, which is not installed: pip install 'plumetrace[view]'")
    argv = ["simulate", "--policy", "greedy", "--scenario", str(dataset_file), "--html", "v.html", "--out", "s"]
    assert main(argv) == 2
    one_line_error(capsys, "simulate --html needs plotly, which is not installed: pip install 'plumetrace[view]'")


def synthetic_trace(dataset, steps: int, n: int, rng, belief: bool = True, puffs: bool = False) -> EpisodeTrace:
    """A random walk of ``steps`` steps with a random belief per step (the size a planner's has)."""
    shape = np.array(dataset.grid.shape)
    moves = rng.integers(-1, 2, size=(steps, n, 3))
    path = np.cumsum(np.concatenate([rng.integers(0, shape, size=(1, n, 3)), moves]), axis=0) % shape
    cells = dataset.grid.n_cells
    return EpisodeTrace(
        path=path,
        found_steps=np.array([steps // 2] + [-1] * (dataset.n_sources - 1)),
        readings=rng.random((steps + 1, n)) * 1e-3,
        alive=np.arange(steps + 1)[:, None] < np.array([steps // 3] + [steps + 1] * (n - 1))[None, :],
        belief=[rng.dirichlet(np.full(cells, 0.05)) for _ in range(steps)] if belief else None,
        puffs=[rng.random((int(rng.integers(0, 300)), 4)) * 5 for _ in range(steps + 1)] if puffs else None,
        policy="synthetic",
    )


def test_a_long_episode_with_the_belief_stays_small(dataset_file):
    dataset = load(dataset_file)
    trace = synthetic_trace(dataset, 1000, 5, np.random.default_rng(0), puffs=True)
    data = episode_data(dataset, 0, trace, top_cells=48)
    assert all(1 <= len(c) <= 48 for c in data["belief"]["cells"])
    assert max(len(p[0]) for p in data["puffs"]) == 150  # the heaviest puffs only
    assert data["fail"] == [333, -1, -1, -1, -1]
    text = episode_html(dataset, 0, trace)
    assert len(text.encode()) < 20e6
    belief = np.asarray(trace.belief[7])
    top = np.array(data["belief"]["cells"][7])
    best = np.argsort(-belief)[:48]
    assert set(top) == set(best[belief[best] >= belief.max() * 1e-4])  # of the top cells, those not negligible
    np.testing.assert_allclose(data["belief"]["p"][7], belief[top], rtol=1e-2)


def test_no_fly_cells_are_drawn(dataset_file, tmp_path):
    dataset = load(dataset_file)
    blocked = np.zeros(dataset.fields.shape, dtype=bool)
    blocked[:, 3, :, :2] = True
    walled = dataclasses.replace(dataset, blocked=blocked)
    trace = synthetic_trace(dataset, 5, 2, np.random.default_rng(1), belief=False)
    page = write_episode_view(tmp_path / "walled.html", walled, 0, trace)
    names = [t.get("name", "") for t in page_figure(page)["data"]]
    assert f"no-fly cells ({int(blocked[0].sum())})" in names
    plain = write_episode_view(tmp_path / "plain.html", dataset, 0, trace)
    assert not any(n.startswith("no-fly") for n in (t.get("name", "") for t in page_figure(plain)["data"]))


@pytest.mark.parametrize(
    "change,named",
    [
        (dict(path=np.zeros((3, 2, 2))), "must be (T+1, N, 3) cells"),
        (dict(path=np.full((3, 2, 3), 99)), "path leaves the grid"),
        (dict(readings=np.zeros((2, 2))), "readings of shape (2, 2) must be (T+1, N) = (6, 2)"),
        (dict(belief=[np.zeros(3)]), "must each be (280,), one P per cell"),
        (dict(found_steps=np.array([1, 2, 3, 4])), "must give one step per source"),
    ],
)
def test_bad_traces_are_refused(dataset_file, tmp_path, change, named):
    from plumetrace.errors import PlumetraceError

    dataset = load(dataset_file)
    trace = dataclasses.replace(synthetic_trace(dataset, 5, 2, np.random.default_rng(2), belief=False), **change)
    with pytest.raises(PlumetraceError, match=re.escape(named)):
        write_episode_view(tmp_path / "bad.html", dataset, 0, trace)
    assert not (tmp_path / "bad.html").exists()


def test_the_small_maps_have_the_cells_the_tests_assume(dataset_file):
    assert load(dataset_file).grid.n_cells == 280


@pytest.mark.parametrize("command", ["view", "simulate"])
def test_the_puffs_of_a_moving_plume_move_with_the_step(dataset_file, command):
    """view and simulate --html on --plume puff: the page's puffs per step are the episode's own
    (envs.moving.puff_track replays them from the suite's noise seed) and they move."""
    from plumetrace.envs.moving import moving_plume, puff_track
    from plumetrace.evaluation.simulate import one_episode_suite
    from plumetrace.reports.view import MAX_PUFFS

    episode = ["--policy", "greedy", "--scenario", str(dataset_file), "--agents", "2", "--max-steps", "25"]
    episode += ["--seed", "4", "--plume", "puff", "--meander", "10"]
    if command == "view":
        assert main(["view", *episode, "--out", "puffs.html"]) == 0
    else:
        assert main(["simulate", *episode, "--out", "sim", "--html", "puffs.html"]) == 0
    data = page_data(Path("puffs.html"))
    steps = data["steps"]
    assert data["puffs"] is not None and len(data["puffs"]) == steps + 1
    dataset = load(dataset_file)
    suite = one_episode_suite(dataset, 0, 2, 25, 4, "paper", "small", "none", moving_plume(dataset, meander=10))
    track = puff_track(dataset, 0, suite.puffs, int(suite.noise_seeds[0]), steps)
    far = np.array(dataset.grid.shape) - 0.5  # cells of 1 m: the page keeps the puffs over the grid
    track = [c[np.all((c >= -0.5) & (c <= far), axis=1)] for c in track]
    for t in (0, steps // 2, steps):
        drawn = np.array(data["puffs"][t][:3]).T  # (P, 3) x, y, z
        assert 0 < len(drawn) == min(len(track[t]), MAX_PUFFS)  # the heaviest when there are more
        gap = np.abs(drawn[:, None, :] - track[t][None, :, :]).max(axis=2)  # drawn puff x replayed puff
        assert gap.min(axis=1).max() < 0.01  # each drawn puff is one of the replay's (4 digits)
        if len(track[t]) <= MAX_PUFFS:
            assert gap.min(axis=0).max() < 0.01  # and every replayed puff is drawn
    first, later = (np.array(data["puffs"][t][:2]) for t in (0, steps))
    assert first.shape != later.shape or np.abs(first - later).max() > 0.5  # the puffs moved
    names = [t.get("name", "") for t in page_figure(Path("puffs.html"))["data"]]
    assert "puffs (moving plume)" in names
