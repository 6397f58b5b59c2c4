"""Nearest-neighbour ordering of independent moves (the moves of one LOS stage or OPT round).

Greedy: each next move is the one whose pick is nearest (L1 in xy) to the previous place, the
lowest index among equals.  The picks sit on the integer grid of columns, so the nearest one
is found by walking the L1 rings (diamonds) around the current point in a bucket grid, and
by a scan of the moves still left once the rings grow wide; both give the exact greedy
answer, so the order equals the O(n²) scan it replaces (tested).  The loop is sequential by
nature: above :data:`SCAN_MAX` moves it runs compiled (:mod:`pnpcam.plan.kernels`, numba),
instead of ~35 µs a step in Python (OPT on starfish -> eiger at 250,000 parts: 7.0 s → 2.2 s).
"""

from __future__ import annotations

import numpy as np

from pnpcam.voxel.grid import IntArray

#: ring radius beyond which the remaining moves are scanned instead (both exact); rings also
#: stop once they would visit more cells than there are moves left
RING_LIMIT = 64

#: up to this many moves the plain O(n²) scan (vectorized, ≤ 30 ms) is used: it needs no numba
#: import (~0.3 s, paid once per process, and a one-time compile of a few seconds)
SCAN_MAX = 2048


def nearest_neighbour_order(p: IntArray, q: IntArray, start: IntArray | None) -> IntArray:
    """Order of the independent moves ``p[n] -> q[n]`` (cells ``int64 (n, ≥2)``): greedily the
    pick nearest (L1 in xy) to the previous place — lowest index on ties — starting from
    ``start`` (or the first move's pick).  ``int64 (n,)``."""
    n = len(p)
    order = np.empty(n, dtype=np.int64)
    if n == 0:
        return order
    if n <= SCAN_MAX:
        return _scan_order(p, q, start)
    from pnpcam.plan.kernels import nn_order  # numba: imported only for stages this large

    ax, ay = (int(p[0, 0]), int(p[0, 1])) if start is None else (int(start[0]), int(start[1]))
    return nn_order(p, q, ax, ay, RING_LIMIT)


def _scan_order(p: IntArray, q: IntArray, start: IntArray | None) -> IntArray:
    """The same greedy order by a full scan per step (O(n²), vectorized)."""
    n = len(p)
    left = np.ones(n, dtype=bool)
    order = np.empty(n, dtype=np.int64)
    at = p[0, :2] if start is None else start[:2]
    big = np.iinfo(np.int64).max
    for t in range(n):
        d = np.abs(p[:, 0] - at[0]) + np.abs(p[:, 1] - at[1])
        d[~left] = big
        k = int(np.argmin(d))
        order[t] = k
        left[k] = False
        at = q[k, :2]
    return order
