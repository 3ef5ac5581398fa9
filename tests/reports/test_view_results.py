"""The results view (``plumetrace compare ... --html``, reports.view_results) without a browser;
in a browser: test_view_browser.py."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

pytest.importorskip("plotly")

from plumetrace.cli import main  # noqa: E402

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results"


def figure_of(path: Path) -> dict:
    text = Path(path).read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, re.I), "a script loaded from elsewhere"
    match = re.search(r"const FIGURE = (.*?);\nconst SIDE", text, re.S)
    return json.loads(match.group(1).replace("<\\/", "</"))


@pytest.fixture
def inputs(tmp_path):
    """Two stored results, one with its per-episode file, and a training run's metrics.csv."""
    harsh = RESULTS / "faults" / "harsh"
    for name in ("addrqn-team-eps0.01.json", "addrqn-team-eps0.01_episodes.csv"):
        shutil.copy(harsh / name, tmp_path / name)
    shutil.copy(RESULTS / "greedy.json", tmp_path / "greedy.json")
    run = tmp_path / "runs" / "tiny"
    run.mkdir(parents=True)
    rows = ["episodes,env_steps,train/episode_return,val/success_rate"]
    rows += [f"{i},{100 * i},{-30 + i / 10},{'' if i % 5 else i / 100}" for i in range(60)]
    (run / "metrics.csv").write_text("\n".join(rows) + "\n")
    return tmp_path


def test_compare_html_has_the_table_intervals_steps_and_curves(inputs, capsys, monkeypatch):
    monkeypatch.chdir(inputs)
    argv = ["compare", "addrqn-team-eps0.01.json", "greedy.json", "runs/tiny", "--html", "out/results.html"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "Success Rate" in out and "view: out/results.html (" in out
    text = Path("out/results.html").read_text(encoding="utf-8")
    assert text.count("<tr>") == 14  # the header and the thirteen metrics
    assert "addrqn-team-eps0.01" in text and "Suite " in text
    assert "(gl3d - minified)" not in text  # bars and boxes need the full plotly.js
    data = figure_of(Path("out/results.html"))["data"]
    bars = [t for t in data if t["type"] == "bar"]
    assert len(bars) == 1 and bars[0]["x"] == ["addrqn-team-eps0.01", "greedy"]
    assert bars[0]["error_y"]["arrayminus"][1] > 0  # greedy's interval below its rate
    assert [t["name"] for t in data if t["type"] == "box"] == ["addrqn-team-eps0.01"]  # the one per-episode file
    curves = [t for t in data if t["type"] == "scatter" and t.get("name") == "tiny"]
    assert len(curves) == 2 and len(curves[0]["x"]) == 12  # validation every fifth row; the return on each


@pytest.mark.parametrize(
    "argv,named",
    [
        (["greedy.json", "runs/tiny"], "is a training run: runs are drawn only with --html"),
        (["greedy.json", "--html", "r.png"], "compare --html 'r.png' must name an .html file"),
        (["runs/tiny", "--html", "r.html"], "compare needs at least one result file"),
    ],
)
def test_bad_compare_html_input_is_one_line(inputs, monkeypatch, capsys, argv, named):
    monkeypatch.chdir(inputs)
    assert main(["compare", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("plumetrace: error:") and named in err, err
    assert not list(inputs.glob("*.html"))
