"""Overlapped 3-D motion over the live height map (``motion.clearance_mode = "overlap"``).

Each travel — empty from the last place to the next pick, carrying from the pick to the place —
runs from the approach point above one column to the approach point above another.  Seen in
the vertical plane through both, every column the moving body passes over is a rectangle from
the floor to its *requirement* (its top, plus the carried part's height, plus
``clearance_margin_mm``; the start and end columns without margin, the approach is vertical
there).  The path is the shortest one from start to end that stays above all of them: the
upper convex hull of the start, the end and the rectangles' top corners (a taut string over a
height map never bends upward, and a concave path above every corner is above every
rectangle).  So the head leaves a column vertically only as far as its neighbours require,
climbs and travels together, and starts descending as soon as the remaining columns allow.

The body's footprint is grown by ``side_margin_mm`` on every side, so a part just lifted
clears its neighbours' height before it moves sideways.  No requirement exceeds
``clearance_mm`` (which :func:`~pnpcam.toolpath.generate.check_fits` keeps above the tallest
stack plus a part), so the path never leaves the machine.  The verifier checks every segment
with its exact sweep.
"""

from __future__ import annotations

import bisect
import functools
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from pnpcam.geometry import slabs
from pnpcam.machine.profile import MachineProfile

Point = tuple[float, float, float]
_CROSS = ndimage.generate_binary_structure(2, 1)  # 4-connected (ndimage.label's default in 2-D)


def upper_hull(s: npt.NDArray[np.float64], z: npt.NDArray[np.float64]) -> list[tuple[float, float]]:
    """Upper convex hull of points ``(s, z)``, left to right (monotone chain)."""
    order = np.lexsort((z, s))
    zs = z[order]
    # a point with a point at least as high on each side lies under the chord between them: only
    # the running maxima from the left and from the right can be hull vertices
    left = np.maximum.accumulate(zs)
    right = np.maximum.accumulate(zs[::-1])[::-1]
    keep = np.ones(len(zs), dtype=bool)
    keep[1:-1] = (zs[1:-1] > left[:-2]) | (zs[1:-1] > right[2:])
    kept = order[keep]
    return _chain(s[kept].tolist(), z[kept].tolist())


def travel_path(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                via: tuple[tuple[float, float], ...] = (), lift_mm: float = 0.0) -> list[Point]:
    """Tip points after ``a`` up to ``b`` (tool-tip work mm): the taut path over the columns.

    ``h``: ``int64 (nx, ny)`` column heights (cells) at this moment; ``a``, ``b``: tip at the
    approach points above the start and end columns; ``via``: horizontal waypoints ``(x, y)``
    mm the path turns at (a detour around tall columns, :func:`travel_candidates`).  Seen along
    the horizontal polyline ``a, *via, b`` unrolled (``s`` = horizontal distance along it), the
    path is the taut string over every column the footprint meets; it gets a vertex at every
    waypoint.  ``lift_mm``: the body rises at least this far above ``a`` before its footprint
    leaves the start column (``motion.lift = "path"``: ``a`` is the contact point on the part's
    top face and the lift is the start of the path).
    """
    return travel_paths(h, prof, a, b, carrying, [via], lift_mm)[0]


def travel_paths(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                 vias: list[tuple[tuple[float, float], ...]], lift_mm: float = 0.0) -> list[list[Point]]:
    """:func:`travel_path` along each of the horizontal polylines ``a, *via, b`` of ``vias`` at once
    (one path per ``via``; :func:`taut_paths` over the heights ``h``)."""
    return taut_paths(prof, h.shape, [TautJob(a, b, carrying, via, lift_mm, 0) for via in vias],
                      lambda _, ii, jj: h[ii, jj])


class TautJob(NamedTuple):
    """One taut path to make: from ``a`` to ``b`` along the polyline ``a, *via, b``, carrying or
    not, with ``lift_mm`` (:func:`travel_path`), over the heights of moment ``key`` (a travel's
    index, passed to the height lookup).  A named tuple: a build makes ~15,000 of them."""

    a: Point
    b: Point
    carrying: bool
    via: tuple[tuple[float, float], ...]
    lift_mm: float
    key: int


