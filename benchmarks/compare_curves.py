"""Compare training runs at equal updates: best validation success within the first U updates.

    .venv/bin/python benchmarks/compare_curves.py runs/presets/addrqn runs/presets/drqn ... [--updates U]
        [--plot curves.png]

Runs trained with the same wall-time budget on a shared CPU make different numbers of updates;
this reads each run's metrics.csv and reports, per run, the best validation success (and its
mean steps) among validations at <= U updates (default: the fewest updates any of the runs
made), the update and wall time of the first validation >= 10 %, and the run's last row. With
--plot, also a figure of validation success against wall time and against env-steps, one line a
run (like the paper's Fig. 6).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path


def validations(run: Path) -> list[dict]:
    with open(run / "metrics.csv") as f:
        return [{k: float(v) for k, v in row.items() if v not in ("", None)}
                for row in csv.DictReader(f) if row.get("val/success_rate")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--updates", type=int, default=None, help="compare within this many updates")
    ap.add_argument("--plot", default=None, metavar="FILE", help="also draw the curves into this PNG file")
    args = ap.parse_args()
    curves = {run: validations(run) for run in args.runs}
    if args.plot:
        plot(curves, Path(args.plot))
    limit = args.updates or int(min(rows[-1]["updates"] for rows in curves.values() if rows))
    print(f"best validation success within {limit:,} updates")
    print(f"| run | updates (last validation) | best val success (<= {limit:,} upd.) | its val steps | first val >= 10 % (update, wall s) |")
    print("|---|---:|---:|---:|---|")
    for run, rows in curves.items():
        inside = [r for r in rows if r["updates"] <= limit]
        best = max(inside, key=lambda r: (r["val/success_rate"], -r["val/steps_mean"]), default=None)
        first = next((r for r in rows if r["val/success_rate"] >= 0.10), None)
        when = f"{int(first['updates']):,}, {first['wall_s']:.0f}" if first else "never"
        if best is None:
            print(f"| {run.name} | {int(rows[-1]['updates']) if rows else 0:,} | - | - | {when} |")
            continue
        print(f"| {run.name} | {int(rows[-1]['updates']):,} | {100 * best['val/success_rate']:.1f} % "
              f"| {best['val/steps_mean']:.1f} | {when} |")
    return 0


def plot(curves: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for run, rows in curves.items():
        if not rows:
            continue
        success = [100 * r["val/success_rate"] for r in rows]
        axes[0].plot([r["wall_s"] / 60 for r in rows], success, label=run.name, lw=1.2)
        axes[1].plot([r["env_steps"] / 1e6 for r in rows], success, label=run.name, lw=1.2)
    axes[0].set_xlabel("wall time (min)")
    axes[1].set_xlabel("env-steps (millions)")
    axes[0].set_ylabel("validation success (%)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"curves -> {path}")


if __name__ == "__main__":
    raise SystemExit(main())
