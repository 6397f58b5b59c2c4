"""Grid routes round tall columns: the lowest corner path between two columns, pulled taut.

A travel whose straight taut path climbs over something may go round it instead
(:mod:`pnpcam.toolpath.detours`).  The grid route is the lowest one along the grid lines: the
*corner heights* (per grid corner the highest of the four columns round it, kept up to date
along the walk by :class:`CornerMap`) at the lowest level that joins a corner of the start
column to one of the end column, the shortest 4-connected corner path at that level
(:func:`route_corners`), and its turning points pulled taut into few waypoints
(:func:`pull_taut`) while every straight line between them keeps every corner round it at that
level.  Routes and pulls work in corner units (a corner ``(i, j)`` is at
``origin + (i, j) * part_mm``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from pnpcam.machine.profile import MachineProfile
from pnpcam.toolpath.taut import Point, column_of

_CROSS = ndimage.generate_binary_structure(2, 1)  # 4-connected (ndimage.label's default in 2-D)


def _corner_heights(h: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Per grid corner ``(i, j)`` (the corner at the min x, min y of cell ``(i, j)``), the highest
    of the (up to) four columns round it, ``int64 (nx + 1, ny + 1)``: a footprint at most one
    cell wide centred on a corner, or moving between two neighbouring corners, meets only those."""
    nx, ny = h.shape
    pad = np.zeros((nx + 2, ny + 2), dtype=np.int64)
    pad[1:-1, 1:-1] = h
    return np.maximum(np.maximum(pad[:-1, :-1], pad[1:, :-1]), np.maximum(pad[:-1, 1:], pad[1:, 1:]))


class CornerMap:
    """The corner heights (:func:`_corner_heights`) of a walk's live column heights, kept up to
    date one column change at a time, with the connected components of the corners at or below
    each level (``scipy.ndimage.label``) made when first asked for and kept until a change
    reaches that level.  A column changing by one changes the corners round it by at most one,
    so it makes at most one level's components stale: along a walk most are reused.  The same
    holds for the graph of the free corners at a level and for the table of corners above it,
    kept the same way."""

    def __init__(self, h: npt.NDArray[np.int64]) -> None:
        self._padded = np.pad(np.asarray(h, dtype=np.int64), 1)  # a ring of empty columns round the grid
        self.h = self._padded[1:-1, 1:-1]  # ``int64 (nx, ny)`` column heights (cells), live (a view)
        self.r = _corner_heights(self.h)  # ``int64 (nx + 1, ny + 1)`` corner heights (cells)
        self._labels: dict[int, npt.NDArray[np.int32]] = {}
        self._graphs: dict[int, Any] = {}
        self._blocked: dict[int, npt.NDArray[np.bool_]] = {}

    def change(self, i: int, j: int, delta: int) -> None:
        """Column ``(i, j)`` changes by ``delta`` cells (a pick: -1, a place: +1)."""
        self.h[i, j] += delta
        w = self._padded[i : i + 3, j : j + 3].tolist()  # the columns round the four corners (0 off the grid)
        r = self.r
        low = high = None
        for di in (0, 1):
            for dj in (0, 1):
                new = max(w[di][dj], w[di + 1][dj], w[di][dj + 1], w[di + 1][dj + 1])
                old = int(r[i + di, j + dj])
                if new != old:
                    r[i + di, j + dj] = new
                    a, b = min(old, new), max(old, new)
                    low, high = (a, b) if low is None or high is None else (min(low, a), max(high, b))
        if low is not None and high is not None:  # the corners at or below a level change for levels in [low, high)
            for level in range(low, high):
                self._labels.pop(level, None)
                self._graphs.pop(level, None)
                self._blocked.pop(level, None)

    def labels(self, level: int) -> npt.NDArray[np.int32]:
        """Component label of every corner at or below ``level`` (0 for the corners above it)."""
        lab = self._labels.get(level)
        if lab is None:
            lab = ndimage.label(self.r <= level, _CROSS)[0]
            self._labels[level] = lab
        return lab

    def blocked(self, level: int) -> npt.NDArray[np.bool_]:
        """:func:`_round_any` of the corners above ``level``: whether a point with these
        ``floor + ceil`` coordinates has a corner above ``level`` round it."""
        b = self._blocked.get(level)
        if b is None:
            b = _round_any(self.r > level)
            self._blocked[level] = b
        return b

    def graph(self, level: int) -> Any:
        """The 4-connected graph of the corners at or below ``level`` (:func:`_free_graph`)."""
        g = self._graphs.get(level)
        if g is None:
            g = _free_graph(self.r <= level)
            self._graphs[level] = g
        return g


