"""Drawing the Bayesian planner's belief beside the swarm's path (``plumetrace simulate
--policy bayes``): at a few moments of the episode, the marginal probability that a source sits
in each cell, summed over height and shown from above (x downwind, y crosswind), with the
agents' paths so far and the true sources.

    belief_figure(dataset, map_id, path, history, out="belief.png")

``history`` is the policy's ``belief_history``: one (n_cells,) array of P(source at cell) per
step, for the source(s) not yet confirmed (policies.bayes). Reads data only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plumetrace.errors import check
from plumetrace.files import atomic_write
from plumetrace.scenarios.dataset import MapDataset


def moments(n_steps: int, n_panels: int = 4) -> list[int]:
    """Steps to draw: the first, the last and evenly spaced ones between (distinct)."""
    check(n_steps >= 1, "the belief history is empty")
    return sorted({int(round(t)) for t in np.linspace(0, n_steps - 1, min(n_panels, n_steps))})


def belief_figure(
    dataset: MapDataset,
    map_id: int,
    path: np.ndarray,
    history: list[np.ndarray],
    out: str | Path = "belief.png",
    n_panels: int = 4,
    title: str | None = None,
) -> Path:
    """Write a PNG with one top-down belief panel per chosen moment; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nx, ny, nz = dataset.grid.shape
    steps = moments(len(history), n_panels)
    fig, axes = plt.subplots(1, len(steps), figsize=(3.6 * len(steps), 3.6), squeeze=False)
    cells = dataset.cells[map_id]
    for ax, t in zip(axes[0], steps):
        top = np.asarray(history[t]).reshape(nx, ny, nz).sum(axis=2)
        im = ax.imshow(
            top.T,
            origin="lower",
            cmap="viridis",
            vmin=0.0,
            vmax=max(float(top.max()), 1e-12),
            extent=(-0.5, nx - 0.5, -0.5, ny - 0.5),
        )
        upto = path[: min(t, len(path) - 1) + 1]
        for a in range(upto.shape[1]):
            ax.plot(upto[:, a, 0], upto[:, a, 1], "-", lw=1.2, color=f"C{a + 1}")
            ax.plot(upto[-1, a, 0], upto[-1, a, 1], "o", ms=5, color=f"C{a + 1}")
        ax.plot(cells[:, 0], cells[:, 1], "*", ms=12, mfc="none", mec="red", mew=1.5)
        ax.set_title(f"step {t}: max P {top.max():.2f}", fontsize=9)
        ax.set_xlabel("x (downwind)")
        ax.set_ylabel("y")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.suptitle(title or f"belief P(source in column), map {map_id}; red stars: true sources", fontsize=10)
    fig.tight_layout()
    out = Path(out)

    def write(tmp):
        fig.savefig(tmp, format="png", dpi=110)

    atomic_write(out, write)
    plt.close(fig)
    return out
