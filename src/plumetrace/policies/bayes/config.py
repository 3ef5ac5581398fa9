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


LIKELIHOODS = ("auto", "steady", "intermittent")
"""How the planner scores a reading (``BayesConfig.likelihood``)."""


@dataclass(frozen=True)
class IntermittentConfig:
    """The intermittent likelihood's constants (``likelihood="intermittent"``, see ``intermittent``)."""

    meander: float | None = None
    """Std of the wind heading's wander, degrees, that the mean field assumes (None: the task's
    puffs' meander, 0 on a steady plume)."""
    meander_time: float | None = None
    """Correlation time of the heading's wander, seconds (None: the task's puffs'; inf: frozen)."""
    wind_speed: float = 5.0
    """Wind speed (m/s) assumed for a puff's travel time in the meander's spread (the planner is
    not told u; inf: the frozen-heading limit, spread d sin(theta))."""
    relative_threshold: float | None = None
    """Detection threshold as a share of the map's steady peak (None: the task's puffs')."""
    hit_max: float = 0.95
    """Largest probability of a positive reading inside a hypothesis's instantaneous plume (< 1:
    a zero never rules a hypothesis out)."""
    spread: float = 1.0
    """Std (nats) of a positive reading's log around its expected value given a hit."""
    explain_hit: float = 0.05
    """A positive reading where a confirmed source's hit probability is at least this is its
    reading: unused for the sources that remain."""
    peak_ratio: float = 1.0
    """With several sources the map's steady peak, which sets the threshold, may be another
    source's: > 1 scores a hypothesis both with the threshold at ``relative_threshold`` of its
    own peak (weight 1 / n_sources: it is the strongest) and at this many times that (the
    rest), the level fixed over the episode (1, the default: one level, the threshold always its
    own; docs/bayesian.md has what 10 measured)."""

    def __post_init__(self) -> None:
        for name in ("meander", "meander_time", "relative_threshold"):
            value = getattr(self, name)
            check(
                value is None or (isinstance(value, (int, float)) and not isinstance(value, bool) and value >= 0),
                f"intermittent {name} {value!r} must be None or a number >= 0",
            )
        check(self.meander is None or self.meander < 90, f"intermittent meander {self.meander!r} must be < 90 degrees")
        check(
            self.relative_threshold is None or self.relative_threshold < 1,
            f"intermittent relative_threshold {self.relative_threshold!r} must be < 1",
        )
        check(self.wind_speed > 0, f"intermittent wind_speed {self.wind_speed!r} m/s must be > 0")
        check(0 < self.hit_max < 1, f"intermittent hit_max {self.hit_max!r} must be > 0 and < 1")
        check(0 < self.spread < 10, f"intermittent spread {self.spread!r} nats must be > 0 and < 10")
        check(0 < self.explain_hit <= 1, f"intermittent explain_hit {self.explain_hit!r} must be > 0 and <= 1")
        share = self.relative_threshold or 0.0
        check(
            isinstance(self.peak_ratio, (int, float)) and 1 <= self.peak_ratio and share * self.peak_ratio < 1,
            f"intermittent peak_ratio {self.peak_ratio!r} must be >= 1 and keep the threshold below the peak",
        )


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
    likelihood: str = "auto"
    """How a reading is scored: "steady" (the steady plume plus the sensor's noise),
    "intermittent" (a puff plume: a hurdle model on the meandering mean field, ``intermittent``),
    or "auto": intermittent when the task's plume is moving (TaskInfo.puffs), else steady."""
    intermittent: IntermittentConfig = field(default_factory=IntermittentConfig)
    """The intermittent likelihood's constants."""

    stop_risk: float = 0.003
    """Declare task (the count hidden, docs/hidden-count.md): the swarm declares the search
    complete once the posterior probability that a source remains falls below this (``count``;
    its trade-off between steps and missed sources is in docs/results.md)."""

    def __post_init__(self) -> None:
        check(0 < self.stop_risk < 1, f"bayes stop_risk {self.stop_risk!r} must be > 0 and < 1")
        check(
            self.likelihood in LIKELIHOODS,
            f"bayes likelihood {self.likelihood!r} must be one of {', '.join(LIKELIHOODS)}",
        )


def with_overrides(config: BayesConfig, overrides: list[str] | tuple[str, ...]) -> BayesConfig:
    """``config`` with ``key=value`` overrides (a TOML value; ``belief.`` and ``intermittent.``
    prefixes for the BeliefConfig and IntermittentConfig fields), e.g. ``probe_samples=2048``,
    ``belief.log_q_range=[-6.9, 6.9]`` or ``intermittent.spread=1.2``."""
    nested = {"belief": BeliefConfig, "intermittent": IntermittentConfig}
    top: dict = {}
    inner: dict = {name: {} for name in nested}
    for item in overrides:
        check("=" in item, f"override {item!r} must look like key=value")
        key, text = (s.strip() for s in item.split("=", 1))
        prefix, _, rest = key.partition(".")
        owner, name = (nested[prefix], rest) if rest and prefix in nested else (BayesConfig, key)
        allowed = [f.name for f in dataclasses.fields(owner) if f.name not in nested]
        check(name in allowed, f"unknown {owner.__name__} field {name!r} (allowed: {', '.join(allowed)})")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            raise PlumetraceError(f"override {item!r}: {text!r} is not a TOML value") from None
        value = tuple(value) if isinstance(value, list) else value
        (top if owner is BayesConfig else inner[prefix])[name] = value
    config = dataclasses.replace(config, **top)
    for prefix, values in inner.items():
        if values:
            config = dataclasses.replace(config, **{prefix: dataclasses.replace(getattr(config, prefix), **values)})
    return config
