"""Taut 3-D paths over a height map (the straight travels of ``motion.clearance_mode = "overlap"``).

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
Along a polyline of horizontal waypoints (a detour, :mod:`pnpcam.toolpath.detours`) the same
holds with the polyline unrolled.

The body's footprint is grown by ``side_margin_mm`` on every side, so a part just lifted
clears its neighbours' height before it moves sideways.  No requirement exceeds
``clearance_mm`` (which :func:`~pnpcam.toolpath.generate.check_fits` keeps above the tallest
stack plus a part), so the path never leaves the machine.  The verifier checks every segment
with its exact sweep.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from pnpcam.geometry import slabs
from pnpcam.machine.profile import MachineProfile
from pnpcam.timing.planner import junction_deviation_mm
from pnpcam.toolpath.blend import Hull, blend_hulls

#: a tool-tip point ``(x, y, z)``, work mm
Point = tuple[float, float, float]


class TautJob(NamedTuple):
    """One taut path to make: from ``a`` to ``b`` (tool tip, work mm: the approach points above the
    start and end columns) along the horizontal polyline ``a, *via, b`` (``via``: waypoints
    ``(x, y)`` mm, a detour; the path gets a vertex at each), carrying a part or not, over the
    heights of moment ``key`` (a travel's index, passed to the height lookup).  ``lift_mm``: the
    body rises at least this far above ``a`` before its footprint leaves the start column
    (``motion.lift = "path"``: ``a`` is the contact point on the part's top face and the lift is
    the start of the path).  A named tuple: a build makes ~15,000 of them."""

    a: Point
    b: Point
    carrying: bool
    via: tuple[tuple[float, float], ...]
    lift_mm: float
    key: int


Blend = Callable[[list[Hull | None]], list[Hull | None]]
"""``hulls -> blended hulls``, None where one cannot be blended (:func:`_taut_all`)."""

HeightLookup = Callable[[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.intp]], npt.NDArray[np.int64]]
"""``(key, i, j) -> heights``: column heights (cells) of columns ``(i, j)`` at moment ``key``,
all ``(n,)`` arrays."""


#: most (leg, column) pairs of the legs' bounding blocks laid out at once by :func:`taut_paths`
#: (~120 bytes each while a batch is made): jobs are taken in batches under it
TAUT_BATCH_CELLS = 1 << 21


def blended_paths(prof: MachineProfile, shape: tuple[int, ...], jobs: list[TautJob], heights: HeightLookup,
                  radius_mm: float, grow_mm: float) -> list[list[Point] | None]:
    """Every job's blended taut path (:mod:`pnpcam.toolpath.blend`: the taut path over the
    requirements raised by ``grow_mm``, its corners blended with arcs of at most ``radius_mm``),
    None where no corner could be blended; in the batches of :func:`taut_paths`."""
    return [q or None for q in taut_paths(prof, shape, jobs, heights, radius_mm, grow_mm)]


def taut_paths(prof: MachineProfile, shape: tuple[int, ...], jobs: list[TautJob], heights: HeightLookup,
               blend_radius_mm: float = 0.0, grow_mm: float = 0.0) -> list[list[Point]]:
    """The taut path of every job (its tip points after ``a`` up to ``b``), over a grid of ``shape`` columns, in batches of jobs whose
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
            out += _taut_batch(prof, shape, jobs[start:k], heights, blend_radius_mm, grow_mm)
            start, cells = k, 0.0
        cells += est
    if start < len(jobs):
        out += _taut_batch(prof, shape, jobs[start:], heights, blend_radius_mm, grow_mm)
    return out


