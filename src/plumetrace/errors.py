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


def check_size(name: str, value: int, bytes_of, low: int = 1) -> None:
    """Refuse ``name=value`` when ``bytes_of(value)`` (the bytes its arrays would take, growing
    with the value) is more than check_memory allows; the message names the value, what it would
    need and the largest value this machine allows (found by bisection), before anything is
    allocated."""
    budget = 0.8 * available_memory()
    need = float(bytes_of(value))
    if need <= budget:
        return
    lo, hi = low, value  # bytes_of(lo) may fit, bytes_of(hi) does not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if bytes_of(mid) <= budget else (lo, mid)
    largest = f"at most {lo}" if bytes_of(lo) <= budget else "no value fits beside the other settings"
    raise PlumetraceError(
        f"{name}={value!r} would need about {_size(need)} of memory; this machine has "
        f"{_size(available_memory())} available ({name}: {largest})"
    )


def check_sizes(values: dict, bytes_of, low: int = 1) -> None:
    """check_size over several settings ``values`` ({name: value}) that ``bytes_of(**values)``
    (names with "." as "__") grows with: when they do not fit together, the setting whose smallest
    value would save the most is named, with its largest value that fits beside the others."""
    key = {name: name.replace(".", "__") for name in values}
    given = {key[name]: value for name, value in values.items()}
    need = float(bytes_of(**given))
    if need <= 0.8 * available_memory():
        return
    name = max(values, key=lambda n: need - float(bytes_of(**{**given, key[n]: low})))
    check_size(name, values[name], lambda v: bytes_of(**{**given, key[name]: v}), low)


def _size(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"
