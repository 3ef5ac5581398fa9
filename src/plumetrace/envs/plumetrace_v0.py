"""PettingZoo's module convention for plumetrace: ``env()``, ``raw_env()`` and ``parallel_env()``.

    from plumetrace.envs import plumetrace_v0
    par = plumetrace_v0.parallel_env(n_agents=3, max_cycles=500)   # ParallelEnv
    aec = plumetrace_v0.env(n_agents=3)                            # AEC, with PettingZoo's wrappers

Every function takes PlumeTraceParallelEnv's keyword arguments (``max_cycles`` is the step cap,
an alias of ``max_steps``). The AEC version is PettingZoo's own conversion of the parallel env
(``parallel_to_aec``): the agents act in turn and the joint step happens after the last one.
"""

from __future__ import annotations

from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from plumetrace.envs.gym_env import check_render_mode
from plumetrace.envs.parallel_env import PlumeTraceParallelEnv


class OrderEnforcing(wrappers.OrderEnforcingWrapper):
    """PettingZoo's OrderEnforcingWrapper whose ``render`` also takes the optional mode that
    RLlib's PettingZooEnv passes (``env.render(self.render_mode)``)."""

    def render(self, mode: str | None = None):
        check_render_mode(mode, self.render_mode)
        return super().render()


def parallel_env(**kwargs) -> PlumeTraceParallelEnv:
    """The ParallelEnv (all drones move at once)."""
    return PlumeTraceParallelEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC env without PettingZoo's checking wrappers."""
    return parallel_to_aec_wrapper(parallel_env(**kwargs))


def env(**kwargs):
    """The AEC env with PettingZoo's usual wrappers (out-of-bounds actions, call order)."""
    return OrderEnforcing(wrappers.AssertOutOfBoundsWrapper(raw_env(**kwargs)))
