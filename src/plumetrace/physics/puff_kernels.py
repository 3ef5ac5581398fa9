"""The compiled loops of the puff model (numba, the optional [bayes] extra; numba is imported at
the first call, not with the physics layer, and each factory returns None without it).

``fused_step_kernel()``: puff_step in one pass, the NumPy path's operations in its order, so the
same state bit for bit (its culled-grams sum is NumPy's pairwise sum). ``point_puff_sum()`` and
``aged_point_puff_sum()``: the concentration at points, agreeing with the NumPy path to float
rounding, not bit for bit: they sum puffs in slot order and call the scalar exp, NumPy sums
pairwise with its SIMD exp (tests/physics/test_puffs.py states the tolerance).
"""

from __future__ import annotations

import functools
import math

import numpy as np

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


def _block_sum(a, lo, n):
    """NumPy's pairwise sum of a[lo:lo + n] for n <= 128: 8 partial sums, then the rest in order."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    end = n - n % 8
    while i < end:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


def _pairwise_sum(a, n):
    """NumPy's pairwise sum of a[:n] (its reduction of a contiguous axis: blocks of up to 128 as
    _block_sum, halved at a multiple of 8 above), float for float; no recursion (numba's cache
    cannot link a recursive kernel), an explicit stack of (start, length) instead, -1 = add."""
    if n <= 128:
        return _block_sum(a, 0, n)
    starts = np.empty(128, dtype=np.int64)
    lengths = np.empty(128, dtype=np.int64)
    values = np.empty(128)
    top, depth = 0, 0
    starts[0], lengths[0] = 0, n
    while top >= 0:
        lo, m = starts[top], lengths[top]
        top -= 1
        if m < 0:  # both halves are on the value stack: add them
            depth -= 1
            values[depth - 1] = values[depth - 1] + values[depth]
        elif m <= 128:
            values[depth] = _block_sum(a, lo, m)
            depth += 1
        else:
            half = m // 2
            half -= half % 8
            starts[top + 1], lengths[top + 1] = 0, -1
            starts[top + 2], lengths[top + 2] = lo + half, m - half
            starts[top + 3], lengths[top + 3] = lo, half
            top += 3
    return values[0]


def _step(
    x, y, age, travel, mass, alive, cos, sin, factor, heading_cos, heading_sin, source_u, dt, lifetime,
    source_x, source_y, cull2, culled, steps, age_slots, release_ages, source_q, release_mass, released,
    noise, direction, log_speed, a, da, b, db,
):  # fmt: skip
    """puff_step in one pass over the episodes, with the NumPy path's operations in its order per
    row: the wind at each source (PuffState.wind_velocity, from NumPy's cos and sin of the heading's
    deviation and its speed factor; np.hypot is libm's hypot, as math.hypot here), advect, age and
    cull every slot (a live one dies past ``lifetime`` or ``cull2`` squared metres from its
    source; inf: never), add the culled grams (NumPy's pairwise sum over the slots),
    release into the episode's next block of the ring, count the released grams, then the wind's
    OU update from the episode's noise block (redrawn by the caller when due) and the step count."""
    S, P = x.shape[1], x.shape[2]
    k = release_ages.shape[0]
    n_block = noise.shape[1]
    buffer = np.zeros(P)
    for e in range(x.shape[0]):
        head = (steps[e] % age_slots) * k
        wind_cos = heading_cos[e] * cos[e] - heading_sin[e] * sin[e]
        wind_sin = heading_sin[e] * cos[e] + heading_cos[e] * sin[e]
        for s in range(S):
            u = source_u[e, s] * factor[e]
            vx, vy = u * wind_cos, u * wind_sin
            speed = math.hypot(vx, vy)
            step_x, step_y, step_d = vx * dt, vy * dt, speed * dt
            sx, sy = source_x[e, s], source_y[e, s]
            row_died = False
            for p in range(P):
                xp = x[e, s, p] + step_x
                yp = y[e, s, p] + step_y
                x[e, s, p] = xp
                y[e, s, p] = yp
                t = age[e, s, p] + dt
                age[e, s, p] = t
                travel[e, s, p] += step_d
                ox = xp - sx
                oy = yp - sy
                if alive[e, s, p] and (t > lifetime or ox * ox + oy * oy > cull2):
                    alive[e, s, p] = False
                    buffer[p] = mass[e, s, p]
                    row_died = True
                else:
                    buffer[p] = 0.0
            if row_died:  # a row with no deaths would add +0.0: unchanged
                culled[e, s] += _pairwise_sum(buffer, P)
            m = source_q[e, s] * release_mass
            for j in range(k):
                r = release_ages[j]
                x[e, s, head + j] = sx + vx * r
                y[e, s, head + j] = sy + vy * r
                age[e, s, head + j] = r
                travel[e, s, head + j] = speed * r
                mass[e, s, head + j] = m
                alive[e, s, head + j] = True
            released[e, s] += m * k
        i = (steps[e] % n_block + 1) % n_block
        direction[e] = a * direction[e] + da * noise[e, i, 0]
        log_speed[e] = b * log_speed[e] + db * noise[e, i, 1]
        steps[e] += 1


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
    ``last`` the episodes' last release steps. Dead slots are skipped. Each live puff is loaded
    once for all of an episode's points; every point still adds its terms in slot order, so its
    sum is the one a loop over points outside would make."""
    E, N = out.shape
    px, py, below2, above2, total = np.empty(N), np.empty(N), np.empty(N), np.empty(N), np.empty(N)
    for e in range(E):
        r = last[e] % n_ages
        for n in range(N):
            px[n], py[n] = points[e, n, 0], points[e, n, 1]
            total[n] = 0.0
        for s in range(x.shape[1]):
            for n in range(N):
                pz = points[e, n, 2]
                below, above = pz - height[e, s], pz + height[e, s]
                below2[n], above2[n] = below * below, above * above
            for b in range(n_ages):  # the ring's blocks: no integer division per slot
                i = r - b if r >= b else r - b + n_ages
                for j in range(k):
                    p = b * k + j
                    if not alive[e, s, p]:
                        continue
                    xp, yp = x[e, s, p], y[e, s, p]
                    q = i * k + j
                    iy, iz = inv_y[e, s, q], inv_z[e, s, q]
                    for n in range(N):
                        dx = px[n] - xp
                        dy = py[n] - yp
                        lateral = (dx * dx + dy * dy) * iy
                        if lateral > cutoff:
                            continue
                        low = below2[n] * iz + lateral
                        if low > cutoff:  # so is high: the term adds amp x 0.0, which changes no sum
                            continue
                        high = above2[n] * iz + lateral
                        t = math.exp(-low)
                        if high <= cutoff:
                            t += math.exp(-high)
                        total[n] += amp[e, s, q] * t
        for n in range(N):
            out[e, n] = total[n]


@functools.cache
def factor_kernel():
    """The compiled ``_factors``, or None without numba."""
    try:
        import numba
    except ImportError:
        return None
    return numba.njit(cache=True, nogil=True)(_factors)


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


@functools.cache
def fused_step_kernel():
    """The compiled ``_step``: puff_step's advection, culling, release and wind update in one
    pass; None without numba. The helpers it calls are bound to their compiled versions first
    (numba resolves a kernel's globals when it compiles it)."""
    try:
        import numba
    except ImportError:
        return None
    global _block_sum, _pairwise_sum
    jit = numba.njit(cache=True, nogil=True)
    _block_sum = jit(_block_sum)
    _pairwise_sum = jit(_pairwise_sum)
    return jit(_step)