HeightLookup = Callable[[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.intp]], npt.NDArray[np.int64]]
"""``(key, i, j) -> heights``: column heights (cells) of columns ``(i, j)`` at moment ``key``,
all ``(n,)`` arrays."""


#: most (leg, column) pairs of the legs' bounding blocks laid out at once by :func:`taut_paths`
#: (~120 bytes each while a batch is made): jobs are taken in batches under it
TAUT_BATCH_CELLS = 1 << 21


def taut_paths(prof: MachineProfile, shape: tuple[int, ...], jobs: list[TautJob], heights: HeightLookup) -> list[list[Point]]:
    """:func:`travel_path` of every job, over a grid of ``shape`` columns, in batches of jobs whose
    legs' bounding blocks hold at most :data:`TAUT_BATCH_CELLS` columns together (one job
    alone may hold more): the same paths as one batch (each path is made from its own legs),
    in memory bounded on large jobs (13,000 moves over a 96 × 91 grid: 3 GB in one batch)."""
    p = prof.part_mm
    grow = 2 * (max(p / 2, prof.tool_footprint_mm / 2) + prof.side_margin_mm) / p + 2  # a block's margin, in columns
    out: list[list[Point]] = []
    start, cells = 0, 0.0
    for k, job in enumerate(jobs):
        xy = [(job.a[0], job.a[1]), *job.via, (job.b[0], job.b[1])]
        est = sum((abs(v[0] - u[0]) / p + grow) * (abs(v[1] - u[1]) / p + grow) for u, v in itertools.pairwise(xy))
        if cells + est > TAUT_BATCH_CELLS and k > start:
            out += _taut_batch(prof, shape, jobs[start:k], heights)
            start, cells = k, 0.0
        cells += est
    if start < len(jobs):
        out += _taut_batch(prof, shape, jobs[start:], heights)
    return out


def _taut_batch(prof: MachineProfile, shape: tuple[int, ...], jobs: list[TautJob], heights: HeightLookup) -> list[list[Point]]:
    """:func:`travel_path` of every job of one batch at once: the columns every leg of every
    job's footprint meets are found in one slab clip over the legs' bounding blocks and their
    heights in one lookup, then each path is the upper hull of its own."""
    p = prof.part_mm
    o = prof.grid_origin_mm
    zc = prof.clearance_mm
    nx, ny = shape[0], shape[1]
    n = len(jobs)
    # every leg of every polyline, job by job: its ends, its length, where it starts along its
    # polyline (summed leg by leg, as a running sum per job would) and its block of columns
    xys = [[(job.a[0], job.a[1]), *job.via, (job.b[0], job.b[1])] for job in jobs]
    nl = np.fromiter((len(job.via) + 1 for job in jobs), dtype=np.intp, count=n)
    pts = np.asarray([q for xy in xys for q in xy], dtype=np.float64).reshape(-1, 2)
    leg_first = np.cumsum(nl) - nl
    job_of = np.repeat(np.arange(n, dtype=np.intp), nl)
    pos = np.arange(len(job_of), dtype=np.intp) - leg_first[job_of]
    iu = (leg_first + np.arange(n, dtype=np.intp))[job_of] + pos  # each leg's first point in pts
    u, v = pts[iu], pts[iu + 1]
    d = v - u
    seg = np.asarray([math.hypot(dx, dy) for dx, dy in d.tolist()], dtype=np.float64).reshape(-1)
    s0 = np.zeros(len(seg))
    for k in range(1, int(nl.max(initial=1))):  # the legs k-th in their job, all at once
        at = np.nonzero(pos == k)[0]
        s0[at] = s0[at - 1] + seg[at - 1]
    last = leg_first + nl - 1
    length = s0[last] + seg[last]
    lengths = length.tolist()
    s0_list = s0.tolist()
    bends_of = [s0_list[f + 1 : f + k] for f, k in zip(leg_first.tolist(), nl.tolist(), strict=True)]
    carrying = np.fromiter((job.carrying for job in jobs), dtype=bool, count=n)
    half = np.where(carrying, p / 2 + prof.side_margin_mm, prof.tool_footprint_mm / 2 + prof.side_margin_mm)[job_of]
    lo, hi = np.minimum(u, v), np.maximum(u, v)
    i0 = np.maximum(0, np.floor((lo[:, 0] - half - o[0]) / p)).astype(np.intp)
    i1 = np.minimum(nx - 1, np.floor((hi[:, 0] + half - o[0]) / p)).astype(np.intp)
    j0 = np.maximum(0, np.floor((lo[:, 1] - half - o[1]) / p)).astype(np.intp)
    j1 = np.minimum(ny - 1, np.floor((hi[:, 1] + half - o[1]) / p)).astype(np.intp)
    on = (i1 >= i0) & (j1 >= j0)
    legs = np.column_stack([job_of, u, v, s0, seg, half])[on]  # (job, ax, ay, bx, by, s0, length, half)
    blocks = np.column_stack([i0, i1, j0, j1])[on]
    ii, jj, s_in, s_out, cand = _leg_columns(legs, blocks, o, p)
    below = np.where(carrying, p, 0.0)[cand]
    keys = np.fromiter((job.key for job in jobs), dtype=np.intp, count=n)[cand]
    req = (o[2] + heights(keys, ii, jj) * p + below).astype(np.float64, copy=False)
    ab = np.asarray([(job.a[0], job.a[1], job.b[0], job.b[1]) for job in jobs], dtype=np.float64).reshape(-1, 4)
    ends = np.floor((ab - np.array([o[0], o[1], o[0], o[1]])) / p).astype(np.intp)[cand]  # the columns of a and b (_column_of)
    at_start = (ii == ends[:, 0]) & (jj == ends[:, 1])
    own = at_start | ((ii == ends[:, 2]) & (jj == ends[:, 3]))
    req = np.minimum(np.where(own, req, req + prof.clearance_margin_mm), zc)
    return _taut_all(jobs, xys, bends_of, lengths, cand, s_in, s_out, req, at_start)


