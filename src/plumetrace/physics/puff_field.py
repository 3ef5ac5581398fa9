"""The puff field: the per-puff factors and the concentration sum over puffs (physics/puffs.py's
model; split from it so that the state and its time step stay apart from what is read off them).

Per puff: amplitude = mass / ((2 pi)^1.5 sy^2 sz) (0 when dead), 1/(2 sy^2) and 1/(2 sz^2), from
the sigmas of its travel (_update_sigmas, _update_factors, made by puff_step), or, with a steady
wind speed, looked up by age in the state's age tables (_age_tables, made once by puff_init;
puff_factors fills the per-slot arrays from them). puff_concentration sums the ground-reflected
Gaussians at points, in NumPy blocks or in physics/puff_kernels.py's compiled loop (compiled_sum,
exponent_cutoff: the env's one-drone path calls them directly).

This module needs PuffState and PuffConfig only as annotations, so it imports nothing from
puffs.py at run time and puffs.py can import it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from plumetrace.errors import PlumetraceError, check
from plumetrace.physics.dispersion import sigmas
from plumetrace.physics.plume import _finite
from plumetrace.physics.puff_kernels import EXACT_CUTOFF, aged_point_puff_sum, point_puff_sum

if TYPE_CHECKING:
    from plumetrace.physics.puffs import PuffConfig, PuffState

_SQRT_2PI_CUBED = (2.0 * math.pi) ** 1.5
CONCENTRATION_BLOCK = 16384
"""Point-puff pairs puff_concentration works on at a time (about 128 KiB a buffer)."""


def _age_tables(state: PuffState, config: PuffConfig) -> tuple:
    """The per-age factor tables of a steady-speed state: the puff of age index q (q // k steps
    after its release step, k-th of its step) has travelled u * age(q), so its sigmas and factors
    are fixed for the episode's life."""
    k = config.puffs_per_step
    q = np.arange(config.slots)
    ages = (q // k) * config.time_step + ((q % k) + 0.5) * (config.time_step / k)
    travel = state.source_u[..., None] * ages  # (E, S, P)
    sigma_y, sigma_z = np.empty_like(travel), np.empty_like(travel)
    flat = state.stability.reshape(-1)
    for c in np.unique(flat):
        rows = flat == c
        sy, sz = sigmas(travel.reshape(flat.size, -1)[rows], str(c), state.scheme)
        sigma_y.reshape(flat.size, -1)[rows], sigma_z.reshape(flat.size, -1)[rows] = sy, sz
    mass = (state.source_q * (config.time_step / k))[..., None]
    sy2 = sigma_y * sigma_y
    amplitude = sy2 * _SQRT_2PI_CUBED
    amplitude *= sigma_z
    amplitude = mass / amplitude
    return sigma_y, sigma_z, amplitude, 0.5 / sy2, 0.5 / (sigma_z * sigma_z)


def _update_sigmas(state: PuffState) -> None:
    classes = np.unique(state.stability)
    if len(classes) == 1:
        state.sigma_y, state.sigma_z = sigmas(state.travel, str(classes[0]), state.scheme)
        return
    # whole (episode, source) rows by class: row indexing, cheaper than a mask over every puff
    flat = state.stability.reshape(-1)
    travel = state.travel.reshape(flat.size, -1)
    sigma_y = state.sigma_y.reshape(flat.size, -1)
    sigma_z = state.sigma_z.reshape(flat.size, -1)
    for c in classes:
        rows = np.flatnonzero(flat == c)
        sigma_y[rows], sigma_z[rows] = sigmas(travel[rows], str(c), state.scheme)


def puff_factors(state: PuffState) -> PuffState:
    """Fill the per-slot sigma_y, sigma_z, amplitude, inv_y and inv_z of a state with age tables
    (puff_step leaves them to the sum; a state without tables has them already). Returns state.
    Slot p of the ring holds the puff of age index ((r - p // k) mod A) * k + p % k, r the
    episode's last release step, A the slots' steps."""
    if state.aged is None:
        return state
    k = state.puffs_per_step
    n_ages = state.x.shape[2] // k
    p = np.arange(state.x.shape[2])
    q = ((state.steps[:, None] - 1 - p // k) % n_ages) * k + p % k  # (E, P)
    index = q[:, None, :]
    sigma_y, sigma_z, amplitude, inv_y, inv_z = state.aged
    state.sigma_y = np.take_along_axis(sigma_y, index, axis=2)
    state.sigma_z = np.take_along_axis(sigma_z, index, axis=2)
    amp = np.take_along_axis(amplitude, index, axis=2)
    amp *= state.alive
    state.amplitude = amp
    state.inv_y = np.take_along_axis(inv_y, index, axis=2)
    state.inv_z = np.take_along_axis(inv_z, index, axis=2)
    return state


def _update_factors(state: PuffState) -> None:
    """Per-puff factors of puff_concentration: mass / ((2 pi)^1.5 sy^2 sz) (0 when dead), 1/(2 sy^2), 1/(2 sz^2)."""
    if state.amplitude is None or state.amplitude.shape != state.x.shape:
        state.amplitude, state.inv_y, state.inv_z = (np.empty_like(state.x) for _ in range(3))
    # in place into the three factor arrays, in the same operation order as the plain formulas
    sy2 = np.multiply(state.sigma_y, state.sigma_y, out=state.inv_y)
    amp = np.multiply(sy2, _SQRT_2PI_CUBED, out=state.amplitude)
    amp *= state.sigma_z
    np.divide(state.mass, amp, out=amp)
    amp *= state.alive  # mass and sigmas are finite and >= 0, so dead slots get exactly +0
    np.divide(0.5, sy2, out=state.inv_y)
    sz2 = np.multiply(state.sigma_z, state.sigma_z, out=state.inv_z)
    np.divide(0.5, sz2, out=sz2)


def _block_concentration(state: PuffState, rows: slice, points: np.ndarray) -> np.ndarray:
    n = points.shape[0]

    def flat(a):
        return a[rows].reshape(n, 1, -1)

    amp, inv_y, inv_z, h = flat(state.amplitude), flat(state.inv_y), flat(state.inv_z), flat(state.height)
    # in place on (n, N, S*P) buffers: the per-puff factors were made once in puff_step
    lateral = np.subtract(points[:, :, 0:1], flat(state.x))
    np.square(lateral, out=lateral)
    dy = np.subtract(points[:, :, 1:2], flat(state.y))
    np.square(dy, out=dy)
    lateral += dy
    lateral *= inv_y
    z = points[:, :, 2:3]
    below = np.subtract(z, h, out=dy)
    np.square(below, out=below)
    below *= inv_z
    below += lateral
    np.negative(below, out=below)
    np.exp(below, out=below)
    above = np.add(z, h)
    np.square(above, out=above)
    above *= inv_z
    above += lateral
    np.negative(above, out=above)
    np.exp(above, out=above)
    above += below
    above *= amp
    return above.sum(axis=-1)


def exponent_cutoff(cutoff_sigmas: float | None) -> float:
    """The compiled sums' exponent cutoff for ``cutoff_sigmas`` (None: exp's underflow to 0)."""
    return EXACT_CUTOFF if cutoff_sigmas is None else min(EXACT_CUTOFF, 0.5 * cutoff_sigmas**2)


def compiled_sum(state: PuffState, points: np.ndarray, cutoff: float, out: np.ndarray) -> None:
    """puff_concentration's numba sum into ``out`` (E, N), unchecked: points (E, N, 3) C-contiguous
    float64, ``cutoff`` from exponent_cutoff, numba installed."""
    if state.aged is not None:
        _, _, amp, inv_y, inv_z = state.aged
        ring = (state.steps - 1, state.puffs_per_step, state.x.shape[2] // state.puffs_per_step)
        arrays = (state.x, state.y, state.source_h, state.alive, *ring, amp, inv_y, inv_z)
        aged_point_puff_sum()(points, *arrays, cutoff, out)
    else:
        arrays = (state.x, state.y, state.source_h, state.amplitude, state.inv_y, state.inv_z)
        point_puff_sum()(points, *arrays, cutoff, out)


def puff_concentration(
    state: PuffState, points, threshold: float = 0.0, backend: str = "auto", cutoff_sigmas: float | None = None
) -> np.ndarray:
    """Concentration (g/m^3) at points (E, N, 3) (x, y, z per episode), summed over live puffs,
    ground-reflected; values below ``threshold`` read 0. Returns (E, N).

    ``backend``: "numba" (the compiled loop of physics/puff_kernels.py; needs numba), "numpy", or
    "auto" (numba when installed). They agree to float rounding; each is per-episode exact, so an
    episode reads the same in any batch under either. ``cutoff_sigmas`` k (numba only; None: none
    beyond exp's underflow to 0): skip a puff whose point lies more than k of its sigmas away
    (exponent > k^2 / 2), which lowers a reading by at most 2 exp(-k^2 / 2) x the episode's sum of
    live amplitudes (amplitude = mass / ((2 pi)^1.5 sy^2 sz), the puff's peak).
    """
    points = np.asarray(points, dtype=np.float64)
    E = state.n_episodes
    check(
        points.ndim == 3 and points.shape[0] == E and points.shape[2] == 3,
        f"puff points of shape {points.shape} must be (E={E}, N, 3)",
    )
    check(np.isfinite(points).all(), "puff points must be finite")
    check(_finite(threshold) and threshold >= 0, f"puff threshold {threshold!r} g/m^3 must be a finite number >= 0")
    check(backend in ("auto", "numba", "numpy"), f"puff backend {backend!r} must be 'auto', 'numba' or 'numpy'")
    kernel = point_puff_sum() if backend != "numpy" else None
    if backend == "numba" and kernel is None:
        raise PlumetraceError(
            "puff backend 'numba' needs numba, which is not installed: pip install 'plumetrace[bayes]'"
        )
    check(
        cutoff_sigmas is None or (_finite(cutoff_sigmas) and cutoff_sigmas > 0),
        f"puff cutoff_sigmas {cutoff_sigmas!r} must be a finite number > 0 or None",
    )
    total = np.empty(points.shape[:2])
    if kernel is not None:
        compiled_sum(state, np.ascontiguousarray(points), exponent_cutoff(cutoff_sigmas), total)
        return np.where(total >= threshold, total, 0.0) if threshold > 0 else total
    puff_factors(state)
    # blocks of episodes keep the (block, N, S*P) buffers in cache; every row is computed alone
    block = max(1, CONCENTRATION_BLOCK // max(1, points.shape[1] * state.x[0].size))
    for start in range(0, E, block):
        rows = slice(start, min(E, start + block))
        total[rows] = _block_concentration(state, rows, points[rows])
    return np.where(total >= threshold, total, 0.0) if threshold > 0 else total
