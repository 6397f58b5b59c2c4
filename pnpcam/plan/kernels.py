"""Compiled loops of the planners (numba, ``cache=True``): the sequential greedy steps that no
numpy expression vectorizes — the nearest-neighbour order of a stage's moves and the
decomposition of a grid flow into paths.

Each kernel is a plain Python function compiled by :func:`numba.njit`; the same source runs
uncompiled when ``PNPCAM_NO_JIT=1`` (slow; for debugging).  This module imports numba, so
the planners import it lazily, only for inputs large enough to pay for it (~0.5 s import,
a compile of a few seconds the first time, cached on disk after).  Every kernel is tested
against the plain implementation it replaces.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, cast

import numpy as np

from pnpcam.voxel.grid import IntArray


def _compile(fn: Callable[..., Any]) -> Callable[..., Any]:
    if os.environ.get("PNPCAM_NO_JIT") == "1":
        return fn
    import numba

    return cast(Callable[..., Any], numba.njit(cache=True, nogil=True)(fn))


def _nn_order(px: IntArray, py: IntArray, qx: IntArray, qy: IntArray, ax: int, ay: int, ring_limit: int) -> IntArray:
    n = len(px)
    order = np.empty(n, dtype=np.int64)
    x0, y0 = px.min(), py.min()
    nx, ny = px.max() - x0 + 1, py.max() - y0 + 1
    # moves per pick column, lowest index first: cell c holds by_cell[ptr[c]:end[c]]
    cell = (px - x0) * ny + (py - y0)
    by_cell = np.argsort(cell, kind="mergesort")
    ptr = np.zeros(nx * ny, dtype=np.int64)
    end = np.zeros(nx * ny, dtype=np.int64)
    for t in range(n):
        end[cell[by_cell[t]]] = t + 1
    for t in range(n - 1, -1, -1):
        ptr[cell[by_cell[t]]] = t
    alive = np.ones(n, dtype=np.bool_)
    big = np.iinfo(np.int64).max
    for step in range(n):
        x, y = ax - x0, ay - y0
        left = n - step
        # distance from the point to the grid box: rings below it are empty
        r0 = max(0, -x, x - nx + 1) + max(0, -y, y - ny + 1)
        best = -1
        r = r0
        # rings while they are cheaper than a scan of the moves left (both exact)
        while r <= ring_limit and 2 * r * r <= left + 8:
            for dx in range(-r, r + 1):
                cx = x + dx
                if cx < 0 or cx >= nx:
                    continue
                dy = r - abs(dx)
                for sgn in (-1, 1):
                    cy = y + sgn * dy
                    if 0 <= cy < ny:
                        c = cx * ny + cy
                        if ptr[c] < end[c]:
                            k = by_cell[ptr[c]]
                            if best < 0 or k < best:
                                best = k
                    if dy == 0:
                        break
            if best >= 0:
                break
            r += 1
        if best < 0:
            d_best = big
            for k in range(n):
                if alive[k]:
                    d = abs(px[k] - ax) + abs(py[k] - ay)
                    if d < d_best:
                        d_best = d
                        best = k
        order[step] = best
        alive[best] = False
        ptr[cell[best]] += 1  # best is its column's lowest index left: the greedy choice there
        ax, ay = qx[best], qy[best]
    return order


_nn_order_jit = _compile(_nn_order)


def nn_order(p: IntArray, q: IntArray, ax: int, ay: int, ring_limit: int) -> IntArray:
    """The greedy nearest-neighbour order of moves ``p[n] -> q[n]`` (``int64 (n, ≥2)``, n ≥ 1)
    from the point ``(ax, ay)``: see :func:`pnpcam.plan.order.nearest_neighbour_order`."""
    px, py = np.ascontiguousarray(p[:, 0], dtype=np.int64), np.ascontiguousarray(p[:, 1], dtype=np.int64)
    qx, qy = np.ascontiguousarray(q[:, 0], dtype=np.int64), np.ascontiguousarray(q[:, 1], dtype=np.int64)
    return cast(IntArray, _nn_order_jit(px, py, qx, qy, ax, ay, ring_limit))


def _decompose(f: IntArray, t: IntArray, h: IntArray, supply: IntArray) -> tuple[IntArray, IntArray, IntArray]:
    n = len(supply)
    # arcs with flow, by tail, in arc order: node v's are arcs[start[v]:start[v + 1]]; the walk
    # takes the last one with flow left (top[v] moves down as they empty)
    pos = np.nonzero(f > 0)[0]
    cnt = np.zeros(n + 1, dtype=np.int64)
    for e in pos:
        cnt[t[e] + 1] += 1
    start = np.cumsum(cnt)
    arcs = np.empty(len(pos), dtype=np.int64)
    fill = start[:-1].copy()
    for e in pos:
        arcs[fill[t[e]]] = e
        fill[t[e]] += 1
    top = start[1:] - 1
    flow = f.copy()
    remaining = supply.copy()
    path = np.empty(n + 1, dtype=np.int64)
    cap = 1024
    out_s = np.empty(cap, dtype=np.int64)
    out_v = np.empty(cap, dtype=np.int64)
    out_a = np.empty(cap, dtype=np.int64)
    m = 0
    for s in range(n):
        while remaining[s] > 0:
            v = s
            length = 0
            while remaining[v] >= 0 or v == s:
                while top[v] >= start[v] and flow[arcs[top[v]]] == 0:
                    top[v] -= 1
                if top[v] < start[v]:
                    return out_s[:0], out_v[:0], out_a[:0]  # flow not conserved: the caller checks
                e = arcs[top[v]]
                path[length] = e
                length += 1
                v = h[e]
            amount = min(remaining[s], -remaining[v])
            for i in range(length):
                amount = min(amount, flow[path[i]])
            for i in range(length):
                flow[path[i]] -= amount
            remaining[s] -= amount
            remaining[v] += amount
            if m == cap:
                cap *= 2
                out_s, out_v, out_a = _grow(out_s, cap), _grow(out_v, cap), _grow(out_a, cap)
            out_s[m], out_v[m], out_a[m] = s, v, amount
            m += 1
    return out_s[:m], out_v[:m], out_a[:m]


def _grow_py(a: IntArray, cap: int) -> IntArray:
    b = np.empty(cap, dtype=np.int64)
    b[: len(a)] = a
    return b


_grow = _compile(_grow_py)
_decompose_jit = _compile(_decompose)


def decompose_paths(f: IntArray, t: IntArray, h: IntArray, supply: IntArray) -> tuple[IntArray, IntArray, IntArray]:
    """Path decomposition of the flow ``f`` on arcs ``t -> h``: ``(s, v, amount)`` per walk, in
    walk order (see :func:`pnpcam.plan.transport.decompose`); empty if the flow does not
    carry ``supply`` (every ``int64``)."""
    c = np.ascontiguousarray
    r = _decompose_jit(c(f, dtype=np.int64), c(t, dtype=np.int64), c(h, dtype=np.int64), c(supply, dtype=np.int64))
    return cast(tuple[IntArray, IntArray, IntArray], r)


def _gss(ri: IntArray, rj: IntArray, zr: IntArray, ci: IntArray, cj: IntArray, zc: IntArray, rleft: IntArray,
         cleft: IntArray, nx: int, ny: int, n: int, factor: int) -> tuple[IntArray, IntArray]:
    # rows = shrinking columns (zr: layer of the accessible mover, rleft: movers left), cols =
    # growing columns (zc: layer of the accessible void, cleft: voids left); the value of a pair
    # is (D − z_c − z_r, canonical keys), compared lexicographically, as the numpy version's
    # (D − z_c − z_r)·big + key
    nr, nc = len(ri), len(ci)
    plane = nx * ny
    rkey = (zr * ny + rj) * nx + ri
    ck = (zc * ny + cj) * nx + ci
    r_on = rleft > 0
    c_on = cleft > 0
    r_arg = np.empty(nr, dtype=np.int64)
    r_val = np.empty(nr, dtype=np.int64)
    big = np.iinfo(np.int64).max

    def best_col(r: int) -> None:
        bv, bk, ba = big, big, -1
        for c in range(nc):
            if c_on[c]:
                v = abs(ri[r] - ci[c]) + abs(rj[r] - cj[c]) - zc[c]
                if v < bv or (v == bv and ck[c] < bk):
                    bv, bk, ba = v, ck[c], c
        r_arg[r], r_val[r] = ba, bv

    tv = np.empty((nx, ny), dtype=np.int64)
    tk = np.empty((nx, ny), dtype=np.int64)
    ta = np.empty((nx, ny), dtype=np.int64)
    for r in range(nr):
        best_col(r)
    pick = np.empty(n, dtype=np.int64)  # row of each step
    place = np.empty(n, dtype=np.int64)  # column of each step
    pz = np.empty(n, dtype=np.int64)
    qz = np.empty(n, dtype=np.int64)
    for step in range(n):
        bs, bk, r = big, big, -1
        for i in range(nr):
            if r_on[i]:
                s = r_val[i] - zr[i]
                if s < bs or (s == bs and rkey[i] < bk):
                    bs, bk, r = s, rkey[i], i
        c = r_arg[r]
        pick[step], place[step], pz[step], qz[step] = r, c, zr[r], zc[c]
        zr[r] -= 1
        rkey[r] -= plane
        rleft[r] -= 1
        r_on[r] = rleft[r] > 0
        zc[c] += 1
        ck[c] += plane
        cleft[c] -= 1
        if cleft[c] == 0:
            c_on[c] = False
            any_on = False
            for k in range(nc):
                if c_on[k]:
                    any_on = True
                    break
            if any_on:
                n_stale = 0
                for i in range(nr):
                    if r_on[i] and r_arg[i] == c:
                        n_stale += 1
                if n_stale * nc > factor * plane:
                    # many rows: one L1 transform of the active columns over the grid gives
                    # every cell's lexicographic min of (D − z_c, key) and its column
                    _transform(tv, tk, ta, ci, cj, zc, ck, c_on, nx, ny)
                    for i in range(nr):
                        if r_on[i] and r_arg[i] == c:
                            r_val[i], r_arg[i] = tv[ri[i], rj[i]], ta[ri[i], rj[i]]
                else:
                    for i in range(nr):
                        if r_on[i] and r_arg[i] == c:
                            best_col(i)
        else:
            # column c got one cheaper for every row: it may become (or stay) their best
            for i in range(nr):
                new = abs(ri[i] - ci[c]) + abs(rj[i] - cj[c]) - zc[c]
                a = r_arg[i]
                if a == c or new < r_val[i] or (new == r_val[i] and ck[c] < ck[a]):
                    r_arg[i], r_val[i] = c, new
    return np.stack((pick, pz)), np.stack((place, qz))


def _transform_py(tv: IntArray, tk: IntArray, ta: IntArray, ci: IntArray, cj: IntArray, zc: IntArray, ck: IntArray,
                  c_on: np.ndarray, nx: int, ny: int) -> None:
    """``(tv, tk, ta)[x, y]`` = the lexicographic min over active columns c of
    ``(|x − ci| + |y − cj| − zc, ck)`` and its c: forward and backward sweeps per axis (L1 is
    separable; adding a distance keeps the lexicographic order)."""
    big = np.iinfo(np.int64).max // 4
    tv[:] = big
    tk[:] = big
    ta[:] = -1
    for c in range(len(ci)):
        if c_on[c]:
            tv[ci[c], cj[c]], tk[ci[c], cj[c]], ta[ci[c], cj[c]] = -zc[c], ck[c], c
    for y in range(ny):
        for x in range(1, nx):
            v = tv[x - 1, y] + 1
            if v < tv[x, y] or (v == tv[x, y] and tk[x - 1, y] < tk[x, y]):
                tv[x, y], tk[x, y], ta[x, y] = v, tk[x - 1, y], ta[x - 1, y]
        for x in range(nx - 2, -1, -1):
            v = tv[x + 1, y] + 1
            if v < tv[x, y] or (v == tv[x, y] and tk[x + 1, y] < tk[x, y]):
                tv[x, y], tk[x, y], ta[x, y] = v, tk[x + 1, y], ta[x + 1, y]
    for x in range(nx):
        for y in range(1, ny):
            v = tv[x, y - 1] + 1
            if v < tv[x, y] or (v == tv[x, y] and tk[x, y - 1] < tk[x, y]):
                tv[x, y], tk[x, y], ta[x, y] = v, tk[x, y - 1], ta[x, y - 1]
        for y in range(ny - 2, -1, -1):
            v = tv[x, y + 1] + 1
            if v < tv[x, y] or (v == tv[x, y] and tk[x, y + 1] < tk[x, y]):
                tv[x, y], tk[x, y], ta[x, y] = v, tk[x, y + 1], ta[x, y + 1]


_transform = _compile(_transform_py)
_gss_jit = _compile(_gss)


def gss_steps(ri: IntArray, rj: IntArray, zr: IntArray, ci: IntArray, cj: IntArray, zc: IntArray, rleft: IntArray,
              cleft: IntArray, nx: int, ny: int, n: int, factor: int) -> tuple[IntArray, IntArray]:
    """The ``n`` greedy GSS steps (see :func:`pnpcam.plan.strategies.gss`): ``(rows, mover
    layers)`` and ``(columns, void layers)``, ``int64 (2, n)`` each, from the shrinking columns
    ``(ri, rj)`` with accessible layer ``zr`` and ``rleft`` movers and the growing columns
    ``(ci, cj)`` with ``zc`` and ``cleft`` voids (all ``int64``; the last four are modified).
    Rows whose best column fills up re-search it by a scan of the columns, or, when that would
    visit more than ``factor`` × the grid's cells, by one L1 transform of the grid."""
    c = np.ascontiguousarray
    r = _gss_jit(c(ri, dtype=np.int64), c(rj, dtype=np.int64), c(zr, dtype=np.int64), c(ci, dtype=np.int64),
                 c(cj, dtype=np.int64), c(zc, dtype=np.int64), c(rleft, dtype=np.int64), c(cleft, dtype=np.int64),
                 nx, ny, n, factor)
    return cast(tuple[IntArray, IntArray], r)
