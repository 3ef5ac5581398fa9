"""Settings of the Bayesian planner and the constants of its likelihood model."""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field

import numpy as np

from plumetrace.errors import PlumetraceError, check

ZERO_LOG = -700.0
"""A zero reading (paper sensor) is consistent with a predicted log C below this (C underflows
to 0 in float64 near log C = -745; the margin covers the field's evaluation order)."""
MIN_POS_LOG = -700.0
"""Positive readings below e^-700 (denormal range, few significant bits) are not used."""
DELTA = 0.5
"""Width (nats) of the residual cluster attributed to one source (noise sd <= ~0.11 nats)."""
Q_SLACK = 1.0
"""Nats beyond the prior's upper end of log q at which a residual cluster is no longer one the
hypothesis explains (see ``belief.explains``)."""
NEG = np.float32(-1e30)
"""The score of a hypothesis that is out (its cell visited): exp(NEG - anything) is 0."""
STALE = -2
"""A next-source belief's confirmation slot that never equals a wanted one: rebuild before use."""
SOURCE_FLOOR_MARGIN = 0.5
"""Nats above the floor the confirmed sources imply that a zero reading still allows: a reading
is C (1 + k e) with k <= 0.10, so C reads below the floor for e below -3 at C up to 1 / 0.7 of it
(0.36 nats); the rest covers the error of the confirmed sources' q."""


@dataclass(frozen=True)
class BeliefConfig:
    """The likelihood's constants (see ``belief``)."""

    sigma: float = 0.1
    """Noise sd of a log-reading, nats (k's upper end)."""
    log_q_range: tuple[float, float] = (float(np.log(0.1)), float(np.log(100.0)))
    """Log-uniform prior range of q = Q/u (g/s over m/s). The default spans an order of magnitude
    beyond each end of the paper's parameter grid (Q 5-20 g/s, u 2-10 m/s: q 0.5-10); the planner
    is not told a map's Q or u. A reading bounds q only relative to the prior's lower end, so a
    prior reaching far below the grid leaves every cell a weak source could hide in."""
    log_else_many: float = -5.0
    """Log-density of a reading explained by another unconfirmed source (several remain)."""
    log_else_one: float = -25.0
    """The same when only one source remains (a single source must explain every reading)."""
    log_violation: float = -30.0
    """Log-probability of a zero/bounded reading where the hypothesis predicts more (paper: a
    noise draw below -1/k; the realistic sensor's miss probability replaces it)."""


@dataclass(frozen=True)
class BayesConfig:
    """Settings of the Bayesian planner."""

    belief: BeliefConfig = field(default_factory=BeliefConfig)
    """Likelihood constants."""
    confirm_prob: float = 0.5
    """Posterior probability at which a visited top cell counts as a found source (untold)."""
    distance_weight: float = 0.6
    """Nats of log-probability one move of distance is worth when ranking targets."""
    overlap_weight: float = 6.0
    """Nats a candidate loses per reading already explained by a chosen target."""
    n_candidates: int = 12
    """Candidate cells examined per step for target selection."""
    explore_below: float = 0.05
    """A target less probable than this sends its agent to probe instead (information moves)."""
    probe_distances: tuple[int, ...] = (1, 3, 6)
    """Probe cells: this many cells from an agent along each axis direction."""
    probe_samples: int = 1024
    """Hypotheses drawn from the belief to value probe cells. After the first find the belief
    over the next source is nearly flat over thousands of cells and one probe reveals a small
    share of it: too few draws value most probes at 0 and the agents walk at random."""
    probe_commitment: float = 1.25
    """An agent's previous probe goal, while still unvisited, counts this much more (hysteresis:
    without it two near-equal goals can make an agent step back and forth for ever)."""
    explained_share: float = 0.5
    """A reading of which the confirmed sources predict at least this share is an upper bound
    for the others; below it, its residual is a positive reading for them."""
    reveal_share: float = 0.3
    """A probe reveals a hypothesis where it predicts at least this share of what the
    confirmed sources predict there."""
    condition_prob: float = 0.3
    """When the belief's best cell is this likely and another source remains, the agents not
    heading there plan on the belief over the next source given that cell's best hypothesis,
    so the next source's search starts before the first is found (> 1: never)."""
    floor_from_sources: bool = True
    """A sensor with a relative floor (the realistic one: a share of the map's largest
    concentration): once a source is confirmed, zero readings bound the others' q by the floor
    its predicted field implies (that share of its largest concentration in the grid, +
    ``SOURCE_FLOOR_MARGIN``), not by the smallest positive reading, which lies well above the
    floor. Assumes the confirmed sources make the map's maximum; a stronger remaining source
    pays the sensor's miss penalty for the zeros it breaks (two tracked), not exclusion."""
    own_footprint: bool = True
    """A sensor with a relative floor: a positive reading can only be explained by a hypothesis
    whose own footprint holds the cell, i.e. whose log g there lies within the reach
    ``evidence.footprint_reach`` gives of its own peak in the grid. (The map's maximum is at
    least a source's own peak, the floor is that share of the maximum, and a positive reading
    lies above the floor, so the source that makes a reading reads there at least ~the floor's
    share of its own peak.) Without it a far hypothesis with a large q could explain it."""
    chunk: int = 256
    """Episodes scored together (bounds temporary memory)."""


def with_overrides(config: BayesConfig, overrides: list[str] | tuple[str, ...]) -> BayesConfig:
    """``config`` with ``key=value`` overrides (a TOML value; ``belief.`` prefix for the
    BeliefConfig fields), e.g. ``probe_samples=2048`` or ``belief.log_q_range=[-6.9, 6.9]``."""
    top: dict = {}
    belief: dict = {}
    for item in overrides:
        check("=" in item, f"override {item!r} must look like key=value")
        key, text = (s.strip() for s in item.split("=", 1))
        owner, name = (BeliefConfig, key.removeprefix("belief.")) if key.startswith("belief.") else (BayesConfig, key)
        allowed = [f.name for f in dataclasses.fields(owner) if f.name != "belief"]
        check(name in allowed, f"unknown {owner.__name__} field {name!r} (allowed: {', '.join(allowed)})")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            raise PlumetraceError(f"override {item!r}: {text!r} is not a TOML value") from None
        (belief if owner is BeliefConfig else top)[name] = tuple(value) if isinstance(value, list) else value
    config = dataclasses.replace(config, **top)
    return dataclasses.replace(config, belief=dataclasses.replace(config.belief, **belief)) if belief else config
