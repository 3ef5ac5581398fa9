"""Plume-tracing environments: the batched core (with its one-episode path, ``SingleEpisode``) and
thin standard shells over it.

The shells (``PlumeTraceEnv``, ``PlumeTraceParallelEnv``, ``PlumeTraceVectorEnv``) are imported
on first use, so the core stays importable without Gymnasium or PettingZoo loaded.
"""

from plumetrace.envs.core import ACTION_NAMES, MOVES, N_ACTIONS, CoreState, EnvConfig, PlumeCore
from plumetrace.envs.sensors import SensorConfig
from plumetrace.envs.single import SingleEpisode

_SHELLS = {
    "PlumeTraceEnv": "plumetrace.envs.gym_env",
    "PlumeTraceParallelEnv": "plumetrace.envs.parallel_env",
    "PlumeTraceVectorEnv": "plumetrace.envs.vector_env",
}

__all__ = [
    "ACTION_NAMES",
    "MOVES",
    "N_ACTIONS",
    "CoreState",
    "EnvConfig",
    "PlumeCore",
    "SensorConfig",
    "SingleEpisode",
    *_SHELLS,
]


def __getattr__(name: str):
    if name in _SHELLS:
        import importlib

        return getattr(importlib.import_module(_SHELLS[name]), name)
    raise AttributeError(f"module 'plumetrace.envs' has no attribute {name!r}")
