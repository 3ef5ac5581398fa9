"""Registers ``plumetrace/PlumeTrace-v0`` with Gymnasium (done on ``import plumetrace``).

    import gymnasium as gym, plumetrace
    env = gym.make("plumetrace/PlumeTrace-v0", n_agents=3, sensor="realistic")
    envs = gym.make_vec("plumetrace/PlumeTrace-v0", num_envs=1024, vectorization_mode="vector_entry_point")

The environments themselves are imported only when made. ``max_episode_steps`` is the env's
default step cap (EnvConfig.max_steps), so the TimeLimit gym.make adds truncates in the same step
as the env itself and TimeAwareObservation reads the cap from the spec. In a worker process that
has not imported plumetrace (a fresh interpreter, as the "spawn" and "forkserver" start methods give) use
the id with its module, ``"plumetrace:plumetrace/PlumeTrace-v0"``: Gymnasium imports the module
(which registers the id) before it looks the id up.
"""

from __future__ import annotations

ENV_ID = "plumetrace/PlumeTrace-v0"
MAX_EPISODE_STEPS = 5000
"""The registered cap: EnvConfig.max_steps's default (a test keeps them equal; the core is not
imported here, so ``import plumetrace`` stays light)."""


def register_envs() -> None:
    """Register the env id once (idempotent)."""
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="plumetrace.envs.gym_env:PlumeTraceEnv",
        vector_entry_point="plumetrace.envs.vector_env:PlumeTraceVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
        disable_env_checker=False,
    )


register_envs()
