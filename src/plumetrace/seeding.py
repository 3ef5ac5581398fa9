"""One root seed -> named, independent NumPy random streams. Never global random state.

    streams = Streams(seed=0)
    rng = streams.generator("maps")      # the same every time for seed 0

Stream names are a closed list so a typo fails loudly instead of silently seeding a new stream.
"""

from __future__ import annotations

import hashlib

import numpy as np

from plumetrace.errors import check

STREAM_NAMES = ("maps", "starts", "noise", "exploration", "init", "replay", "eval", "policy", "injection")


def stream_seed(root_seed: int, name: str) -> np.random.SeedSequence:
    """The SeedSequence of stream ``name`` under ``root_seed`` (stable across runs and machines)."""
    check(name in STREAM_NAMES, f"random stream {name!r} is not one of {', '.join(STREAM_NAMES)}")
    check(
        isinstance(root_seed, (int, np.integer)) and root_seed >= 0,
        f"seed {root_seed!r} must be a non-negative integer",
    )
    key = int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")
    return np.random.SeedSequence([int(root_seed), key])


class Streams:
    """Named generators derived from one root seed."""

    def __init__(self, seed: int):
        self.seed = int(seed)

    def generator(self, name: str) -> np.random.Generator:
        return np.random.default_rng(stream_seed(self.seed, name))
