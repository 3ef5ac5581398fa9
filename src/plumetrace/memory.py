"""Process memory settings for long batched runs: ``tune_for_batches`` (the CLI and the
benchmark scripts call it once at start; a Python user running long evaluations may too).

The Bayesian planner and the evaluation runner allocate and free arrays of tens of MB every
joint step. Two defaults make that slow on Linux:

- NumPy asks for transparent huge pages on every array of 4 MB or more (``madvise``), and under
  the kernel's default THP defrag policy ("madvise") such a fault may compact memory
  synchronously: system time, more so with two processes side by side;
- glibc hands blocks above its mmap threshold (and the heap's free top) back to the kernel, so
  the next step faults the same memory in again.

With both off (NumPy's huge-page advice, glibc's mmap and trim thresholds raised to 1 GiB),
freed arrays are reused inside the process. Measured on the 2-core sandbox, N = 2 planner, 1,000
suite episodes on two workers: 68.3 s -> 44.6 s wall, system time 34.4 s -> 0.8 s
(benchmarks/README.md, "bayes_eval.py: the Bayesian planner"). The cost: the process keeps its peak
memory until it exits. Only allocation changes, never a result.
"""

from __future__ import annotations

import ctypes
import sys

_M_TRIM_THRESHOLD = -1  # glibc mallopt parameters (malloc.h)
_M_MMAP_THRESHOLD = -3
_THRESHOLD = 1 << 30
"""Blocks up to 1 GiB come from the heap, and up to 1 GiB of free heap top is kept."""


def tune_for_batches() -> list[str]:
    """Turn off NumPy's huge-page advice and glibc's returning of freed memory (see the module
    docstring); returns what was changed (empty where neither applies, e.g. not glibc)."""
    changed = []
    try:
        from numpy._core import multiarray
    except ImportError:  # NumPy < 2
        from numpy.core import multiarray
    set_hugepage = getattr(multiarray, "_set_madvise_hugepage", None)  # NumPy >= 1.20, Linux only in effect
    if set_hugepage is not None:
        set_hugepage(False)
        changed.append("numpy huge-page madvise off")
    if sys.platform.startswith("linux"):
        try:
            mallopt = ctypes.CDLL("libc.so.6").mallopt
        except (OSError, AttributeError):  # not glibc (e.g. musl)
            return changed
        mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
        if mallopt(_M_MMAP_THRESHOLD, _THRESHOLD) == 1 and mallopt(_M_TRIM_THRESHOLD, _THRESHOLD) == 1:
            changed.append("glibc mmap/trim thresholds 1 GiB")
    return changed
