"""The results view: several evaluation results (and training runs) as one self-contained HTML
page (plotly, works offline), for ``plumetrace compare ... --html``.

    write_results_view("results.html", records, episodes=..., runs=...)

It holds the comparison table (the paper's Table 2 layout, as ``compare`` prints it, with its
protocol lines), the success rate of each policy with its 95 % Wilson interval, the distribution
of steps per episode where a result has its ``<name>_episodes.csv`` beside it (else the mean
steps), and the learning curves of the training runs given (validation success and the smoothed
episode return against env-steps, from each run's metrics.csv).
"""

from __future__ import annotations

import csv
import html as _html
from pathlib import Path

import numpy as np

from plumetrace.errors import check
from plumetrace.reports.tables import _grid, _protocol
from plumetrace.reports.view_page import page_html, plotly_modules, write_page

PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
MAX_CURVE_POINTS = 2000
"""Points kept of each learning curve (evenly thinned)."""


def episodes_beside(result_path: str | Path) -> dict[str, np.ndarray] | None:
    """Per-episode steps and success of a result, from the ``<name>_episodes.csv`` written beside
    its ``<name>.json``; None when there is none (or it cannot be read as such)."""
    path = Path(result_path)
    path = path.with_name(f"{path.name.removesuffix('.json')}_episodes.csv")
    if not path.is_file():
        return None
    steps, success = [], []
    try:
        with open(path, newline="", encoding="utf-8") as f:
            for row in csv.DictReader(f):
                steps.append(int(row["steps"]))
                success.append(int(row["success"]))
    except (OSError, KeyError, ValueError, TypeError, csv.Error):
        return None
    return {"steps": np.array(steps, dtype=np.int64), "success": np.array(success, dtype=bool)} if steps else None


def run_metrics(path: str | Path) -> tuple[str, dict[str, np.ndarray]]:
    """A training run's label and metrics columns, from its folder or its metrics.csv."""
    from plumetrace.reports.curves import read_metrics

    path = Path(path)
    file = path / "metrics.csv" if path.is_dir() else path
    check(file.is_file() and file.name == "metrics.csv", f"run {str(path)!r} has no metrics.csv")
    try:
        columns = read_metrics(file)
    except (OSError, UnicodeDecodeError, ValueError, csv.Error) as exc:
        raise_damaged(file, exc)
    check("env_steps" in columns, f"run metrics {str(file)!r} have no env_steps column")
    return file.parent.name or str(file), columns


def raise_damaged(file: Path, exc: Exception):
    from plumetrace.errors import PlumetraceError

    raise PlumetraceError(f"run metrics {str(file)!r} are damaged ({type(exc).__name__})") from None


def _thin(x: np.ndarray, y: np.ndarray) -> tuple[list, list]:
    keep = ~(np.isnan(x) | np.isnan(y))
    x, y = x[keep], y[keep]
    if len(x) > MAX_CURVE_POINTS:
        pick = np.unique(np.linspace(0, len(x) - 1, MAX_CURVE_POINTS).round().astype(np.int64))
        x, y = x[pick], y[pick]
    return [float(f"{v:.6g}") for v in x], [float(f"{v:.4g}") for v in y]


