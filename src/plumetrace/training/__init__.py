"""Training: the loop (collect -> learn -> validate -> log), its collectors, run folder and config.

    from plumetrace.training import train, resume, load_run_config
    from plumetrace.training.config import run_config

``plumetrace.training.config`` loads no torch; ``train`` and ``resume`` are imported from
training/loop.py on first use, so importing this package (or ``load_run_config``) stays light.
"""

from __future__ import annotations

__all__ = ["load_run_config", "resume", "train"]


def __getattr__(name: str):
    if name == "load_run_config":
        from plumetrace.training.config import load_run_config

        return load_run_config
    if name in __all__:
        from plumetrace.training import loop

        return getattr(loop, name)
    raise AttributeError(f"module 'plumetrace.training' has no attribute {name!r}")
