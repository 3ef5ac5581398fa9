"""The Bayesian multi-source planner (``--policy bayes``), as a package:

- ``config``: its settings (``BayesConfig``, ``BeliefConfig``) and model constants;
- ``belief``: the plume hypotheses and their per-hypothesis statistics;
- ``state``: the per-episode memory (``BayesState``, composed of row tables);
- ``evidence``: folding readings into a belief; ``confirm``: finds and confirmations;
- ``goals``: candidate targets, probes and their assignment; ``planner``: ``BayesPolicy``;
- ``kernels``: the compiled per-hypothesis loops; ``model``: what the planner knows of its task.
"""

from plumetrace.policies.bayes.config import BayesConfig, BeliefConfig
from plumetrace.policies.bayes.planner import BayesPolicy
from plumetrace.policies.bayes.state import BayesState

__all__ = ["BayesConfig", "BayesPolicy", "BayesState", "BeliefConfig"]
