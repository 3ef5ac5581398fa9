"""Training curves from metric rows and metrics.csv files only: the learning curve of one run
(like the paper's Fig. 6) and the success curves that compare runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def learning_curve(rows: list[dict], path: str | Path, title: str = "") -> Path:
    """Episode return (per row and smoothed) against training episodes; validation success on a
    second axis when the run validated. Written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from plumetrace.files import atomic_write

    ep = np.array([r["episodes"] for r in rows if r.get("train/episode_return") is not None], dtype=float)
    ret = np.array([r["train/episode_return"] for r in rows if r.get("train/episode_return") is not None])
    fig, ax = plt.subplots(figsize=(7, 4))
    if len(ret):
        ax.plot(ep, ret, color="tab:blue", alpha=0.3, lw=0.8, label="episode return")
        k = max(1, len(ret) // 25)
        smooth = np.convolve(ret, np.ones(k) / k, mode="valid")
        ax.plot(ep[k - 1 :], smooth, color="tab:blue", lw=2, label=f"moving mean ({k} rows)")
        ax.legend(loc="upper left")  # no episode has ended yet in a very short run: no legend then
    ax.set_xlabel("training episodes")
    ax.set_ylabel("return per episode")
    val = [(r["episodes"], r["val/success_rate"]) for r in rows if r.get("val/success_rate") is not None]
    if val:
        ax2 = ax.twinx()
        v = np.array(val)
        ax2.plot(v[:, 0], v[:, 1], "o-", color="tab:orange", ms=3, label="validation success")
        ax2.set_ylim(0, 1.02)
        ax2.set_ylabel("validation success rate (training maps)")
        ax2.legend(loc="lower right")
    ax.set_title(title or "learning curve")
    fig.tight_layout()
    atomic_write(Path(path), lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
    return Path(path)


def read_metrics(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a run's metrics.csv as float arrays (empty cells are NaN)."""
    import csv

    columns: dict[str, list[float]] = {}
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            for key, value in row.items():
                columns.setdefault(key, []).append(float(value) if value not in ("", None) else np.nan)
    return {key: np.array(values) for key, values in columns.items()}


def success_curves(
    runs: dict[str, list[dict[str, np.ndarray]]],
    path: str | Path,
    ykey: str = "val/success_rate",
    ylabel: str = "validation success (training maps)",
    title: str = "",
) -> Path:
    """Success (``ykey``) against env-steps and against wall time, one line per label of ``runs``
    (label -> metrics columns of its runs, as read_metrics gives them): the mean over the runs,
    each interpolated onto a common axis up to the shortest, with a min-max band when there are
    several. Written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from plumetrace.files import atomic_write

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for (label, columns), color in zip(runs.items(), colors * (1 + len(runs) // len(colors))):
        for ax, xkey, scale in ((axes[0], "env_steps", 1.0), (axes[1], "wall_s", 1 / 60)):
            series = [_points(run, xkey, ykey, scale) for run in columns]
            series = [(x, y) for x, y in series if len(x)]
            if len(series) == 1:  # one run: its own points
                ax.plot(*series[0], color=color, lw=1.2, label=label)
                continue
            if not series:
                continue
            start, end = max(x[0] for x, _ in series), min(x[-1] for x, _ in series)
            grid = np.linspace(start, end, 100) if end > start else np.array([start])
            ys = np.array([np.interp(grid, x, y) for x, y in series])
            ax.plot(grid, ys.mean(0), color=color, lw=2, label=f"{label} (mean of {len(series)})")
            ax.fill_between(grid, ys.min(0), ys.max(0), color=color, alpha=0.2, lw=0)
    axes[0].set_xlabel("env-steps")
    axes[1].set_xlabel("wall time (min)")
    axes[0].set_ylabel(ylabel)
    axes[0].set_ylim(0, 1.02)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    atomic_write(Path(path), lambda tmp: fig.savefig(tmp, format="png", dpi=110), suffix=".png")
    plt.close(fig)
    return Path(path)


def _points(columns: dict[str, np.ndarray], xkey: str, ykey: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The rows of one run where both ``xkey`` and ``ykey`` have a value, x scaled."""
    x, y = columns.get(xkey, np.array([])) * scale, columns.get(ykey, np.array([]))
    if len(x) != len(y):
        return np.array([]), np.array([])
    keep = ~(np.isnan(x) | np.isnan(y))
    return x[keep], y[keep]
