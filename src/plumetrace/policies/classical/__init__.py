"""Classical searchers, batched over episodes: random walk (``random_walk``), lawnmower sweep
(``lawnmower``), greedy climber (``greedy``), cast-and-surge and spiral-surge (``surge``).

Each works for any number of agents and sources and any wind heading it is told of (TaskInfo),
and uses only what the observation shows: every agent's reading and cell (shared over the mesh
radio). None reads the core's state. Under faults (docs/faults.md) they record only the entries
that are current (a failed drone's or a dropped message's entry is not a reading), steer a drone
out of contact by dead reckoning (``reckon``: it is taken to have flown the move it was given),
hand no probe to a failed drone, and the lawnmower splits its sweep again among the survivors; the
other searchers' exploration paths each cover the whole grid, so survivors reach a failed drone's
share. Readings are Gaussian-plume concentrations with relative noise: zero upwind of every
source (the source cell itself reads 0) and positive, often tiny, downwind of it, so the
log-reading carries the gradient far into the plume's tails. What they share (the wind frame,
the swarm's memory, the exploration paths) lives in ``common`` and ``memory``.
"""

from plumetrace.policies.classical.common import reckon, toward
from plumetrace.policies.classical.greedy import GreedyClimber
from plumetrace.policies.classical.lawnmower import Lawnmower
from plumetrace.policies.classical.random_walk import RandomWalk
from plumetrace.policies.classical.surge import CastAndSurge, SpiralSurge

__all__ = ["CastAndSurge", "GreedyClimber", "Lawnmower", "RandomWalk", "SpiralSurge", "reckon", "toward"]
