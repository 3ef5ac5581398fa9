"""The episode view's file size and how long it takes to open in headless Chromium.

    nice -n 10 .venv/bin/python benchmarks/view_size.py [--steps 1000] [--agents 5] [--opens 5] [--json out.json]
    nice -n 10 .venv/bin/python benchmarks/view_size.py --shots docs/figures   # the docs' screenshots

The page: a --steps-step episode of --agents drones on the first map of the paper's dataset, with
a belief per step over all its cells. The path is a random walk (seeded), each
drone's reading is the map's concentration at its cell, one drone fails a third of the way in,
one source is found halfway, and the belief of each step is a flat random draw over the cells
(so that every top cell is sent, the largest page):
the page carries only the top cells of a belief, so its size depends on the steps, the drones and
the number of top cells sent, not on where the belief is (a planner's real episodes are shorter).

Open time: Debian's Chromium (/usr/bin/chromium, headless, software WebGL), driven by playwright,
loads the file --opens times in one browser (each in a new page, after one untimed open); the
time is from the navigation's start to the page's ``plumetrace:ready`` mark (plotly.js parsed,
the 3-D scene and the panels drawn, the controls live). Given are the median and the best, with
the milestones of the median open (``plot``: plotly.js and the page's data parsed; ``plotted``:
the 3-D scene and the side panels drawn), the CPU seconds the Chromium processes spent on an open
(all of them and by process; on a busy machine the steadier figure), the one-minute load average,
and the mean time one slider move takes to redraw (over MOVES moves spread over the episode).
The ``floor`` page, opened in turn with it, holds plotly.js and a one-point 3-D scene only: what
any plotly page with a 3-D scene costs in the same browser at the same load. The ``episode_full``
page is the episode page with the full plotly.js of the plotly package in place of the gl3d
partial bundle the view embeds (reports.view_page.plotly_js): what the bundle saves.

--shots FOLDER instead writes the screenshots of the docs: view.png (the Bayesian planner and
three drones on a map of the paper's dataset, halfway), puffs.png (the greedy
searcher on the moving plume, halfway) and results.png (the results view of
benchmarks/results/*.json), each as a PNG of at most 256 colours.
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from plumetrace.reports.view_page import HEADLESS_CHROMIUM_ARGS

from common import load_average

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
MOVES = 20


def synthetic_page(out: Path, steps: int, agents: int, top_cells: int, seed: int = 0) -> Path:
    from plumetrace.reports.view import EpisodeTrace, write_episode_view
    from plumetrace.scenarios import default_dataset

    dataset = default_dataset()
    rng = np.random.default_rng(seed)
    shape = np.array(dataset.grid.shape)
    moves = np.zeros((steps, agents, 3), dtype=np.int64)
    axis = rng.integers(0, 3, size=(steps, agents))
    np.put_along_axis(moves, axis[..., None], rng.choice([-1, 1], size=(steps, agents, 1)), axis=2)
    start = rng.integers(0, shape, size=(1, agents, 3))
    path = np.clip(np.cumsum(np.concatenate([start, moves]), axis=0), 0, shape - 1)
    field = dataset.fields[0]
    readings = field[tuple(path.reshape(-1, 3).T)].reshape(steps + 1, agents)
    alive = np.ones((steps + 1, agents), dtype=bool)
    alive[steps // 3 :, 0] = False
    found = np.full(dataset.n_sources, -1)
    found[0] = steps // 2
    belief = [rng.dirichlet(np.ones(dataset.grid.n_cells)) for _ in range(steps)]  # every top cell kept
    trace = EpisodeTrace(path, found, readings, alive, belief, policy="synthetic")
    return write_episode_view(out, dataset, 0, trace, f"{steps} steps, {agents} drones, with the belief", top_cells)


def chromium_cpu_s() -> dict[str, float]:
    """CPU seconds (user + system) so far of the Chromium processes under this one, by process
    type (renderer: the page's scripts and layout; gpu-process: the software WebGL; browser)."""
    import os
    import re

    ticks = os.sysconf("SC_CLK_TCK")
    parent, cpu, kind = {}, {}, {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
            command = (stat.parent / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        pid, rest = text.split(" (", 1)
        comm, fields = rest.rsplit(") ", 1)
        fields = fields.split()
        parent[int(pid)] = int(fields[1])
        if "chrom" in comm.lower():
            found = re.search(r"--type=([a-z-]+)", command)
            kind[int(pid)] = found.group(1) if found else "browser"
            cpu[int(pid)] = (int(fields[11]) + int(fields[12])) / ticks

    def under_me(pid: int) -> bool:
        while pid > 1:
            pid = parent.get(pid, 0)
            if pid == os.getpid():
                return True
        return False

    out: dict[str, float] = {}
    for pid, seconds in cpu.items():
        if under_me(pid):
            out[kind[pid]] = out.get(kind[pid], 0.0) + seconds
    return out


def floor_page(out: Path) -> Path:
    """The same page machinery with plotly.js and a one-point 3-D scene only: what any such page costs."""
    import plotly.graph_objects as go

    from plumetrace.reports.view_page import page_html, write_page

    figure = go.Figure(go.Scatter3d(x=[0], y=[0], z=[0], mode="markers"))
    return write_page(out, page_html("floor", figure, script="window.plumetraceView = {nSteps: 0};"))


def full_plotly_copy(page: Path, out: Path) -> Path:
    """``page`` with the installed plotly package's full plotly.js in place of the gl3d bundle."""
    from plotly.offline import get_plotlyjs

    from plumetrace.reports.view_page import GL3D_BUNDLE

    text = page.read_text(encoding="utf-8")
    bundle = GL3D_BUNDLE.read_text(encoding="utf-8")
    assert text.count(bundle) == 1, "the episode page does not embed the gl3d bundle"
    out.write_text(text.replace(bundle, get_plotlyjs()), encoding="utf-8")
    return out


def open_times(pages: dict[str, Path], opens: int, viewport=(1400, 900)) -> dict:
    """Each page opened ``opens`` times (after one untimed open), the pages in turn so that they
    meet the same load; the last open of the episode page also times slider moves."""
    from playwright.sync_api import sync_playwright

    rows: dict[str, list] = {name: [] for name in pages}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=list(HEADLESS_CHROMIUM_ARGS))
        version = browser.version
        for i in range(opens + 1):
            for name, page_file in pages.items():
                page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
                errors: list[str] = []
                page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
                before = chromium_cpu_s()
                page.goto(page_file.resolve().as_uri(), timeout=180_000)
                page.wait_for_function("window.plumetraceReady === true", timeout=180_000, polling=100)
                after = chromium_cpu_s()
                marks = dict(page.evaluate("performance.getEntriesByType('mark').map(m => [m.name, m.startTime])"))
                row = {k.split(":")[1]: round(v / 1000, 3) for k, v in marks.items()}
                spent = {k: max(0.0, after[k] - before.get(k, 0.0)) for k in after}  # a process may end
                row["chromium_cpu_s"] = round(sum(spent.values()), 2)
                row["cpu_by_process_s"] = {k: round(v, 2) for k, v in sorted(spent.items()) if v >= 0.01}
                if i == opens and page.evaluate("window.plumetraceView.nSteps") > 0:
                    steps = page.evaluate("window.plumetraceView.nSteps")
                    start = time.perf_counter()
                    for t in np.linspace(1, steps, MOVES).round().astype(int):
                        page.evaluate(f"window.plumetraceView.setStep({int(t)})")
                        page.evaluate("new Promise(r => requestAnimationFrame(() => r()))")
                    row["slider_move_s"] = round((time.perf_counter() - start) / MOVES, 3)
                assert not errors, errors
                if i:
                    rows[name].append(row)
                page.close()
        browser.close()
    out = {"chromium": version}
    for name, got in rows.items():
        ready = [r["ready"] for r in got]
        out[name] = {
            "ready_median_s": statistics.median(ready),
            "ready_best_s": min(ready),
            "chromium_cpu_median_s": statistics.median(r["chromium_cpu_s"] for r in got),
            "median_open": sorted(got, key=lambda r: r["ready"])[len(got) // 2],
        }
        if "slider_move_s" in got[-1]:
            out[name]["slider_move_s"] = got[-1]["slider_move_s"]
    return out


SHOTS = {
    "view.png": (["view", "--policy", "bayes", "--map", "3", "--agents", "3", "--seed", "1"], 1 / 2),
    "puffs.png": (
        [
            "view",
            "--policy",
            "greedy",
            "--map",
            "3",
            "--agents",
            "3",
            "--max-steps",
            "80",
            "--seed",
            "1",
            "--plume",
            "puff",
            "--meander",
            "10",
        ],
        1 / 2,
    ),
}
"""Screenshot -> (the view's arguments, the share of the episode it shows)."""


def screenshot(page, out: Path, full_page: bool = False) -> None:
    """A screenshot as a PNG of at most 256 colours (a third of the size, the same to the eye)."""
    from PIL import Image

    png = page.screenshot(full_page=full_page)
    image = Image.open(io.BytesIO(png)).convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)
    image.save(out, optimize=True)


def shots(folder: Path) -> None:
    from playwright.sync_api import sync_playwright

    from plumetrace.cli import main

    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        pages = {}
        for name, (argv, share) in SHOTS.items():
            pages[name] = Path(tmp) / name.replace(".png", ".html"), share
            assert main([*argv, "--out", str(pages[name][0])]) == 0
        results = Path(tmp) / "results.html"
        stored = sorted(str(p) for p in (ROOT / "benchmarks" / "results").glob("*.json"))
        assert main(["compare", *stored, "--html", str(results)]) == 0
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=list(HEADLESS_CHROMIUM_ARGS))
            for name, (episode, share) in pages.items():
                page = browser.new_page(viewport={"width": 1400, "height": 900})
                page.goto(episode.as_uri(), timeout=180_000)
                page.wait_for_function("window.plumetraceReady === true", timeout=180_000, polling=100)
                steps = page.evaluate("window.plumetraceView.nSteps")
                page.evaluate(f"window.plumetraceView.setStep({max(1, round(steps * share))})")
                page.wait_for_timeout(500)
                screenshot(page, folder / name)
                page.close()
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(results.as_uri(), timeout=180_000)
            page.wait_for_function("window.plumetraceReady === true", timeout=180_000, polling=100)
            page.wait_for_timeout(300)
            screenshot(page, folder / "results.png", full_page=True)
            browser.close()
    for name in [*SHOTS, "results.png"]:
        print(f"screenshot: {folder / name} ({(folder / name).stat().st_size / 1e3:.0f} kB)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--agents", type=int, default=5)
    parser.add_argument("--top-cells", type=int, default=48)
    parser.add_argument("--opens", type=int, default=5)
    parser.add_argument("--json", metavar="FILE")
    parser.add_argument("--shots", metavar="FOLDER", help="write the docs' screenshots there instead")
    args = parser.parse_args(argv)
    if args.shots:
        shots(Path(args.shots))
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "view.html"
        start = time.perf_counter()
        synthetic_page(page, args.steps, args.agents, args.top_cells)
        made = time.perf_counter() - start
        size = page.stat().st_size
        floor = floor_page(Path(tmp) / "floor.html")
        full = full_plotly_copy(page, Path(tmp) / "view_full.html")
        full_size = full.stat().st_size
        load = load_average()
        timing = open_times({"episode": page, "episode_full": full, "floor": floor}, args.opens)
    from plotly.offline import get_plotlyjs_version

    from plumetrace.reports.view_page import GL3D_BUNDLE

    out = {
        "steps": args.steps,
        "agents": args.agents,
        "top_cells": args.top_cells,
        "bytes": size,
        "bytes_full_plotly": full_size,
        "made_s": round(made, 2),
        "load_before": round(load, 2),
        "load_after": round(load_average(), 2),
        "plotly.js": get_plotlyjs_version(),
        "plotly.js gl3d bundle": GL3D_BUNDLE.read_text(encoding="utf-8")[:200].split(" v", 1)[1].split()[0],
        **timing,
    }
    print(json.dumps(out, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