@functools.lru_cache(maxsize=8)
def _grid_steps(cx: int, cy: int) -> npt.NDArray[np.int32]:
    """Per corner of a ``cx × cy`` grid (flat index ``i * cy + j``) its four neighbours' indices in
    ascending order (``i - 1``, ``j - 1``, ``j + 1``, ``i + 1``), flat ``int32 (4 cx cy,)``."""
    k = np.arange(cx * cy, dtype=np.int32)[:, None]
    return (k + np.array([-cy, -1, 1, cy], dtype=np.int32)).ravel()


def _free_graph(free: npt.NDArray[np.bool_]) -> Any:
    """The 4-connected graph of the corners ``free`` (``bool (cx, cy)``) as a CSR matrix over all
    corners (flat index ``i * cy + j``), unit edge lengths, each row's neighbours in ascending
    order; a step into or out of a corner that is not free is no edge."""
    from scipy.sparse import csr_matrix

    cx, cy = free.shape
    n = cx * cy
    step = np.zeros((cx, cy, 4), dtype=bool)  # to i - 1, j - 1, j + 1, i + 1
    step[1:, :, 0] = free[1:] & free[:-1]
    step[:, 1:, 1] = free[:, 1:] & free[:, :-1]
    step[:, :-1, 2] = step[:, 1:, 1]
    step[:-1, :, 3] = step[1:, :, 0]
    per = step.reshape(n, 4).view(np.uint8)
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(per[:, 0] + per[:, 1] + per[:, 2] + per[:, 3], out=indptr[1:])
    to = _grid_steps(cx, cy)[step.ravel()]
    return csr_matrix((np.ones(len(to)), to, indptr), shape=(n, n))


@dataclass(frozen=True)
class CornerRoute:
    """A grid route before it is pulled taut: its points in corner units (the start column's
    centre, the corner path's first corner, its turning points, its last corner, the end
    column's centre) and the :meth:`CornerMap.blocked` table of its level."""

    pts: tuple[tuple[float, float], ...]
    blocked: npt.NDArray[np.bool_]


