"""Compare training runs at equal updates: best validation success within the first U updates.

    .venv/bin/python benchmarks/compare_curves.py runs/presets/addrqn runs/presets/drqn ... [--updates U]
        [--plot curves.png]

Runs trained with the same wall-time budget on a shared CPU make different numbers of updates;
this reads each run's metrics.csv and reports, per run, the best validation success (and its
mean steps) among validations at <= U updates (default: the fewest updates any of the runs
made), the update and wall time of the first validation >= 10 %, and the run's last row. With
--plot, also a figure of validation success against env-steps and against wall time, one line a
run (reports.curves.success_curves).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from plumetrace.reports.curves import read_metrics, success_curves

FIRST_SUCCESS = 0.10
"""The validation success whose first update and wall time the table reports."""


def validations(columns: dict[str, np.ndarray]) -> list[dict[str, float]]:
    """The rows of a run's metrics that carry a validation, each as {column: value}."""
    rows = np.flatnonzero(~np.isnan(columns.get("val/success_rate", np.array([]))))
    return [{key: float(values[i]) for key, values in columns.items() if not np.isnan(values[i])} for i in rows]


def table_row(name: str, rows: list[dict[str, float]], limit: int) -> str:
    """One run's row of the table: its last update, its best validation within ``limit`` updates
    (most success, then fewest steps) and its first validation at FIRST_SUCCESS."""
    last = f"{int(rows[-1]['updates']):,}" if rows else "0"
    first = next((r for r in rows if r["val/success_rate"] >= FIRST_SUCCESS), None)
    when = f"{int(first['updates']):,}, {first['wall_s']:.0f}" if first else "never"
    inside = [r for r in rows if r["updates"] <= limit]
    best = max(inside, key=lambda r: (r["val/success_rate"], -r["val/steps_mean"]), default=None)
    if best is None:
        return f"| {name} | {last} | - | - | {when} |"
    return f"| {name} | {last} | {100 * best['val/success_rate']:.1f} % | {best['val/steps_mean']:.1f} | {when} |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--updates", type=int, default=None, help="compare within this many updates")
    ap.add_argument("--plot", default=None, metavar="FILE", help="also draw the curves into this PNG file")
    args = ap.parse_args(argv)
    metrics = {run: read_metrics(run / "metrics.csv") for run in args.runs}
    if args.plot:
        print(f"curves -> {success_curves({run.name: [columns] for run, columns in metrics.items()}, args.plot)}")
    curves = {run: validations(columns) for run, columns in metrics.items()}
    limit = args.updates or int(min(rows[-1]["updates"] for rows in curves.values() if rows))
    print(f"best validation success within {limit:,} updates")
    print(
        f"| run | updates (last validation) | best val success (<= {limit:,} upd.) | its val steps "
        f"| first val >= {100 * FIRST_SUCCESS:.0f} % (update, wall s) |"
    )
    print("|---|---:|---:|---:|---|")
    for run, rows in curves.items():
        print(table_row(run.name, rows, limit))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