def _taut_batch(prof: MachineProfile, shape: tuple[int, ...], jobs: list[TautJob], heights: HeightLookup,
                blend_radius_mm: float = 0.0, grow_mm: float = 0.0) -> list[list[Point]]:
    """:func:`taut_paths` of one batch of jobs at once: the columns every leg of every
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
    ends = np.floor((ab - np.array([o[0], o[1], o[0], o[1]])) / p).astype(np.intp)[cand]  # the columns of a and b (:func:`column_of`)
    at_start = (ii == ends[:, 0]) & (jj == ends[:, 1])
    own = at_start | ((ii == ends[:, 2]) & (jj == ends[:, 3]))
    req_m = np.minimum(np.where(own, req, req + prof.clearance_margin_mm), zc)
    if blend_radius_mm <= 0:
        return _taut_all(jobs, xys, bends_of, lengths, cand, s_in, s_out, req_m, at_start)
    # blended: the hull over the requirements raised by grow_mm, each corner then blended and
    # checked against the requirements themselves at the ends of every interval and the lift point
    req_g = np.minimum(np.where(own, req, req + prof.clearance_margin_mm + grow_mm), zc)
    lifting = at_start & (np.fromiter((job.lift_mm for job in jobs), dtype=np.float64, count=n)[cand] > 0)
    lift_s = np.full(n, np.inf)
    np.minimum.at(lift_s, cand[lifting], s_out[lifting])
    lj = np.nonzero(np.isfinite(lift_s))[0]
    check_job = np.concatenate([cand, cand, lj]).astype(np.intp)
    check_s = np.concatenate([s_in, s_out, lift_s[lj]])
    check_z = np.concatenate([req_m, req_m, np.asarray([jobs[c].a[2] + jobs[c].lift_mm for c in lj.tolist()], dtype=np.float64)])
    order = np.lexsort((check_s, check_job))
    check_job, check_s, check_z = check_job[order], check_s[order], check_z[order]
    dev = junction_deviation_mm(prof.timing, prof.limits)
    lim = prof.limits
    vel_sz = (min(lim.max_velocity_mm_s[:2]), lim.max_velocity_mm_s[2])
    acc_sz = (min(lim.max_accel_mm_s2[:2]), lim.max_accel_mm_s2[2])

    def blend(hulls: list[Hull | None]) -> list[Hull | None]:
        return blend_hulls(hulls, check_job, check_s, check_z, blend_radius_mm, dev, vel_sz, acc_sz)

    return _taut_all(jobs, xys, bends_of, lengths, cand, s_in, s_out, req_g, at_start, blend)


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
              at_start: npt.NDArray[np.bool_], blend: Blend | None = None) -> list[list[Point]]:
    """The taut path of every job (``jobs[c]`` along the polyline ``xys[c]``, unrolled
    ``lengths[c]`` mm, waypoints at ``bends_of[c]``) over its columns: column ``k`` belongs to job
    ``cand[k]`` (sorted), is entered at ``s_in[k]`` and left at ``s_out[k]`` and needs ``req[k]``
    mm.  The corners above each job's chord and the hull candidates among them (the running
    maxima from either end: a point with one at least as high on each side lies under the chord between them) are found for all jobs at once; the monotone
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
    if blend is not None:  # the hulls of all jobs, blended at once; [] where none could be
        hulls = [None if lengths[c] == 0 else _hull_of(c, job, lengths[c], bool(bends_of[c]), cut, sk, zk)
                 for c, job in enumerate(jobs)]
        return [[] if h is None else _unroll(job.a, job.b, xys[c], bends_of[c], lengths[c], h)
                for c, (job, h) in enumerate(zip(jobs, blend(hulls), strict=True))]
    out: list[list[Point]] = []
    for c, job in enumerate(jobs):
        a, b = job.a, job.b
        length_c = lengths[c]
        if length_c == 0:
            t = float(top[c])
            out.append(([(a[0], a[1], t)] if t > max(a[2], b[2]) else []) + [b])
            continue
        hull = _hull_of(c, job, length_c, bool(bends_of[c]), cut, sk, zk)
        if hull is None:  # the straight chord: no vertex between the ends
            out.append([b])
            continue
        out.append(_unroll(a, b, xys[c], bends_of[c], length_c, hull))
    return out


def _hull_of(c: int, job: TautJob, length: float, bent: bool, cut: list[int], sk: list[float], zk: list[float]
             ) -> list[tuple[float, float]] | None:
    """Job ``c``'s taut path in its unrolled plane, ``(s, z)`` from ``(0, a_z)`` to ``(length, b_z)``,
    from its hull candidates ``sk[cut[c]:cut[c + 1]]``, ``zk[…]``; None for the straight chord
    (no candidate above it and no waypoint)."""
    a, b = job.a, job.b
    k0, k1 = cut[c], cut[c + 1]
    if k0 == k1:
        return [(0.0, a[2]), (length, b[2])] if bent else None
    hull = _chain(sk[k0:k1], zk[k0:k1])
    if hull[0] != (0.0, a[2]):
        hull.insert(0, (0.0, a[2]))  # climb vertically first: a neighbour is higher at the start
    if hull[-1] != (length, b[2]):
        hull.append((length, b[2]))  # descend vertically last
    return hull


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
    it or every point after it in its group (the running-maxima filter of :func:`_taut_all`, for all groups at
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
    """The upper convex hull (monotone chain) of points ``(s, z)`` already sorted by ``s`` and
    filtered (:func:`_running_max_survivors`), left to right."""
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
    inner = [(s, z) for s, z in hull[1:-1] if not _near(bends, s)]
    hs = [q[0] for q in hull]
    inner += [(w, _interp(w, hull, hs)) for w in bends]
    inner.sort()
    knots = [0.0, *bends, length]
    pts: list[Point] = []
    for s, z in inner:  # back from the unrolled distance to the leg it is on
        k = min(max(bisect.bisect_right(knots, s) - 1, 0), len(xy) - 2)
        f = (s - knots[k]) / (knots[k + 1] - knots[k]) if knots[k + 1] > knots[k] else 0.0
        pts.append((xy[k][0] + f * (xy[k + 1][0] - xy[k][0]), xy[k][1] + f * (xy[k + 1][1] - xy[k][1]), z))
    return [*pts, b]


def _near(sorted_s: list[float], s: float) -> bool:
    """Whether ``s`` is within 1e-9 of a value of ``sorted_s`` (ascending)."""
    i = bisect.bisect_left(sorted_s, s - 1e-9)
    return i < len(sorted_s) and sorted_s[i] <= s + 1e-9


def _interp(s: float, hull: list[tuple[float, float]], hs: list[float] | None = None) -> float:
    """Height of the hull polyline at ``s`` (the last vertex at or before it, linearly on);
    ``hs``: the hull's ``s`` values, if listed already."""
    k = bisect.bisect_right([q[0] for q in hull] if hs is None else hs, s) - 1
    k = min(max(k, 0), len(hull) - 2)
    (s0, z0), (s1, z1) = hull[k], hull[k + 1]
    return z0 if s1 <= s0 else z0 + (z1 - z0) * (s - s0) / (s1 - s0)



def column_of(pt: Point, o: tuple[float, float, float], p: float) -> tuple[int, int]:
    """The grid column ``(i, j)`` under the point ``pt`` (work mm) on a grid of origin ``o`` and pitch ``p`` mm."""
    return math.floor((pt[0] - o[0]) / p), math.floor((pt[1] - o[1]) / p)
