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
