"""Progress bars for long work: a tqdm bar with rate and ETA on stderr, silent when asked."""

from __future__ import annotations

from tqdm.auto import tqdm


def progress_bar(total: int | None, desc: str, unit: str = "it", enabled: bool = True, **kwargs):
    """A tqdm bar (use as a context manager; ``bar.update(n)``, ``bar.set_postfix(...)``)."""
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, dynamic_ncols=True, smoothing=0.1, **kwargs)
