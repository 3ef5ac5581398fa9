"""Evaluation: fixed episode suites, KPIs with confidence intervals, tables.

suite = make_suite(dataset)                       # or load_suite("suite.json")
results = run_suite(make_suite_policy("greedy", suite, dataset), suite, dataset)
summarize(results)["eval/success_rate"]
evaluate_policy(model_or_callable, suite)         # any policy: SB3 .predict or obs -> action
evaluate_policy(model, suite, env_fn=lambda env: FrameStackObservation(env, 4))  # your wrappers
SuiteReplayEnv(suite)                             # the suite's episodes as a Gymnasium env
"""

from plumetrace.evaluation.external import ExternalPolicy, evaluate_policy
from plumetrace.evaluation.metrics import summarize, wilson_interval
from plumetrace.evaluation.replay import SuiteReplayEnv, SuiteReplayVectorEnv
from plumetrace.evaluation.runner import EpisodeResults, make_suite_policy, run_suite, suite_core, suite_task
from plumetrace.evaluation.suite import Suite, load_suite, make_suite, save_suite

__all__ = [
    "EpisodeResults",
    "ExternalPolicy",
    "evaluate_policy",
    "Suite",
    "SuiteReplayEnv",
    "SuiteReplayVectorEnv",
    "load_suite",
    "make_suite",
    "make_suite_policy",
    "run_suite",
    "save_suite",
    "suite_core",
    "suite_task",
    "summarize",
    "wilson_interval",
]
