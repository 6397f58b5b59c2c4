"""Nearest-neighbour ordering of independent moves (the moves of one LOS stage or OPT round).

Greedy: each next move is the one whose pick is nearest (L1 in xy) to the previous place, the
lowest index among equals.  The picks sit on the integer grid of columns, so the nearest one
is found by walking the L1 rings (diamonds) around the current point in a bucket grid, and
by a scan of the moves still left once the rings grow wide; both give the exact greedy
answer, so the order equals the O(n²) scan it replaces (tested), in about O(n log n).
"""

from __future__ import annotations

import numpy as np

from pnpcam.voxel.grid import IntArray

#: ring radius beyond which the remaining moves are scanned instead (both exact; measured)
RING_LIMIT = 6

#: up to this many moves the plain O(n²) scan (vectorized) is faster than the buckets
SCAN_MAX = 256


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
    px, py = p[:, 0].astype(np.int64), p[:, 1].astype(np.int64)
    x0, y0 = int(px.min()), int(py.min())
    nx, ny = int(px.max()) - x0 + 1, int(py.max()) - y0 + 1
    # buckets: moves per pick column, lowest index first (a stack popped from the end)
    cell = (px - x0) * ny + (py - y0)
    by_cell = np.argsort(cell, kind="stable")
    buckets: dict[int, list[int]] = {}
    for c, k in zip(cell[by_cell].tolist(), by_cell.tolist(), strict=True):
        buckets.setdefault(c, []).append(k)
    for b in buckets.values():
        b.reverse()
    pxl, pyl = px.tolist(), py.tolist()
    qx, qy = q[:, 0].tolist(), q[:, 1].tolist()
    alive = np.ones(n, dtype=bool)
    live = np.arange(n)  # indices still to order (refreshed lazily)
    removed_since = 0
    ax, ay = (pxl[0], pyl[0]) if start is None else (int(start[0]), int(start[1]))
    for t in range(n):
        k = _ring_search(buckets, ax - x0, ay - y0, nx, ny)
        if k < 0:
            if removed_since > len(live) // 2:
                live = live[alive[live]]
                removed_since = 0
            d = np.abs(px[live] - ax) + np.abs(py[live] - ay)
            d[~alive[live]] = np.iinfo(np.int64).max
            k = int(live[int(np.argmin(d))])
        order[t] = k
        alive[k] = False
        removed_since += 1
        b = buckets[(pxl[k] - x0) * ny + (pyl[k] - y0)]
        b.pop()  # k is its bucket's lowest index: the greedy choice at that column
        ax, ay = qx[k], qy[k]
    return order


def _ring_search(buckets: dict[int, list[int]], x: int, y: int, nx: int, ny: int) -> int:
    """Lowest move index at the smallest L1 distance ≤ RING_LIMIT from ``(x, y)`` (grid
    coordinates; the point may lie outside the grid), or −1 if none is that close."""
    # distance from the point to the grid box: rings below it are empty
    r0 = max(0, -x, x - nx + 1) + max(0, -y, y - ny + 1)
    for r in range(r0, RING_LIMIT + 1):
        best = -1
        for dx in range(-r, r + 1):
            cx = x + dx
            if cx < 0 or cx >= nx:
                continue
            dy = r - abs(dx)
            for cy in (y - dy, y + dy) if dy else (y,):
                if 0 <= cy < ny:
                    b = buckets.get(cx * ny + cy)
                    if b and (best < 0 or b[-1] < best):
                        best = b[-1]
        if best >= 0:
            return best
    return -1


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
