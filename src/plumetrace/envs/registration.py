"""Registers ``plumetrace/PlumeTrace-v0`` with Gymnasium (done on ``import plumetrace``).

    import gymnasium as gym, plumetrace
    env = gym.make("plumetrace/PlumeTrace-v0", n_agents=3, sensor="realistic")
    envs = gym.make_vec("plumetrace/PlumeTrace-v0", num_envs=1024, vectorization_mode="vector_entry_point")

The environments themselves are imported only when made.
"""

from __future__ import annotations

ENV_ID = "plumetrace/PlumeTrace-v0"


def register_envs() -> None:
    """Register the env id once (idempotent)."""
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="plumetrace.envs.gym_env:PlumeTraceEnv",
        vector_entry_point="plumetrace.envs.vector_env:PlumeTraceVectorEnv",
        disable_env_checker=False,
    )


register_envs()
