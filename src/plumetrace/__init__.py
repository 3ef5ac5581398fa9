"""plumetrace: multi-source plume tracing with drone swarms.

    import plumetrace
    env = plumetrace.PlumeTraceEnv(n_agents=2)            # or gym.make("plumetrace/PlumeTrace-v0")
    suite = plumetrace.make_suite(plumetrace.default_dataset(), n_episodes=500)
    plumetrace.evaluate_policy(my_policy, suite)           # the same KPIs as `plumetrace evaluate`

The names below are imported on first use, so ``import plumetrace`` stays light (it only
registers the Gymnasium id).
"""

__version__ = "0.1.0"

from plumetrace.envs import registration as _registration  # noqa: E402,F401  registers plumetrace/PlumeTrace-v0

_EXPORTS = {
    "PlumetraceError": "plumetrace.errors",
    "EnvConfig": "plumetrace.envs.core",
    "PlumeCore": "plumetrace.envs.core",
    "SensorConfig": "plumetrace.envs.sensors",
    "PlumeTraceEnv": "plumetrace.envs.gym_env",
    "PlumeTraceParallelEnv": "plumetrace.envs.parallel_env",
    "PlumeTraceVectorEnv": "plumetrace.envs.vector_env",
    "FeatureObservation": "plumetrace.wrappers",
    "FeatureObservationVector": "plumetrace.wrappers",
    "MapDataset": "plumetrace.scenarios.dataset",
    "default_dataset": "plumetrace.scenarios.dataset",
    "load_dataset": ("plumetrace.scenarios.dataset", "load"),
    "Suite": "plumetrace.evaluation.suite",
    "make_suite": "plumetrace.evaluation.suite",
    "load_suite": "plumetrace.evaluation.suite",
    "save_suite": "plumetrace.evaluation.suite",
    "run_suite": "plumetrace.evaluation.runner",
    "summarize": "plumetrace.evaluation.metrics",
    "evaluate_policy": "plumetrace.evaluation.external",
    "make_policy": "plumetrace.policies.registry",
    "ENV_ID": "plumetrace.envs.registration",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        target = _EXPORTS[name]
        module, attr = target if isinstance(target, tuple) else (target, name)
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'plumetrace' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
