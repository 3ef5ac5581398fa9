"""plumetrace.memory: the process settings for long batched runs."""

import sys

import numpy as np
import pytest

from plumetrace.memory import tune_for_batches


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc and NumPy's madvise are Linux-only")
def test_tuning_turns_off_numpy_hugepage_advice_and_reports_both_changes():
    from numpy._core import multiarray

    changed = tune_for_batches()
    assert "numpy huge-page madvise off" in changed
    assert multiarray._set_madvise_hugepage(False) is False  # returns the setting before the call
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return  # not glibc
    assert "glibc mmap/trim thresholds 1 GiB" in changed


def test_arrays_behave_the_same_after_tuning():
    tune_for_batches()
    big = np.full((64, 1 << 16), 1.5, np.float32)  # 16 MB: above glibc's default mmap threshold
    del big
    again = np.zeros((64, 1 << 16), np.float32)
    assert again.sum() == 0.0  # reused heap memory is still handed out zeroed where asked
