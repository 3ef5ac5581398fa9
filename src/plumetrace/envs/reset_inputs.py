"""Checks of the episode settings a caller gives :meth:`plumetrace.envs.core.PlumeCore.reset_where`.

Each function takes the raw value for ``n`` new episodes, checks it, and returns it broadcast to
the batch with the dtype the core stores; the core draws whatever is not given.
"""

from __future__ import annotations

import numpy as np

from plumetrace.errors import check


def given_map_index(map_index, n: int, n_maps: int) -> np.ndarray:
    """(n,) int64 map indices into the core's ``n_maps`` maps, from one integer or n."""
    raw = np.asarray(map_index)
    check(
        raw.dtype.kind in "iu" and raw.shape in ((), (1,), (n,)),
        f"map_index {raw.tolist()!r} must be an integer or {n} integers",
    )
    map_index = np.broadcast_to(raw.astype(np.int64), (n,))
    check(
        bool(np.all((map_index >= 0) & (map_index < n_maps))),
        f"map_index {map_index.tolist()!r} must index the core's {n_maps} maps",
    )
    return map_index


def given_starts(starts, n: int, n_agents: int, grid_shape: np.ndarray) -> np.ndarray:
    """(n, n_agents, 3) int64 start cells on the grid, from one swarm's cells or n of them."""
    raw = np.asarray(starts)
    check(
        raw.shape in ((n_agents, 3), (n, n_agents, 3)),
        f"start cells of shape {raw.shape} must be ({n_agents}, 3) or ({n}, {n_agents}, 3)",
    )
    check(raw.dtype.kind in "iu", f"start cells {raw.tolist()!r} must be integers")
    starts = np.broadcast_to(raw.astype(np.int64), (n, n_agents, 3))
    check(
        bool(np.all((starts >= 0) & (starts < grid_shape))),
        f"start cells must lie on the grid {tuple(int(g) for g in grid_shape)}",
    )
    return starts


def given_noise_k(noise_k, n: int) -> np.ndarray:
    """(n,) float64 relative noise levels (finite, >= 0), from one number or n."""
    raw = np.asarray(noise_k)
    check(
        raw.dtype.kind in "iuf" and raw.shape in ((), (1,), (n,)),
        f"noise_k {raw.tolist()!r} must be a number or {n} numbers",
    )
    check(bool(np.all(np.isfinite(raw) & (raw >= 0))), f"noise_k {raw.tolist()!r} must be finite and >= 0")
    return np.broadcast_to(raw.astype(np.float64), (n,))


def given_fail_steps(fail_steps, n: int, n_agents: int) -> np.ndarray:
    """(n, n_agents) int64 failure steps (0 = never), from one swarm's steps or n of them."""
    raw = np.asarray(fail_steps)
    check(
        raw.dtype.kind in "iu" and raw.shape in ((n_agents,), (n, n_agents)) and bool(np.all(raw >= 0)),
        f"fail_steps of shape {raw.shape} must be ({n_agents},) or ({n}, {n_agents}) integers >= 0 (0 = never)",
    )
    return np.broadcast_to(raw.astype(np.int64), (n, n_agents))
