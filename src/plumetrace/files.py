"""File helpers shared by every area: atomic writes (nothing half-written is left on disk) and
JSON reading with one-line errors."""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from plumetrace.errors import PlumetraceError, check

STOP_SIGNALS = ("SIGINT", "SIGTERM")


@contextmanager
def held_signals():
    """Hold SIGINT and SIGTERM back while the block runs, for the steps that must not be cut in two
    (renaming a set of files, forking or stopping workers): a signal that comes meanwhile is
    recorded and raised again once the block has ended, so its handler (KeyboardInterrupt, say)
    runs then. Python runs handlers in the main thread whichever thread the signal reached, so
    they are swapped there (elsewhere the block runs as it is); the stop signals are also blocked
    in this thread, so a process forked in the block starts with them blocked."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    previous: dict = {}
    try:
        for name in STOP_SIGNALS:
            number = getattr(signal, name)
            if signal.getsignal(number) is not None:  # None: a handler not set from Python, left alone
                previous[number] = signal.signal(number, lambda signum, frame: came.append(signum))
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, set(previous))
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        if came:
            signal.raise_signal(came[0])  # handled now as it would have been (ignored, if it was)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


ORPHAN_AGE_S = 3600.0
"""Temporary files of the old naming (no process id) older than this are removed as orphans."""


def remove_orphans(path: str | Path, suffix: str = ".tmp") -> list[Path]:
    """Remove the temporary files that killed writes of ``path`` left beside it: those named for
    a process that no longer runs (and, of the older naming without a process id, those older
    than ORPHAN_AGE_S). Returns what was removed."""
    import glob
    import time

    path = Path(path)
    removed = []
    if not path.parent.is_dir():
        return removed
    for tmp in path.parent.glob(f".{glob.escape(path.name)}.*{glob.escape(suffix)}"):
        token = tmp.name[len(path.name) + 2 :].split(".", 1)[0]
        try:
            stale = (
                (not _alive(int(token)))
                if token.isdigit() and "." in tmp.name[len(path.name) + 2 :]
                else time.time() - tmp.stat().st_mtime > ORPHAN_AGE_S
            )
            if stale:
                tmp.unlink()
                removed.append(tmp)
        except OSError:
            pass
    return removed


def _temporary(path: Path, suffix: str) -> str:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    return tmp


def atomic_write(path: str | Path, write, suffix: str = ".tmp") -> None:
    """Call write(tmp_path) and rename the result to path; nothing half-written is left.
    ``suffix`` ends the temporary name (for writers that pick a format by extension). The
    temporary name holds the process id, so orphans of killed writes are recognised and removed
    by the next write of the same path (``remove_orphans``)."""
    path = Path(path)
    tmp = None
    try:
        check(not path.is_dir(), f"cannot write {str(path)!r}: it is a directory")
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_orphans(path, suffix)
        tmp = _temporary(path, suffix)
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except OSError as exc:
        raise PlumetraceError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.remove(tmp)


def write_set(files: dict, remove=()) -> None:
    """Write several files as one set: ``files`` maps each path to ``write(tmp_path)``, and every
    file goes to a temporary name first (a failure or an interrupt there leaves the old set
    untouched), then all are renamed, the first key of ``files`` last, and the paths in ``remove``
    (files of an older set that this one lacks) are deleted before that last rename. So the first
    file (a result's JSON, an episode's record) is new only once all the others are. A temporary
    name ends in its file's own extension (for writers that pick a format by it)."""
    items = [(Path(p), write) for p, write in files.items()]
    temps: list[tuple[str, Path]] = []
    try:
        for path, write in items:
            check(not path.is_dir(), f"cannot write {str(path)!r}: it is a directory")
            path.parent.mkdir(parents=True, exist_ok=True)
            suffix = path.suffix or ".tmp"
            remove_orphans(path, suffix)
            remove_orphans(path)  # the earlier naming, which ended in .tmp
            tmp = _temporary(path, suffix)
            temps.append((tmp, path))
            write(tmp)
            os.chmod(tmp, 0o666 & ~_umask())
        with held_signals():  # an interrupt lands before or after the renames, never between them
            for tmp, path in temps[1:]:
                os.replace(tmp, path)
            for stale in remove:
                Path(stale).unlink(missing_ok=True)
            os.replace(*temps[0])
    except OSError as exc:
        named = dict(temps).get(exc.filename, exc.filename) or (temps[-1][1] if temps else items[0][0])
        raise PlumetraceError(f"cannot write {str(named)!r}: {exc.strerror or exc}") from None
    finally:
        for tmp, _ in temps:
            if os.path.exists(tmp):
                os.remove(tmp)


def write_text_set(files: dict, remove=()) -> None:
    """Write several UTF-8 text files (path -> text) as one set (``write_set``)."""
    write_set({path: _text_writer(text) for path, text in files.items()}, remove=remove)


def _text_writer(text: str):
    return lambda tmp: Path(tmp).write_text(text, encoding="utf-8")


def write_text(path: str | Path, text: str) -> Path:
    """Write a UTF-8 text file atomically."""
    atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    return Path(path)


def read_json(path: str | Path, what: str):
    """The parsed JSON of ``path``; a missing or unparsable file is a one-line error naming
    ``what`` it should have been (e.g. "suite file")."""
    path = Path(path)
    check(path.is_file(), f"{what} {str(path)!r} does not exist")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PlumetraceError(f"{what} {str(path)!r} is damaged or not JSON ({type(exc).__name__})") from None
