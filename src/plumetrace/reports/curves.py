"""The learning-curve figure of a run (like the paper's Fig. 6), from its metric rows only."""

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
        ax.plot(ep[k - 1:], smooth, color="tab:blue", lw=2, label=f"moving mean ({k} rows)")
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
    ax.legend(loc="upper left")
    ax.set_title(title or "learning curve")
    fig.tight_layout()
    atomic_write(Path(path), lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
    return Path(path)
