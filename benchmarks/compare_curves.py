"""Compare training runs at equal updates: best validation success within the first U updates.

    .venv/bin/python benchmarks/compare_curves.py runs/presets/addrqn runs/presets/drqn ... [--updates U]

Runs trained with the same wall-time budget on a shared CPU make different numbers of updates;
this reads each run's metrics.csv and reports, per run, the best validation success (and its
mean steps) among validations at <= U updates (default: the fewest updates any of the runs
made), the update and wall time of the first validation >= 10 %, and the run's last row.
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
    args = ap.parse_args()
    curves = {run: validations(run) for run in args.runs}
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


if __name__ == "__main__":
    raise SystemExit(main())
