"""CLI start-up: wall seconds of ``plumetrace --help`` and of each subcommand's ``--help``.

    .venv/bin/python benchmarks/cli_startup.py [--repeats 7] [--json out.json]

Each command runs as a fresh process (the console script next to this Python), ``repeats`` times
after one untimed warm-up run; the median is reported, with the machine's load average. The
target is under 0.5 s: ``--help`` imports no torch, ray, matplotlib or numba.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

from common import load_average

COMMANDS = [[], ["evaluate"], ["train"], ["reproduce"], ["simulate"], ["suite", "make"], ["maps", "show"]]


def startup_seconds(argv: list[str], repeats: int) -> float:
    script = Path(sys.executable).parent / "plumetrace"
    command = [str(script), *argv, "--help"]
    subprocess.run(command, capture_output=True, check=True)  # warm the file cache
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(command, capture_output=True, check=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per command (default 7)")
    parser.add_argument("--json", type=Path, help="also write the rows to this JSON file")
    args = parser.parse_args(argv)
    load = load_average()
    rows = {" ".join(["plumetrace", *c, "--help"]): startup_seconds(c, args.repeats) for c in COMMANDS}
    for name, seconds in rows.items():
        print(f"{name:40s} {seconds:.3f} s (median of {args.repeats})")
    print(f"load average {load:.2f}")
    record = {"median_s": rows, "repeats": args.repeats, "load_average": load}
    if args.json:
        args.json.write_text(json.dumps(record, indent=2))
    return record


if __name__ == "__main__":
    main()