def route_corners(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point,
                  below_cells: int, corners: CornerMap | None = None) -> CornerRoute | None:
    """The grid route between ``a`` and ``b`` before it is pulled taut: the lowest level of
    corner heights that joins a corner of the start column to one of the end column (bisection
    over the components of :class:`CornerMap`), the shortest 4-connected corner path at that
    level (``scipy.sparse.csgraph.dijkstra``) and its turning points.  None when no route is
    lower than ``below_cells`` (cells)."""
    from scipy.sparse.csgraph import dijkstra

    p = prof.part_mm
    o = prof.grid_origin_mm
    if corners is None:
        corners = CornerMap(h)
    r = corners.r
    cx, cy = r.shape
    sa, sb = column_of(a, o, p), column_of(b, o, p)
    if not (0 <= sa[0] < cx - 1 and 0 <= sa[1] < cy - 1 and 0 <= sb[0] < cx - 1 and 0 <= sb[1] < cy - 1):
        return None  # a corner of an end column is off the grid
    # the four corners of either end column, (di, dj) in (0, 0), (0, 1), (1, 0), (1, 1)
    src = [(sa[0] + di, sa[1] + dj) for di in (0, 1) for dj in (0, 1)]
    dst = [(sb[0] + di, sb[1] + dj) for di in (0, 1) for dj in (0, 1)]
    r_src = r[sa[0] : sa[0] + 2, sa[1] : sa[1] + 2].ravel().tolist()
    r_dst = r[sb[0] : sb[0] + 2, sb[1] : sb[1] + 2].ravel().tolist()
    lo = max(min(r_src), min(r_dst))
    hi = below_cells - 1
    if lo > hi:
        return None

    def joined(level: int) -> bool:
        lab = corners.labels(level)
        s = set(lab[sa[0] : sa[0] + 2, sa[1] : sa[1] + 2].ravel().tolist()) - {0}
        return bool(s & (set(lab[sb[0] : sb[0] + 2, sb[1] : sb[1] + 2].ravel().tolist()) - {0}))

    if not joined(hi):
        return None
    while lo < hi:
        mid = (lo + hi) // 2
        if joined(mid):
            hi = mid
        else:
            lo = mid + 1
    free_src = [c for c, rc in zip(src, r_src, strict=True) if rc <= lo]
    starts = [i * cy + j for i, j in free_src]
    ends = [c for c, rc in zip(dst, r_dst, strict=True) if rc <= lo]
    graph = corners.graph(lo)
    # Dijkstra settles nodes in order of distance, and with unit steps a node's predecessor is
    # fixed when it is first reached, by a node one step nearer: so a search that stops at
    # distance U gives every node within U the distance and predecessor the full search gives.
    # First within a little more than the corner distance (most routes), else in full.
    near = min(abs(i - si) + abs(j - sj) for si, sj in free_src for i, j in ends) if starts and ends else 0
    dist, pred, _ = dijkstra(graph, indices=starts, min_only=True, return_predecessors=True, limit=_search_radius(near))
    goals = [i * cy + j for i, j in ends if np.isfinite(dist[i * cy + j])]
    if not goals:
        dist, pred, _ = dijkstra(graph, indices=starts, min_only=True, return_predecessors=True)
        goals = [i * cy + j for i, j in ends if np.isfinite(dist[i * cy + j])]
    if not goals:
        return None
    node = min(goals, key=lambda g: dist[g])
    path = [node]  # back along the predecessors (element by element: the route is short, the grid is not)
    while (prev := int(pred[node])) >= 0:
        node = prev
        path.append(node)
    path.reverse()
    on = [divmod(k, cy) for k in path]
    # the corner path's turning points: only they can be waypoints of the taut route
    turns = [c for c, before, after in zip(on[1:-1], on[:-2], on[2:], strict=True)
             if (c[0] - before[0], c[1] - before[1]) != (after[0] - c[0], after[1] - c[1])]
    pts = ((sa[0] + 0.5, sa[1] + 0.5), *((float(i), float(j)) for i, j in [on[0], *turns, on[-1]]),
           (sb[0] + 0.5, sb[1] + 0.5))
    return CornerRoute(pts, corners.blocked(lo))


def _search_radius(near: int) -> int:
    """How far (unit steps) the first, bounded route search goes for ends ``near`` steps apart."""
    return near + near // 4 + 6


#: most samples (first round) plus blocked-table cells :func:`pull_taut` holds for one batch
#: of routes (~40 bytes a sample): routes are taken in batches under it
PULL_BATCH = 1 << 23


def pull_taut(routes: list[CornerRoute], prof: MachineProfile) -> list[tuple[tuple[float, float], ...]]:
    """Each route's waypoints (work mm): from each of its points on, the farthest later one the
    straight line reaches with every corner round it at the route's level (sampled every half
    corner spacing), until the end.  Routes are pulled in batches (each route's waypoints are
    its own, so batches give the same waypoints) whose first round's samples and blocked tables
    stay under :data:`PULL_BATCH` (13,000 moves over a 96 × 91 grid: 0.9 GB in one batch)."""
    out: list[tuple[tuple[float, float], ...]] = []
    start, size = 0, 0
    seen: set[int] = set()
    for k, r in enumerate(routes):
        x0, y0 = r.pts[0]
        samples = int(sum(2 * (abs(x - x0) + abs(y - y0)) + 2 for x, y in r.pts[1:]))  # its first round
        if size + samples + (0 if id(r.blocked) in seen else r.blocked.size) > PULL_BATCH and k > start:
            out += _pull_batch(routes[start:k], prof)
            start, size = k, 0
            seen.clear()
        size += samples + (0 if id(r.blocked) in seen else r.blocked.size)
        seen.add(id(r.blocked))
    if start < len(routes):
        out += _pull_batch(routes[start:], prof)
    return out


