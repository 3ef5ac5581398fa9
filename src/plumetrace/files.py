"""File helpers shared by every area: atomic writes (nothing half-written is left on disk) and
JSON reading with one-line errors."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from plumetrace.errors import PlumetraceError, check


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write, suffix: str = ".tmp") -> None:
    """Call write(tmp_path) and rename the result to path; nothing half-written is left.
    ``suffix`` ends the temporary name (for writers that pick a format by extension)."""
    path = Path(path)
    tmp = None
    try:
        check(not path.is_dir(), f"cannot write {str(path)!r}: it is a directory")
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
        os.close(fd)
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except OSError as exc:
        raise PlumetraceError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.remove(tmp)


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
