"""plumetrace: multi-source plume tracing with drone swarms."""

__version__ = "0.1.0"

from plumetrace.envs import registration as _registration  # noqa: E402,F401  registers plumetrace/PlumeTrace-v0
