"""The HTML views in a real headless browser: Debian's Chromium (/usr/bin/chromium, which .ci/run
installs when it is missing) driven by Python playwright. Each page loads from a file with every
network request refused, with no script error; moving the slider changes the step the figure
draws; screenshots are not blank and differ between steps."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("plotly")

from plumetrace.reports.view_page import HEADLESS_CHROMIUM_ARGS  # noqa: E402

CHROMIUM = Path(os.environ.get("PLUMETRACE_CHROMIUM", "/usr/bin/chromium"))
READY_MS = 120_000  # a generous bound on a loaded 2-core machine with software WebGL; no time is asserted

REQUIRED = os.environ.get("PLUMETRACE_BROWSER_TESTS") == "required"
"""Set by .ci/run once it has Chromium: then a missing browser or playwright fails these tests
instead of skipping them."""


@pytest.fixture(scope="module")
def browser():
    give_up = pytest.fail if REQUIRED else pytest.skip
    if not CHROMIUM.is_file():
        give_up(f"no Chromium at {CHROMIUM} (CI installs Debian's chromium: .ci/run)")
    try:
        from playwright import sync_api
    except ImportError:
        give_up("playwright is not installed (it is in the [test] extra)")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=list(HEADLESS_CHROMIUM_ARGS))
        yield browser
        browser.close()


class Page:
    """One page opened from a file, with what it logged and tried to fetch."""

    def __init__(self, browser, path: Path):
        self.page = browser.new_page(viewport={"width": 1280, "height": 860})
        self.errors: list[str] = []
        self.fetched: list[str] = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.route("**/*", self._route)
        self.page.goto(Path(path).resolve().as_uri(), timeout=READY_MS)
        self.page.wait_for_function("window.plumetraceReady === true", timeout=READY_MS, polling=50)

    def _route(self, route):
        url = route.request.url
        if url.startswith("file:"):
            return route.continue_()
        self.fetched.append(url)
        return route.abort()

    def js(self, expression: str):
        return self.page.evaluate(expression)

    def pixels(self, selector: str = "#view") -> np.ndarray:
        from PIL import Image

        png = self.page.locator(selector).screenshot()
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)

    def close(self):
        self.page.close()


def move_slider(page: Page, step: int) -> None:
    page.js(
        "(() => { const s = document.getElementById('step'); s.value = " + str(int(step)) + "; "
        "s.dispatchEvent(new Event('input', {bubbles: true})); })()"
    )


@pytest.fixture(scope="module")
def episode_page(tmp_path_factory):
    pytest.importorskip("numba")
    from plumetrace.cli import main

    root = tmp_path_factory.mktemp("browser")
    dataset = root / "small.npz"
    assert main(["maps", "generate", "--out", str(dataset), "--grid", "10", "9", "6", "--n-maps", "2", "--quiet"]) == 0
    page = root / "episode.html"
    argv = ["view", "--policy", "bayes", "--scenario", str(dataset), "--agents", "3", "--faults", "failures"]
    assert main([*argv, "--max-steps", "40", "--out", str(page)]) == 0
    return page


def test_the_episode_view_loads_and_the_slider_moves_the_drawing(browser, episode_page):
    page = Page(browser, episode_page)
    try:
        assert page.errors == [] and page.fetched == []
        data = page.js("DATA")
        steps, n, dx = data["steps"], data["agents"], data["dx"]
        assert steps >= 2 and page.js("window.plumetraceView.nSteps") == steps
        traces = data["traces"]
        path = np.array(data["path"]).reshape(steps + 1, n, 3) * dx

        def drawn():
            head = f"gd.data[{traces['heads']}]"
            heads = page.js(f"[{head}.x, {head}.y, {head}.z]")
            trail = page.js(f"gd.data[{traces['trails'][0]}].x.length")
            return np.array(heads, dtype=np.float64).T, trail

        heads, trail = drawn()
        np.testing.assert_allclose(heads, path[0])
        assert trail == 1
        before = page.pixels()
        target = steps // 2 + 1
        move_slider(page, target)
        assert page.js("window.plumetraceView.step()") == target
        heads, trail = drawn()
        np.testing.assert_allclose(heads, path[target])
        assert trail == target + 1
        assert f"step {target}" in page.js("document.getElementById('status').innerText")
        assert page.js("document.getElementById('steplabel').textContent") == f"step {target} / {steps}"
        after = page.pixels()
        for image in (before, after):  # not blank: many colours over the figure
            assert image.std() > 10 and (image.min(axis=2) < 200).mean() > 0.01
        scene = slice(None), slice(0, int(before.shape[1] * 0.6))  # the 3-D scene (WebGL) part
        assert np.abs(before[scene] - after[scene]).max(axis=2).__gt__(30).sum() > 50  # the drawing moved
        if data["belief"] is not None:  # the planner's belief cells follow the step
            drawn_cells = page.js(f"gd.data[{traces['belief']}].x.length")
            assert drawn_cells == len(data["belief"]["cells"][min(target, len(data["belief"]["cells"]) - 1)])
        page.js("document.getElementById('play').click()")
        page.page.wait_for_function(f"window.plumetraceView.step() > {target}", timeout=READY_MS)
        page.js("document.getElementById('play').click()")  # pause
        assert page.errors == [] and page.fetched == []
    finally:
        page.close()


def test_the_puffs_of_a_moving_plume_move_with_the_slider(browser, tmp_path):
    from plumetrace.cli import main

    dataset = tmp_path / "small.npz"
    assert main(["maps", "generate", "--out", str(dataset), "--grid", "10", "9", "6", "--n-maps", "1", "--quiet"]) == 0
    argv = ["view", "--policy", "greedy", "--scenario", str(dataset), "--agents", "2", "--max-steps", "30"]
    assert main([*argv, "--plume", "puff", "--meander", "10", "--out", str(tmp_path / "puffs.html")]) == 0
    page = Page(browser, tmp_path / "puffs.html")
    try:
        assert page.errors == [] and page.fetched == []
        puffs, steps = page.js("DATA.puffs"), page.js("DATA.steps")
        drawn = f"gd.data[{page.js('DATA.traces.puffs')}]"
        seen = []
        for target in (0, steps):
            move_slider(page, target)
            xyz = page.js(f"[{drawn}.x, {drawn}.y, {drawn}.z]")
            np.testing.assert_allclose(np.array(xyz, dtype=np.float64), np.array(puffs[target][:3]))
            seen.append(np.array(xyz[0], dtype=np.float64))
        assert seen[0].shape != seen[1].shape or np.abs(seen[0] - seen[1]).max() > 0.5  # they moved
        assert page.errors == []
    finally:
        page.close()


def test_the_results_view_loads(browser, tmp_path):
    from plumetrace.reports.view_results import write_results_view

    stored = Path(__file__).resolve().parents[2] / "benchmarks" / "results"
    records = [json.loads(p.read_text()) for p in sorted(stored.glob("*.json"))[:3]]
    if not records:
        pytest.skip("no stored results")
    out = write_results_view(tmp_path / "results.html", records)
    page = Page(browser, out)
    try:
        assert page.errors == [] and page.fetched == []
        assert page.js("document.querySelectorAll('#table tr').length") >= 3
        image = page.pixels()
        assert image.std() > 15
    finally:
        page.close()