def _smooth(y: np.ndarray) -> np.ndarray:
    k = max(1, len(y) // 25)
    return np.convolve(y, np.ones(k) / k, mode="same") if len(y) else y


def results_figure(records: list[dict], episodes: list, runs: dict):
    """The plotly Figure: success with intervals and steps per policy; learning curves below."""
    go, _ = plotly_modules("compare --html")
    from plotly.subplots import make_subplots

    rows = 2 if runs else 1
    titles = ["success rate, 95 % Wilson interval", "steps per episode"]
    if runs:
        titles += ["validation success during training", "episode return during training (smoothed)"]
    fig = make_subplots(rows=rows, cols=2, subplot_titles=titles, vertical_spacing=0.16, horizontal_spacing=0.1)
    names = [r["policy"] for r in records]
    rate = [r["metrics"].get("eval/success_rate") for r in records]
    low = [r["metrics"].get("eval/success_ci_low") for r in records]
    high = [r["metrics"].get("eval/success_ci_high") for r in records]
    pct = [None if v is None else 100 * v for v in rate]
    fig.add_trace(
        go.Bar(
            x=names,
            y=pct,
            marker_color=[PALETTE[i % len(PALETTE)] for i in range(len(records))],
            error_y=dict(
                type="data",
                symmetric=False,
                array=[None if h is None or v is None else 100 * (h - v) for h, v in zip(high, rate)],
                arrayminus=[None if lo is None or v is None else 100 * (v - lo) for lo, v in zip(low, rate)],
                color="#222",
            ),
            text=[None if v is None else f"{v:.1f} %" for v in pct],
            textposition="outside",
            name="success",
            showlegend=False,
            hovertemplate="%{x}: %{y:.2f} %<extra></extra>",
        ),
        row=1,
        col=1,
    )
    fig.update_yaxes(title_text="success (%)", range=[0, 108], row=1, col=1)
    for i, (record, eps) in enumerate(zip(records, episodes)):
        colour = PALETTE[i % len(PALETTE)]
        if eps is not None:
            fig.add_trace(
                go.Box(
                    y=eps["steps"],
                    name=record["policy"],
                    marker_color=colour,
                    boxpoints=False,
                    showlegend=False,
                    hoverinfo="y+name",
                ),
                row=1,
                col=2,
            )
        else:  # no per-episode file: the means
            mean = record["metrics"].get("eval/steps_mean")
            fig.add_trace(
                go.Scatter(
                    x=[record["policy"]],
                    y=[mean],
                    mode="markers",
                    marker=dict(symbol="diamond", size=11, color=colour),
                    name=f"{record['policy']} (mean; no per-episode file)",
                    showlegend=False,
                    hovertemplate="%{x}: mean %{y:.1f} steps<extra></extra>",
                ),
                row=1,
                col=2,
            )
    fig.update_yaxes(title_text="steps (failures at the cap)", row=1, col=2)
    for i, (label, columns) in enumerate(runs.items()):
        colour = PALETTE[i % len(PALETTE)]
        steps = columns.get("env_steps", np.array([]))
        for col, key, smooth in ((1, "val/success_rate", False), (2, "train/episode_return", True)):
            y = columns.get(key)
            if y is None or len(y) != len(steps):
                continue
            keep = ~np.isnan(y)
            xs, ys = steps[keep], y[keep]
            if smooth:
                ys = _smooth(ys)
            x_list, y_list = _thin(xs, ys)
            if x_list:
                fig.add_trace(
                    go.Scatter(
                        x=x_list,
                        y=y_list,
                        mode="lines+markers" if col == 1 else "lines",
                        line=dict(color=colour, width=1.6),
                        marker=dict(size=4),
                        name=label,
                        legendgroup=label,
                        showlegend=col == 1,
                    ),
                    row=2,
                    col=col,
                )
        fig.update_xaxes(title_text="env-steps", row=2, col=1)
        fig.update_xaxes(title_text="env-steps", row=2, col=2)
        fig.update_yaxes(title_text="success rate", range=[0, 1.02], row=2, col=1)
        fig.update_yaxes(title_text="return per episode", row=2, col=2)
    fig.update_layout(
        template="plotly_white",
        height=460 * rows,
        margin=dict(l=60, r=20, t=40, b=40),
        legend=dict(orientation="h", y=-0.08),
    )
    return fig


def table_html(records: list[dict]) -> str:
    """The comparison table (compare's) as HTML, with its protocol lines below."""
    header, rows = _grid(records)
    head = "".join(f"<th>{_html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_html.escape(c)}</td>" for c in row) + "</tr>" for row in rows)
    protocol = "<br>".join(_html.escape(line) for line in _protocol(records).splitlines() if line.strip())
    return f'<table id="table"><tr>{head}</tr>{body}</table><div class="note">{protocol}</div>'


def results_html(records: list[dict], episodes: list | None = None, runs: dict | None = None, title: str = "") -> str:
    """The results view's page text; ``episodes`` gives per record its episodes_beside (or
    None), ``runs`` maps a label to a run's metrics columns (run_metrics)."""
    check(len(records) >= 1, "the results view needs at least one result")
    episodes = list(episodes) if episodes is not None else [None] * len(records)
    check(len(episodes) == len(records), f"{len(episodes)} episode sets for {len(records)} results")
    runs = dict(runs or {})
    figure = results_figure(records, episodes, runs)
    with_episodes = sum(e is not None for e in episodes)
    subtitle = (
        f"{len(records)} results; steps per episode from {with_episodes} per-episode files"
        + (f"; learning curves of {len(runs)} runs" if runs else "")
        + ". Hover for values; drag to zoom, double-click to reset."
    )
    return page_html(
        title or "plumetrace results: " + ", ".join(r["policy"] for r in records),
        figure,
        before=table_html(records),
        subtitle=subtitle,
        height=460 * (2 if runs else 1),
        needed_by="compare --html",
    )


def write_results_view(
    out: str | Path, records: list[dict], episodes: list | None = None, runs: dict | None = None, title: str = ""
) -> Path:
    """Write the results view to ``out`` (.html, atomically); returns its Path."""
    return write_page(out, results_html(records, episodes, runs, title))
