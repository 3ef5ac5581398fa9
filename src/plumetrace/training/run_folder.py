"""A run folder and every file the loop writes into it, always whole (temporary file, then rename;
a metrics row in one write).

``config.toml`` (resolved config), ``metrics.csv`` (COLUMNS), TensorBoard event files,
``checkpoint.pt`` (for resume), ``best.pt`` / ``final.pt`` (model files), ``learning_curve.png``,
``summary.json`` and ``.lock`` (held while a process trains here).

A run checkpoint is data: tensors and plain Python values only, read with
``torch.load(weights_only=True)``, so a crafted file cannot run code when a run is resumed.
"""

from __future__ import annotations

import csv
import errno
import io
import json
import math
import os
from pathlib import Path

from plumetrace.config import dumps_toml
from plumetrace.errors import PlumetraceError, check
from plumetrace.files import atomic_write, write_text
from plumetrace.learning.checkpoint import load_data, save_data

COLUMNS = (
    "episodes",
    "env_steps",
    "updates",
    "wall_s",
    "train/episode_return",
    "train/steps",
    "train/success",
    "train/epsilon",
    "train/loss",
    "train/q_mean",
    "train/td_abs",
    "train/env_steps_per_s",
    "train/updates_per_s",
    "val/success_rate",
    "val/steps_mean",
    "val/reward_mean",
    "val/found_mean",
    "val/best_success_rate",
    "val/best_steps_mean",
    "train/source_loss",
)
"""metrics.csv columns, in order; empty where a row has no value (e.g. no validation)."""
TIMING_COLUMNS = ("wall_s", "train/env_steps_per_s", "train/updates_per_s")
"""Columns that depend on the machine's speed, not on the seed."""
CHECKPOINT_FORMAT = "plumetrace-run-checkpoint"
CHECKPOINT_VERSION = 2
"""The version of the checkpoint's layout this plumetrace writes and resumes (tensors and plain values only)."""
RUN_FILES = ("metrics.csv", "checkpoint.pt", "best.pt", "final.pt")
"""What a fresh run into an existing folder removes (with the TensorBoard event files)."""


def open_plain(path: Path, flags: int, mode: str, **kw):
    """Open a run-folder file that is written in place, refusing a symbolic link: a run folder
    received from someone else must not make this process write to the link's target."""
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW, 0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise PlumetraceError(
                f"{str(path)!r} is a symbolic link; a run folder holds plain files (remove the link)"
            ) from None
        raise
    return os.fdopen(fd, mode, **kw)


class RunFolder:
    """The files of one run folder (see the module docstring)."""

    def __init__(self, out):
        self.out = Path(out)
        self.handle = None
        self.writer = None

    # ---------------------------------------------------------------- the lock

    def __enter__(self) -> RunFolder:
        """Lock the folder (``.lock``, flock'ed): a second process that trains into it stops at once
        with a one-line error. The OS drops the lock when a process dies, so none goes stale."""
        import fcntl

        check(not self.out.exists() or self.out.is_dir(), f"run folder {str(self.out)!r} is a file")
        self.out.mkdir(parents=True, exist_ok=True)
        self.handle = open_plain(self.out / ".lock", os.O_RDWR | os.O_CREAT, "r+")
        try:
            fcntl.flock(self.handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.handle.close()
            raise PlumetraceError(
                f"run folder {str(self.out)!r} is in use by another training process "
                "(wait for it, or train into another --out)"
            ) from None
        return self

    def __exit__(self, *exc) -> bool:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
        self.handle.close()  # closing releases the flock
        return False

    def clear(self) -> None:
        """Remove an earlier run's files (a fresh run replaces it)."""
        for name in RUN_FILES:
            (self.out / name).unlink(missing_ok=True)
        for old in self.out.glob("events.out.tfevents.*"):
            old.unlink()

    # ---------------------------------------------------------------- metrics

    def write_config(self, config: dict) -> None:
        write_text(self.out / "config.toml", dumps_toml(config))

    def open_tensorboard(self, purge_step: int) -> None:
        """TensorBoard event files from ``purge_step`` env steps on (a resume drops later events)."""
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is a dependency; a broken install must not stop training
            return
        self.writer = SummaryWriter(log_dir=str(self.out), purge_step=purge_step if purge_step else None)

    def append_row(self, row: dict, first: bool, env_steps: int) -> None:
        """One metrics row (a new file with its header when ``first``), and its values in TensorBoard."""
        path = self.out / "metrics.csv"
        new = first or not path.exists()
        buffer = io.StringIO()  # the row goes out in one write: a kill leaves a whole row or none
        writer = csv.DictWriter(buffer, fieldnames=COLUMNS, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow({k: _csv(row.get(k)) for k in COLUMNS})
        try:
            flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if new else os.O_APPEND)
            with open_plain(path, flags, "w", newline="") as f:
                f.write(buffer.getvalue())
                f.flush()
        except OSError as exc:  # a full disk: one line (a resume rewrites the rows from the checkpoint)
            raise PlumetraceError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
        if self.writer is not None:
            for k, v in row.items():
                if "/" in k and v is not None and not (isinstance(v, float) and math.isnan(v)):
                    self.writer.add_scalar(k, v, env_steps)

    def rewrite_metrics(self, rows: list[dict]) -> None:
        """metrics.csv exactly as ``rows`` (on resume, after a crash left rows past the checkpoint)."""

        def write(tmp):
            with open(tmp, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
                writer.writeheader()
                for row in rows:
                    writer.writerow({k: _csv(row.get(k)) for k in COLUMNS})

        atomic_write(self.out / "metrics.csv", write)

    def write_summary(self, summary: dict) -> None:
        write_text(self.out / "summary.json", json.dumps(summary, indent=2))

    def draw_learning_curve(self, rows: list[dict], title: str) -> None:
        """learning_curve.png; a failure is reported, never raised (it must not lose a finished run)."""
        try:
            from plumetrace.reports.curves import learning_curve

            learning_curve(rows, self.out / "learning_curve.png", title=title)
        except Exception as exc:  # noqa: BLE001
            print(f"plumetrace: learning curve not written ({type(exc).__name__}: {exc})")

    # ---------------------------------------------------------------- checkpoints

    def save_checkpoint(self, data: dict) -> None:
        """Write checkpoint.pt from checkpoint data (training.state.to_data)."""
        save_data({"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **data}, self.out / "checkpoint.pt")

    def load_checkpoint(self) -> dict:
        """Read checkpoint.pt as data; anything else (an older format, a crafted pickle, a damaged
        file) is a one-line PlumetraceError, and nothing in the file is run."""
        return load_data(
            self.out / "checkpoint.pt",
            CHECKPOINT_FORMAT,
            CHECKPOINT_VERSION,
            "run checkpoint",
            hint="a checkpoint of an older plumetrace cannot be resumed",
        )


def _csv(value):
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return value
