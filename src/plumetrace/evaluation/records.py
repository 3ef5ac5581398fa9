"""The result record of one evaluation: its name, its metrics and what it ran on.

record = evaluation_record(name, results, suite, dataset, label, suite_file)
reports.tables.write_result(out, record, episodes=results)
"""

from __future__ import annotations

from pathlib import Path

from plumetrace.evaluation.metrics import summarize
from plumetrace.reports.tables import machine, result_record

MODEL_FILES = ("model", "best", "final", "checkpoint")
"""File stems that say nothing of the model: a result is named after the model's folder."""


def model_result_name(path) -> str:
    """A learned model's result name: its folder's name when the file's stem says nothing
    (models/addrqn-fast-n2/model.pt -> addrqn-fast-n2, runs/x/best.pt -> x-best)."""
    path = Path(path)
    if path.stem in MODEL_FILES and path.parent.name:
        return path.parent.name if path.stem == "model" else f"{path.parent.name}-{path.stem}"
    return path.stem


def evaluation_meta(suite, dataset, label: str, suite_file, results=None) -> dict:
    """What a result file records about the run besides its metrics (with ``results``, also the
    batch layout it ran in: see evaluation.runner)."""
    meta = {
        "suite": suite.fingerprint(),
        "suite_file": str(suite_file),
        "dataset": label,
        "episodes": suite.n_episodes,
        "n_agents": suite.n_agents,
        "n_sources": source_range(dataset),
        "max_steps": suite.max_steps,
        "sensor": suite.sensor,
        "machine": machine(),
    }
    if suite.faults.enabled:  # a run without faults (profile "none") records no fault profile
        meta["faults"] = suite.fault_profile
    if suite.puffs is not None:  # a steady-plume run records no plume, as before puffs existed
        meta["plume"] = f"puff, meander {suite.puffs.meander:g} deg"
    if getattr(suite, "task", "paper") != "paper":  # a run of the paper's task records no task
        meta["task"] = suite.task
    if results is not None and getattr(results, "layout", None):
        meta["layout"] = dict(results.layout)
    return meta


def source_range(dataset):
    """Sources per map: M, or "LO-HI" for a dataset whose maps draw their count."""
    c = dataset.config
    return f"{c.n_sources}-{c.max_sources}" if getattr(c, "varying", False) else dataset.n_sources


def evaluation_record(name: str, results, suite, dataset, label: str, suite_file) -> dict:
    """The result record of ``results`` (a run of ``suite``): metrics and the run's meta."""
    return result_record(name, summarize(results), evaluation_meta(suite, dataset, label, suite_file, results))
