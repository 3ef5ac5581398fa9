"""Plume-tracing environments: the batched core and thin standard shells over it."""

from plumetrace.envs.core import (ACTION_NAMES, MOVES, N_ACTIONS, CoreState, EnvConfig, PlumeCore)
from plumetrace.envs.sensors import SensorConfig

__all__ = ["ACTION_NAMES", "MOVES", "N_ACTIONS", "CoreState", "EnvConfig", "PlumeCore", "SensorConfig"]
