"""plumetrace: multi-source plume tracing with drone swarms."""

__version__ = "0.1.0"
