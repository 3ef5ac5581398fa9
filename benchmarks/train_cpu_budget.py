"""Train for a CPU-time budget instead of a wall-clock one: A/B arms on a shared machine.

    nice -n 10 .venv/bin/python benchmarks/train_cpu_budget.py --cpu-s 420 -- \
        --algo addrqn --preset fast --agents 2 --seed 0 --set train.time_limit_s=0 --out runs/ab/base

Runs ``plumetrace train`` with the arguments after ``--`` and sends it Ctrl-C (SIGINT: it stops at
a loop boundary and writes its checkpoint; ``best.pt`` is the best validated model so far) once the
process has used ``--cpu-s`` seconds of CPU (user + system, read from /proc, every
``--poll-s``). On a machine whose load varies, equal wall time gives arms run at different times
different compute; equal CPU time does not. An arm may be run in segments with ``--resume`` (the
trainer continues exactly as an uninterrupted run): give each segment the budget it has left,
``--spent`` is added to this one's CPU time. Prints the CPU seconds used; exits 0 when it stopped
the run (else with the trainer's status). Linux only (/proc).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

INTERRUPTED = 130
"""``plumetrace train``'s exit status when Ctrl-C stopped it."""


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpu-s", type=float, required=True, help="CPU seconds of the whole arm")
    ap.add_argument("--spent", type=float, default=0.0, help="CPU seconds earlier segments of the arm used")
    ap.add_argument("--poll-s", type=float, default=2.0, help="seconds between reads of the CPU time")
    ap.add_argument("train", nargs=argparse.REMAINDER, help="-- then the arguments of `plumetrace train`")
    args = ap.parse_args(argv)
    train_args = args.train[1:] if args.train[:1] == ["--"] else args.train
    exe = Path(sys.executable).with_name("plumetrace")
    proc = subprocess.Popen([str(exe), "train", *train_args])
    used, stopped = 0.0, False
    while proc.poll() is None:
        try:
            used = cpu_seconds(proc.pid)
        except (FileNotFoundError, ProcessLookupError):
            break
        if not stopped and args.spent + used >= args.cpu_s:
            proc.send_signal(signal.SIGINT)
            stopped = True
        time.sleep(args.poll_s)
    rc = proc.wait()
    print(
        f"train used {used:.1f} CPU s in this segment, {args.spent + used:.1f} of {args.cpu_s:.0f} in all"
        + (" (stopped at the budget)" if stopped else ""),
        flush=True,
    )
    return 0 if stopped and rc == INTERRUPTED else rc  # the trainer's Ctrl-C exit was ours


if __name__ == "__main__":
    raise SystemExit(main())
