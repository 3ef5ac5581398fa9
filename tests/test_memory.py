"""plumetrace.memory: the process settings for long batched runs."""

import sys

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

        assert callable(ctypes.CDLL("libc.so.6").mallopt)
    except (OSError, AttributeError):
        return  # not glibc
    assert "glibc mmap/trim thresholds 1 GiB" in changed


def test_the_cli_applies_the_settings_before_a_command_runs(tmp_path, monkeypatch):
    import plumetrace.cli as cli

    calls = []
    monkeypatch.setattr(cli, "tune_for_batches", lambda: calls.append("tuned") or [])
    assert cli.main(["suite", "make", "--episodes", "2", "--out", str(tmp_path / "s.json")]) == 0
    assert calls == ["tuned"] and (tmp_path / "s.json").is_file()
