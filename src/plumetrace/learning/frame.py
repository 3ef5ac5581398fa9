"""The wind frame the learner observes and acts in; it lives in ``plumetrace.envs.frame``, where
the Gymnasium wrappers (plumetrace.wrappers, below the learner's layer) use the same one."""

from plumetrace.envs.frame import WindFrame

__all__ = ["WindFrame"]
