"""The one exception type for bad user input (config values, files, CLI arguments).

The CLI turns it into a one-line message and exit code 2; library callers get a ValueError
subclass they can catch.
"""


class PlumetraceError(ValueError):
    """Bad input: the message names the bad value and what is allowed."""


def check(condition: bool, message: str) -> None:
    """Raise PlumetraceError(message) unless condition holds."""
    if not condition:
        raise PlumetraceError(message)


def available_memory() -> int:
    """Bytes of memory this machine can still give (Linux MemAvailable; else the total)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import os

    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def check_memory(n_bytes: float, what: str) -> None:
    """Refuse work whose arrays alone would need more than 80% of the available memory, before
    any of it is allocated; ``what`` names the input that sets the size."""
    have = available_memory()
    check(
        n_bytes <= 0.8 * have,
        f"{what} would need about {_size(n_bytes)} of memory; this machine has {_size(have)} available",
    )


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"
