"""The compiled point-puff sum of puff_concentration (numba, the optional [bayes] extra).

``point_puff_sum()`` is the compiled function, or None when numba is not installed (puff_concentration
then takes its NumPy path); numba is imported at the first call, not with the physics layer. The two
agree to float rounding, not bit for bit: this loop sums puffs in slot order and calls the scalar
exp, NumPy sums pairwise with its SIMD exp (tests/physics/test_puffs.py states the tolerance).
"""

from __future__ import annotations

import functools
import math

EXACT_CUTOFF = 745.2
"""exp(-t) rounds to exactly 0.0 in float64 for t > 745.14: skipping such terms changes nothing."""


def _point_puff_sum(points, x, y, height, amp, inv_y, inv_z, cutoff, out):
    """out[e, n]: sum over sources s and slots p of amp * (exp(-(lat + below)) + exp(-(lat + above))),
    the ground-reflected Gaussian puff at point n of episode e. Slot arrays are (E, S, P), height
    (E, S), points (E, N, 3). Dead slots (amp 0) are skipped, and so is each of a slot's two terms
    whose exponent exceeds ``cutoff``: a slot loses less than 2 amp exp(-cutoff) (nothing at all
    past EXACT_CUTOFF, where exp rounds to 0)."""
    for e in range(out.shape[0]):
        for n in range(out.shape[1]):
            px, py, pz = points[e, n, 0], points[e, n, 1], points[e, n, 2]
            total = 0.0
            for s in range(x.shape[1]):
                below, above = pz - height[e, s], pz + height[e, s]
                below2, above2 = below * below, above * above
                for p in range(x.shape[2]):
                    a = amp[e, s, p]
                    if a == 0.0:
                        continue
                    dx = px - x[e, s, p]
                    dy = py - y[e, s, p]
                    lateral = (dx * dx + dy * dy) * inv_y[e, s, p]
                    if lateral > cutoff:  # both exponents are at least the lateral one
                        continue
                    iz = inv_z[e, s, p]
                    low = below2 * iz + lateral
                    high = above2 * iz + lateral
                    # a term past the cutoff is skipped alone: past EXACT_CUTOFF its exp is 0.0 anyway
                    t = math.exp(-low) if low <= cutoff else 0.0
                    if high <= cutoff:
                        t += math.exp(-high)
                    total += a * t
            out[e, n] = total


def _advect(x, y, age, travel, alive, vx, vy, speed, dt, lifetime, source_x, source_y, cull2, dying):
    """puff_step's advection, ageing and culling in one pass over (E, S, P), with the NumPy path's
    operations in its order (so the same floats): every slot moves by (vx dt, vy dt) and ages by dt;
    a live one dies past ``lifetime`` or ``cull2`` (squared metres; inf: never) from its source.
    Writes ``dying`` and clears ``alive`` there; returns whether any died."""
    any_dying = False
    for e in range(x.shape[0]):
        for s in range(x.shape[1]):
            step_x, step_y, step_d = vx[e, s] * dt, vy[e, s] * dt, speed[e, s] * dt
            for p in range(x.shape[2]):
                xp = x[e, s, p] + step_x
                yp = y[e, s, p] + step_y
                x[e, s, p] = xp
                y[e, s, p] = yp
                a = age[e, s, p] + dt
                age[e, s, p] = a
                travel[e, s, p] += step_d
                ox = xp - source_x[e, s]
                oy = yp - source_y[e, s]
                d = alive[e, s, p] and (a > lifetime or ox * ox + oy * oy > cull2)
                dying[e, s, p] = d
                if d:
                    alive[e, s, p] = False
                    any_dying = True
    return any_dying


def _factors(sigma_y, sigma_z, mass, alive, c, amplitude, inv_y, inv_z):
    """puff_concentration's per-puff factors, as _update_factors (same operations, same order; c is
    its (2 pi)^1.5)."""
    for e in range(mass.shape[0]):
        for s in range(mass.shape[1]):
            for p in range(mass.shape[2]):
                sy, sz = sigma_y[e, s, p], sigma_z[e, s, p]
                sy2 = sy * sy
                amplitude[e, s, p] = mass[e, s, p] / (sy2 * c * sz) if alive[e, s, p] else 0.0
                inv_y[e, s, p] = 0.5 / sy2
                inv_z[e, s, p] = 0.5 / (sz * sz)


def _aged_point_puff_sum(points, x, y, height, alive, last, k, n_ages, amp, inv_y, inv_z, cutoff, out):
    """_point_puff_sum for a state with age tables (steady speed): amp, inv_y and inv_z are (E, S, P)
    in age order, and slot p = b k + j of the ring holds age index ((last[e] - b) mod n_ages) k + j,
    ``last`` the episodes' last release steps. Dead slots are skipped."""
    for e in range(out.shape[0]):
        r = last[e] % n_ages
        for n in range(out.shape[1]):
            px, py, pz = points[e, n, 0], points[e, n, 1], points[e, n, 2]
            total = 0.0
            for s in range(x.shape[1]):
                below, above = pz - height[e, s], pz + height[e, s]
                below2, above2 = below * below, above * above
                for b in range(n_ages):  # the ring's blocks: no integer division per slot
                    i = r - b if r >= b else r - b + n_ages
                    for j in range(k):
                        p = b * k + j
                        if not alive[e, s, p]:
                            continue
                        dx = px - x[e, s, p]
                        dy = py - y[e, s, p]
                        q = i * k + j
                        lateral = (dx * dx + dy * dy) * inv_y[e, s, q]
                        if lateral > cutoff:
                            continue
                        iz = inv_z[e, s, q]
                        low = below2 * iz + lateral
                        high = above2 * iz + lateral
                        t = math.exp(-low) if low <= cutoff else 0.0
                        if high <= cutoff:
                            t += math.exp(-high)
                        total += amp[e, s, q] * t
            out[e, n] = total


@functools.cache
def step_kernels():
    """The compiled (``_advect``, ``_factors``), or None without numba."""
    try:
        import numba
    except ImportError:
        return None
    jit = numba.njit(cache=True, nogil=True)
    return jit(_advect), jit(_factors)


@functools.cache
def point_puff_sum():
    """The compiled ``_point_puff_sum``, or None without numba (the core install)."""
    try:
        import numba
    except ImportError:
        return None
    return numba.njit(cache=True, nogil=True)(_point_puff_sum)


@functools.cache
def aged_point_puff_sum():
    """The compiled ``_aged_point_puff_sum``, or None without numba."""
    try:
        import numba
    except ImportError:
        return None
    return numba.njit(cache=True, nogil=True)(_aged_point_puff_sum)