def _leg_columns(lg: npt.NDArray[np.float64], bl: npt.NDArray[np.intp], o: tuple[float, float, float], p: float
                 ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.intp]]:
    """Every column each leg's footprint meets, for all legs at once: legs ``lg`` ``float64 (L, 8)``
    (job, ax, ay, bx, by, s0, length, half-width of the footprint), their blocks of columns ``bl``
    ``intp (L, 4)`` (i0, i1, j0, j1, inclusive); returns
    ``(i, j, s_in, s_out, cand)``, the horizontal distance along the leg's polyline at which the
    footprint enters and leaves the column's square (open overlap) and the leg's candidate; in
    leg order, then by ``i``, then by ``j``.

    The slab clip is separable: where a leg is inside the slab of grid row ``i`` depends on ``i``
    only, where it is inside the slab of column ``j`` on ``j`` only, so both are clipped once per
    row and once per column of the leg's block (:func:`~pnpcam.geometry.slabs`, the arithmetic
    of :func:`~pnpcam.geometry.clip_to_columns` element for element) and a column's interval is
    the intersection of its row's and its column's."""
    if not len(lg):
        e = np.zeros(0, dtype=np.intp)
        return e, e, np.zeros(0), np.zeros(0), e
    ni, nj = bl[:, 1] - bl[:, 0] + 1, bl[:, 3] - bl[:, 2] + 1
    x0, x1 = _slab_runs(lg[:, 1], lg[:, 3], bl[:, 0], ni, o[0], p, lg[:, 7])  # per row of each block
    y0, y1 = _slab_runs(lg[:, 2], lg[:, 4], bl[:, 2], nj, o[1], p, lg[:, 7])  # per column
    # the block's (row, column) pairs, row-major: row r of the rows, column c of the columns
    row_leg = np.repeat(np.arange(len(lg)), ni)
    per_row = nj[row_leg]
    row = np.repeat(np.arange(len(row_leg)), per_row)
    col_first = np.cumsum(nj) - nj  # each leg's first entry in the columns
    row_first = np.cumsum(per_row) - per_row  # each row's first entry in the pairs
    col = np.arange(len(row)) + np.repeat(col_first[row_leg] - row_first, per_row)
    t0 = np.maximum(x0[row], y0[col])
    t1 = np.minimum(x1[row], y1[col])
    leg = row_leg[row]
    length = lg[leg, 6]
    k = np.nonzero(np.where(length > 0, t0 < t1, t0 <= t1))[0]
    row, col, leg, ln = row[k], col[k], leg[k], length[k]
    ii = bl[leg, 0] + (row - (np.cumsum(ni) - ni)[leg])
    jj = bl[leg, 2] + (col - col_first[leg])
    s0 = lg[leg, 5]
    return ii, jj, t0[k] * ln + s0, t1[k] * ln + s0, lg[leg, 0].astype(np.intp)