def _pull_batch(routes: list[CornerRoute], prof: MachineProfile) -> list[tuple[tuple[float, float], ...]]:
    """:func:`pull_taut` of one batch: all its routes step together; each round tests, for every
    route not yet at its end, the lines from its current point to all later ones at once."""
    if not routes:
        return []
    sizes = np.asarray([len(r.pts) for r in routes], dtype=np.intp)
    q = np.asarray([pt for r in routes for pt in r.pts], dtype=np.float64)
    first = np.cumsum(sizes) - sizes
    tables: dict[int, int] = {}
    for r in routes:
        tables.setdefault(id(r.blocked), len(tables))
    uniq = {id(r.blocked): r.blocked for r in routes}
    flat = np.concatenate([uniq[k].ravel() for k in tables])
    w, hgt = routes[0].blocked.shape
    base = np.asarray([tables[id(r.blocked)] for r in routes], dtype=np.intp) * (w * hgt)
    at = np.zeros(len(routes), dtype=np.intp)  # each route's current point
    vias: list[list[int]] = [[] for _ in routes]
    live = np.nonzero(sizes > 1)[0]
    while len(live):
        k, m = at[live], sizes[live]
        c = m - 1 - k  # the later points of each live route
        owner = np.repeat(np.arange(len(live)), c)
        later = k[owner] + 1 + (np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c))  # j > k
        kk = first[live][owner] + k[owner]
        jv = first[live][owner] + later
        d = q[jv] - q[kk]
        n = (2 * np.abs(d).sum(axis=1)).astype(np.intp) + 2
        seg = np.repeat(np.arange(len(kk)), n)
        t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n - 1, n)
        f = q[kk[seg]] + t[:, None] * d[seg]
        # the corners round a sample: floor and ceil of each coordinate, one corner where it is
        # whole; on the doubled grid (code floor + ceil) one lookup answers for all of them
        code = (np.floor(f) + np.ceil(f)).astype(np.intp)
        bad = flat[base[live][owner][seg] + code[:, 0] * hgt + code[:, 1]]
        sees = np.bincount(seg, weights=bad, minlength=len(kk)) == 0
        # the farthest later point each live route sees (at least the next)
        far = np.full(len(live), -1, dtype=np.intp)
        np.maximum.at(far, owner[sees], later[sees])
        nxt = np.where(far >= 0, far, k + 1)
        for ri, j, mr in zip(live.tolist(), nxt.tolist(), m.tolist(), strict=True):
            if j < mr - 1:
                vias[ri].append(j)
        at[live] = nxt
        live = live[nxt < m - 1]
    p, o = prof.part_mm, prof.grid_origin_mm
    return [tuple((o[0] + route.pts[j][0] * p, o[1] + route.pts[j][1] * p) for j in via)
            for route, via in zip(routes, vias, strict=True)]


def _round_any(blocked: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """``bool (2 cx - 1, 2 cy - 1)``: at ``(2i, 2j)`` whether corner ``(i, j)`` is blocked, at an odd
    index whether either corner beside it (or any of the four round it, both odd) is: the
    answer for a point whose coordinates have that ``floor + ceil``."""
    cx, cy = blocked.shape
    out = np.zeros((2 * cx - 1, 2 * cy - 1), dtype=bool)
    out[::2, ::2] = blocked
    out[1::2, ::2] = blocked[:-1] | blocked[1:]
    out[:, 1::2] = out[:, :-1:2] | out[:, 2::2]
    return out
