"""The optional dependencies (pyproject's extras), checked where a command needs one.

``pip install plumetrace`` is the core (envs, physics, searchers, evaluation, figures); torch,
numba and ray come with the extras [learn], [bayes] and [ray]. A command that needs one calls
``require`` before any work, so a lean install ends in one line (the CLI's exit 2) that names the
package and the extra, not in a traceback from deep inside an import.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from plumetrace.errors import PlumetraceError


def require(module: str, extra: str, needed_by: str, package: str | None = None) -> ModuleType:
    """``module`` imported, or PlumetraceError: ``needed_by`` needs ``package`` (default: the
    module's top-level name), installed with ``pip install 'plumetrace[<extra>]'``."""
    package = package or module.split(".")[0]
    hint = f"pip install 'plumetrace[{extra}]'"
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        name = getattr(exc, "name", None) or ""
        if f"{module}.".startswith(f"{name}.") and isinstance(exc, ModuleNotFoundError):  # it is absent
            raise PlumetraceError(f"{needed_by} needs {package}, which is not installed: {hint}") from None
        # installed but broken: a dependency of its own missing, a shared library, a version clash
        reason = " ".join(str(exc).split())
        raise PlumetraceError(f"{needed_by} needs {package}, which cannot be imported ({reason}): {hint}") from None