def _slab_runs(s: npt.NDArray[np.float64], e: npt.NDArray[np.float64], first: npt.NDArray[np.intp],
               count: npt.NDArray[np.intp], origin: float, p: float, grow: npt.NDArray[np.float64]
               ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Per leg ``k`` and each of its ``count[k]`` slabs ``first[k], first[k] + 1, ...`` along one
    axis (leg from ``s[k]`` to ``e[k]`` on it, slabs ``origin + [idx, idx + 1] * p`` grown by
    ``grow[k]``): the parameters ``(t0, t1)`` of the open overlap, clipped to [0, 1], leg-major
    (:func:`~pnpcam.geometry.slabs`; ``t0 = 1, t1 = 0`` when the leg
    is parallel to the slab and outside it)."""
    leg = np.repeat(np.arange(len(count)), count)
    idx = first[leg] + (np.arange(len(leg)) - np.repeat(np.cumsum(count) - count, count))
    a, d, g = s[leg], (e - s)[leg], grow[leg]
    lo = origin + idx * p - g
    return slabs(a, d, lo, lo + p + 2 * g)


def _taut_all(jobs: list[TautJob], xys: list[list[tuple[float, float]]], bends_of: list[list[float]],
              lengths: list[float], cand: npt.NDArray[np.intp], s_in: npt.NDArray[np.float64],
              s_out: npt.NDArray[np.float64], req: npt.NDArray[np.float64],
              at_start: npt.NDArray[np.bool_]) -> list[list[Point]]:
    """The taut path of every job (``jobs[c]`` along the polyline ``xys[c]``, unrolled
    ``lengths[c]`` mm, waypoints at ``bends_of[c]``) over its columns: column ``k`` belongs to job
    ``cand[k]`` (sorted), is entered at ``s_in[k]`` and left at ``s_out[k]`` and needs ``req[k]``
    mm.  The corners above each job's chord and the hull candidates among them (the running
    maxima from either end, :func:`upper_hull`) are found for all jobs at once; the monotone
    chain then runs over each job's few survivors."""
    n = len(jobs)
    az = np.asarray([job.a[2] for job in jobs], dtype=np.float64)
    bz = np.asarray([job.b[2] for job in jobs], dtype=np.float64)
    length = np.asarray(lengths, dtype=np.float64)
    lift = np.asarray([job.lift_mm for job in jobs], dtype=np.float64)
    # every corner: each column's entry and exit at its requirement, then each lifting job's
    # point where the footprint leaves the start column, lift_mm above a
    g = np.concatenate([cand, cand])
    s_all = np.concatenate([s_in, s_out])
    r_all = np.concatenate([req, req])
    lifting = lift[cand[at_start]] > 0
    if lifting.any():
        lc, ls = cand[at_start][lifting], s_out[at_start][lifting]
        first_leave = np.full(n, np.inf)
        np.minimum.at(first_leave, lc, ls)
        has = np.unique(lc)
        g = np.concatenate([g, has])
        s_all = np.concatenate([s_all, first_leave[has]])
        r_all = np.concatenate([r_all, az[has] + lift[has]])
    # a job that stays on its column: straight up to its highest requirement, or down
    same = length[g] == 0
    top = np.full(n, -np.inf)
    if same.any():
        np.maximum.at(top, g[same], r_all[same])
    # only corners above the straight chord from a to b can bend the path
    ln = length[g]
    with np.errstate(divide="ignore", invalid="ignore"):
        chord = az[g] + (bz[g] - az[g]) * (s_all / ln)
    up = ~same & (r_all > chord + 1e-9)
    # the ends of each job with a corner above its chord, then those corners, sorted by job, s, z
    bent = np.unique(g[up])
    gp = np.concatenate([bent, bent, g[up]])
    sp = np.concatenate([np.zeros(len(bent)), length[bent], s_all[up]])
    zp = np.concatenate([az[bent], bz[bent], r_all[up]])
    gp, sp, zp = _below_the_top(gp, sp, zp, n)
    order, z_rank = _by_group_s_z(gp, sp, zp)
    gp, sp, zp = gp[order], sp[order], zp[order]
    keep = _running_max_survivors(gp, zp, z_rank[order])
    sk, zk = sp[keep].tolist(), zp[keep].tolist()
    cut = np.searchsorted(gp[keep], np.arange(n + 1)).tolist()
    out: list[list[Point]] = []
    for c, job in enumerate(jobs):
        a, b = job.a, job.b
        length_c = lengths[c]
        if length_c == 0:
            t = float(top[c])
            out.append(([(a[0], a[1], t)] if t > max(a[2], b[2]) else []) + [b])
            continue
        k0, k1 = cut[c], cut[c + 1]
        bends = bends_of[c]
        if k0 == k1:
            if not bends:  # the straight chord: no vertex between the ends
                out.append([b])
                continue
            hull = [(0.0, a[2]), (length_c, b[2])]
        else:
            hull = _chain(sk[k0:k1], zk[k0:k1])
            if hull[0] != (0.0, a[2]):
                hull.insert(0, (0.0, a[2]))  # climb vertically first: a neighbour is higher at the start
            if hull[-1] != (length_c, b[2]):
                hull.append((length_c, b[2]))  # descend vertically last
        out.append(_unroll(a, b, xys[c], bends, length_c, hull))
    return out


def _below_the_top(g: npt.NDArray[np.intp], s: npt.NDArray[np.float64], z: npt.NDArray[np.float64], n: int
                   ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The points ``(s, z)`` of groups ``g`` (``0 <= g < n``) less those that cannot be upper hull
    vertices for a reason found without sorting: lower than their group's highest point and
    strictly between its first and its last highest point along ``s`` (a point at least as high
    on each side; :func:`_running_max_survivors` would drop it, and dropping it changes no other
    point's running maxima, since a highest point is nearer on either side)."""
    top = np.full(n, -np.inf)
    np.maximum.at(top, g, z)
    at_top = z == top[g]
    first = np.full(n, np.inf)
    last = np.full(n, -np.inf)
    np.minimum.at(first, g[at_top], s[at_top])
    np.maximum.at(last, g[at_top], s[at_top])
    keep = ~((z < top[g]) & (s > first[g]) & (s < last[g]))
    return g[keep], s[keep], z[keep]


def _dense_rank(x: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Each value's rank among the distinct values of ``x`` (equal values, equal ranks; from 0),
    ``int64`` like ``x`` — ``np.unique(x, return_inverse=True)[1]``, with one unstable sort."""
    o = np.argsort(x, kind="quicksort")
    xs = x[o]
    step = np.zeros(len(x), dtype=np.int64)
    step[1:] = xs[1:] != xs[:-1]
    rank = np.empty(len(x), dtype=np.int64)
    rank[o] = np.cumsum(step)
    return rank


def _by_group_s_z(g: npt.NDArray[np.intp], s: npt.NDArray[np.float64], z: npt.NDArray[np.float64]
                  ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.int64]]:
    """The order of the points sorted by group ``g``, then ``s``, then ``z`` (``np.lexsort((z, s,
    g))`` but for the order of points equal in all three, which are the same point), and the
    dense rank of ``z`` (:func:`_dense_rank`).  The three keys are ranked and packed into one
    integer, sorted once, unstably (three stable float sorts took twice as long)."""
    z_rank = _dense_rank(z)
    if not len(g):
        return np.zeros(0, dtype=np.intp), z_rank
    s_rank = _dense_rank(s)
    ns, nz = int(s_rank.max()) + 1, int(z_rank.max()) + 1
    if (int(g.max()) + 1) * ns * nz >= 1 << 62:  # would not fit in an int64
        return np.lexsort((z, s, g)).astype(np.intp), z_rank
    key = (g.astype(np.int64) * ns + s_rank) * nz + z_rank
    return np.argsort(key, kind="quicksort").astype(np.intp), z_rank


def _running_max_survivors(g: npt.NDArray[np.intp], z: npt.NDArray[np.float64],
                           rank: npt.NDArray[np.int64] | None = None) -> npt.NDArray[np.bool_]:
    """Per group of equal ``g`` (contiguous, points sorted by ``s`` within it), which points can be
    upper hull vertices: the first and the last, and any point higher than every point before
    it or every point after it in its group (the filter of :func:`upper_hull`, for all groups at
    once: the heights are ranked exactly and each group's ranks lifted above the groups before
    it, so one running maximum each way never crosses a group).  ``rank``: the dense rank of
    ``z`` if made already (:func:`_dense_rank`)."""
    m = len(z)
    if m == 0:
        return np.zeros(0, dtype=bool)
    if rank is None:  # else the dense rank of z, made already (:func:`_dense_rank`)
        rank = np.unique(z, return_inverse=True)[1]
    span = int(rank.max()) + 1
    up = rank + g.astype(np.int64) * span
    down = rank + (int(g.max()) - g.astype(np.int64)) * span
    left = np.maximum.accumulate(up)
    right = np.maximum.accumulate(down[::-1])[::-1]
    keep = np.ones(m, dtype=bool)
    inner = (g[1:-1] == g[:-2]) & (g[1:-1] == g[2:])  # neither the first nor the last of its group
    keep[1:-1] = ~inner | (up[1:-1] > left[:-2]) | (down[1:-1] > right[2:])
    return keep


def _chain(s: list[float], z: list[float]) -> list[tuple[float, float]]:
    """The monotone chain of :func:`upper_hull` over points already sorted and filtered."""
    out: list[tuple[float, float]] = []
    for q in zip(s, z, strict=True):
        while len(out) >= 2:
            (s1, z1), (s2, z2) = out[-2], out[-1]
            if (s2 - s1) * (q[1] - z1) - (z2 - z1) * (q[0] - s1) >= 0:  # out[-1] is not above the chord
                out.pop()
            else:
                break
        out.append(q)
    return out


def _unroll(a: Point, b: Point, xy: list[tuple[float, float]], bends: list[float], length: float,
            hull: list[tuple[float, float]]) -> list[Point]:
    """The tip points after ``a`` of the hull ``(s, z)`` along the polyline ``xy`` (unrolled
    ``length`` mm, waypoints at ``bends``): a vertex at every waypoint, back on its leg."""
    if not bends:
        ux, uy = (b[0] - a[0]) / length, (b[1] - a[1]) / length
        return [*((a[0] + ux * s, a[1] + uy * s, z) for s, z in hull[1:-1]), b]
    if len(bends) == 1:  # an L-shaped or midpoint detour: one waypoint, two legs
        w0 = bends[0]
        inner = [(s, z) for s, z in hull[1:-1] if abs(s - w0) > 1e-9]
        inner.append((w0, _interp(w0, hull)))
        inner.sort()
        (x0, y0), (x1, y1), (x2, y2) = xy
        out: list[Point] = []
        for s, z in inner:  # on the first leg before the waypoint, else on the second (bisect of [0, w0, length])
            if s >= w0:
                f = (s - w0) / (length - w0) if length > w0 else 0.0
                out.append((x1 + f * (x2 - x1), y1 + f * (y2 - y1), z))
            else:
                f = (s - 0.0) / (w0 - 0.0) if w0 > 0.0 else 0.0
                out.append((x0 + f * (x1 - x0), y0 + f * (y1 - y0), z))
        out.append(b)
        return out
    inner = [(s, z) for s, z in hull[1:-1] if all(abs(s - w) > 1e-9 for w in bends)]
    inner += [(w, _interp(w, hull)) for w in bends]
    inner.sort()
    knots = [0.0, *bends, length]
    pts: list[Point] = []
    for s, z in inner:  # back from the unrolled distance to the leg it is on
        k = min(max(bisect.bisect_right(knots, s) - 1, 0), len(xy) - 2)
        f = (s - knots[k]) / (knots[k + 1] - knots[k]) if knots[k + 1] > knots[k] else 0.0
        pts.append((xy[k][0] + f * (xy[k + 1][0] - xy[k][0]), xy[k][1] + f * (xy[k + 1][1] - xy[k][1]), z))
    return [*pts, b]


def _interp(s: float, hull: list[tuple[float, float]]) -> float:
    """Height of the hull polyline at ``s`` (the last vertex at or before it, linearly on)."""
    k = bisect.bisect_right([q[0] for q in hull], s) - 1
    k = min(max(k, 0), len(hull) - 2)
    (s0, z0), (s1, z1) = hull[k], hull[k + 1]
    return z0 if s1 <= s0 else z0 + (z1 - z0) * (s - s0) / (s1 - s0)


def _column_of(pt: Point, o: tuple[float, float, float], p: float) -> tuple[int, int]:
    return math.floor((pt[0] - o[0]) / p), math.floor((pt[1] - o[1]) / p)



def travel_candidates(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                      lift_mm: float = 0.0, straight: list[Point] | None = None) -> list[list[Point]]:
    """The straight taut path first, then, when it climbs over something higher than both ends
    (more than ``clearance_margin_mm`` above them), detours around what it
    climbs over: the two L-shaped paths (turning at ``(b.x, a.y)`` or ``(a.x, b.y)``) and the
    two through a point beside the midpoint (half the distance to the left or right, inside the
    envelope).  Each is
    the taut path over the columns its own footprint meets, so each is as safe as the straight
    one; the caller keeps the fastest.  A detour is not built when even its horizontal legs at
    full speed, the least climb any path needs, or the climb over the column under its waypoint
    take longer than the straight path with every axis at full speed (it would not be faster).
    """
    if straight is None:  # else: this travel's straight path, made before (travel_path)
        straight = travel_path(h, prof, a, b, carrying, (), lift_mm)
    vias = detour_vias(h, prof, a, b, carrying, straight, lift_mm)
    return [straight, *travel_paths(h, prof, a, b, carrying, vias, lift_mm)] if vias else [straight]


@dataclass
class Detours:
    """A travel's detours before its grid route is pulled taut (:func:`plan_detours`): the
    straight-path figures they are judged by, the L-shaped and midpoint detours that passed, and
    the grid route, if any, still in corner units."""

    a: Point
    b: Point
    below_mm: float
    low_mm: float
    t_climb_s: float
    t_straight_s: float
    kept: list[tuple[tuple[float, float], ...]]
    route: CornerRoute | None

    def passes(self, prof: MachineProfile, via: tuple[tuple[float, float], ...], over_cells: int | None) -> bool:
        """Whether the detour through ``via`` can be faster than the straight path: its legs at
        full speed, the least climb, and the climb over the column under its first waypoint
        (``over_cells`` high; None off the grid) all take less than the straight path at full
        speed."""
        a, b, v = self.a, self.b, prof.limits.max_velocity_mm_s
        if len(via) == 1:  # an L-shaped or midpoint detour: the same sum, term by term
            (wx, wy), = via
            t_xy = (0 + max(abs(wx - a[0]) / v[0], abs(wy - a[1]) / v[1])) + max(abs(b[0] - wx) / v[0], abs(b[1] - wy) / v[1])
        else:
            xy = [(a[0], a[1]), *via, (b[0], b[1])]
            t_xy = sum(max(abs(q[0] - u[0]) / v[0], abs(q[1] - u[1]) / v[1]) for u, q in itertools.pairwise(xy))
        # the detour passes over the column under its waypoint: at least that high
        over = prof.grid_origin_mm[2] + float(over_cells) * prof.part_mm + self.below_mm if over_cells is not None else 0.0
        t_via = (2 * max(self.low_mm, over) - a[2] - b[2]) / v[2]
        return max(t_xy, self.t_climb_s, t_via) < self.t_straight_s


def detour_vias(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                straight: list[Point], lift_mm: float = 0.0,
                corners: CornerMap | None = None) -> list[tuple[tuple[float, float], ...]]:
    """The waypoints of the detours :func:`travel_candidates` builds for the travel whose straight
    taut path over the heights ``h`` is ``straight`` (none when it climbs over nothing).
    ``corners``: the walk's :class:`CornerMap` of ``h`` for the grid route (kept across travels)."""
    d = plan_detours(h, prof, a, b, carrying, straight, lift_mm, corners)
    if d is None:
        return []
    if d.route is not None:
        route = pull_taut([d.route], prof)[0]
        if route and d.passes(prof, route, _height_under(h, prof, route[0])):
            return [*d.kept, route]
    return d.kept


def _height_under(h: npt.NDArray[np.int64], prof: MachineProfile, xy: tuple[float, float]) -> int | None:
    """Height (cells) of the column under the point ``xy`` (mm), None off the grid."""
    i, j = _column_of((xy[0], xy[1], 0.0), prof.grid_origin_mm, prof.part_mm)
    nx, ny = h.shape
    return int(h[i, j]) if 0 <= i < nx and 0 <= j < ny else None


def climbs_over(prof: MachineProfile, a: Point, b: Point, straight: list[Point], lift_mm: float = 0.0) -> bool:
    """Whether the straight path from ``a`` to ``b`` (its points after ``a``) climbs more than
    ``clearance_margin_mm`` above both ends (the start lifted ``lift_mm``): only then can a
    detour be lower (:func:`plan_detours`)."""
    return max(q[2] for q in straight) > max(a[2] + lift_mm, b[2]) + prof.clearance_margin_mm + 1e-9


def plan_detours(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                 straight: list[Point], lift_mm: float = 0.0, corners: CornerMap | None = None) -> Detours | None:
    """:func:`detour_vias` up to the grid route's pull: the L-shaped and midpoint detours that
    pass, and the grid route in corner units (its pull and its test are done for many travels
    at once by the caller, :func:`pull_taut`).  None when the straight path climbs over nothing."""
    if not climbs_over(prof, a, b, straight, lift_mm):
        return None  # it climbs over nothing higher than its ends: no detour is lower
    low = max(a[2] + lift_mm, b[2])
    peak = max(q[2] for q in straight)
    v = prof.limits.max_velocity_mm_s
    p, o = prof.part_mm, prof.grid_origin_mm
    below = p if carrying else 0.0
    d = Detours(a, b, below, low, (2 * low - a[2] - b[2]) / v[2], _velocity_time_s([a, *straight], v), [], None)
    vias: list[tuple[tuple[float, float], ...]] = []
    dx, dy = b[0] - a[0], b[1] - a[1]
    if dx and dy:
        vias += [((b[0], a[1]),), ((a[0], b[1]),)]
    if dx or dy:
        mx, my = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2
        (ex0, ex1), (ey0, ey1), _ = prof.envelope_mm  # the tip stays inside the machine
        for sx, sy in ((mx - dy / 2, my + dx / 2), (mx + dy / 2, my - dx / 2)):
            vias.append(((min(max(sx, ex0), ex1), min(max(sy, ey0), ey1)),))
    d.kept = [via for via in vias if d.passes(prof, via, _height_under(h, prof, via[0]))]
    level = math.floor((peak - o[2] - below - prof.clearance_margin_mm) / p + 1e-9)
    d.route = route_corners(h, prof, a, b, level, corners)
    return d


def _velocity_time_s(pts: list[Point], v: tuple[float, float, float]) -> float:
    """Time of the polyline ``pts`` with every axis at its velocity limit and no acceleration."""
    return sum(max(abs(q[0] - u[0]) / v[0], abs(q[1] - u[1]) / v[1], abs(q[2] - u[2]) / v[2])
               for u, q in itertools.pairwise(pts))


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


@functools.lru_cache(maxsize=64)
def _pairs(n: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Every pair ``k < j`` of ``n`` points (``np.triu_indices``), cached: routes have few lengths."""
    kk, jj = np.triu_indices(n, 1)
    return kk.astype(np.intp), jj.astype(np.intp)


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
    sa, sb = _column_of(a, o, p), _column_of(b, o, p)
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
