"""pnpcam 0.2.0's planning code (commit b5e9e67), kept verbatim as the oracle the faster
implementations are tested against: the HiGHS network LP of the column flow, the O(n²)
nearest-neighbour order, LOS with one dense Hungarian per stage and OPT's round loop."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment, linprog

from pnpcam.errors import PlanError
from pnpcam.plan.cost import cost_matrix
from pnpcam.plan.model import Columns, Sequence, pack_sequence
from pnpcam.plan.strategies import accessible
from pnpcam.voxel.grid import IntArray


def column_flow(cols: Columns) -> tuple[IntArray, IntArray, IntArray]:
    """Optimal column pairing: ``(src, dst, amount)`` with src/dst ``int64 (m, 2)`` columns.

    ``amount[r]`` parts go from column ``src[r]`` to column ``dst[r]``; the sum of
    ``amount · L1(src, dst)`` is minimal over all assignments.
    """
    nx, ny = cols.h0.shape
    supply = (cols.h0 - cols.hf).reshape(-1).astype(np.float64)
    if not supply.any():
        z = np.zeros((0, 2), dtype=np.int64)
        return z, z, np.zeros(0, dtype=np.int64)
    node = np.arange(nx * ny).reshape(nx, ny)
    tails, heads = [], []
    for a, b in ((node[:-1, :], node[1:, :]), (node[:, :-1], node[:, 1:])):
        tails += [a.ravel(), b.ravel()]
        heads += [b.ravel(), a.ravel()]
    t = np.concatenate(tails)
    h = np.concatenate(heads)
    m = len(t)
    # incidence: +1 where the edge leaves a node, -1 where it enters; A f = supply
    a_eq = sp.csr_matrix(
        (np.concatenate([np.ones(m), -np.ones(m)]), (np.concatenate([t, h]), np.concatenate([np.arange(m)] * 2))),
        shape=(nx * ny, m),
    )
    # dual simplex, no presolve: 1.3–1.5× faster on these network LPs (measured), basic = integral
    res = linprog(np.ones(m), A_eq=a_eq, b_eq=supply, bounds=(0, None), method="highs-ds",
                  options={"presolve": False})
    if res.status != 0:
        raise PlanError(f"the column flow LP failed: {res.message}")
    f = np.rint(res.x).astype(np.int64)
    if np.abs(res.x - f).max(initial=0.0) > 1e-6:
        raise PlanError("the column flow LP returned a fractional flow (not a vertex); please report this input")
    return _decompose(f, t, h, supply.astype(np.int64), ny)


def _decompose(f: IntArray, t: IntArray, h: IntArray, supply: IntArray, ny: int) -> tuple[IntArray, IntArray, IntArray]:
    """Split an acyclic unit-cost flow into source→sink amounts (each along a shortest path)."""
    out_edges: dict[int, list[int]] = {}
    for e in np.nonzero(f > 0)[0].tolist():
        out_edges.setdefault(int(t[e]), []).append(e)
    flow = f.copy()
    remaining = supply.copy()  # >0 supply left, <0 demand left
    pairs: dict[tuple[int, int], int] = {}
    for s in np.nonzero(remaining > 0)[0].tolist():
        while remaining[s] > 0:
            path: list[int] = []
            v = s
            while remaining[v] >= 0 or v == s:
                edges = out_edges.get(v, [])
                while edges and flow[edges[-1]] == 0:
                    edges.pop()
                if not edges:
                    raise PlanError("column flow decomposition failed (flow not conserved)")
                e = edges[-1]
                path.append(e)
                v = int(h[e])
            amount = int(min(remaining[s], -remaining[v], min(int(flow[e]) for e in path)))
            for e in path:
                flow[e] -= amount
            remaining[s] -= amount
            remaining[v] += amount
            pairs[(s, v)] = pairs.get((s, v), 0) + amount
    keys = sorted(pairs)
    src = np.array([divmod(a, ny) for a, _ in keys], dtype=np.int64).reshape(-1, 2)
    dst = np.array([divmod(b, ny) for _, b in keys], dtype=np.int64).reshape(-1, 2)
    return src, dst, np.array([pairs[k] for k in keys], dtype=np.int64)


def opt(cols: Columns) -> Sequence:
    """Optimal-cost sequence: the column flow executed in rounds (stages).

    Round ``s`` takes one part from every source column that still owes parts, to the first
    of its paired columns still owed one.  Every move is physically valid by construction.
    Within a round the moves are ordered by nearest neighbour (as LOS orders its stages),
    which shortens the empty travel between them; a column that receives two parts in one
    round gets them in that order, so the total Eq. 1 cost is unchanged.
    """
    src, dst, amount = column_flow(cols)
    h = cols.h0.copy()
    left = amount.copy()
    order = np.lexsort((dst[:, 1], dst[:, 0], src[:, 1], src[:, 0]))
    src, dst, left = src[order], dst[order], left[order]
    picks: list[IntArray] = []
    places: list[IntArray] = []
    stages: list[IntArray] = []
    stage = 0
    last: IntArray | None = None
    # rows of the same source column are contiguous; each round serves each column once
    starts = np.nonzero(np.r_[True, (src[1:] != src[:-1]).any(axis=1)])[0].tolist() if len(src) else []
    bounds = [*starts, len(src)]
    while left.any():
        stage += 1
        rows = []
        for g in range(len(starts)):
            for r in range(bounds[g], bounds[g + 1]):
                if left[r] > 0:
                    rows.append(r)
                    left[r] -= 1
                    break
        a, b = src[rows], dst[rows]
        seq = nearest_neighbour_order(a, b, last)
        a, b = a[seq], b[seq]
        p = np.empty((len(rows), 3), dtype=np.int64)
        q = np.empty((len(rows), 3), dtype=np.int64)
        p[:, :2], q[:, :2] = a, b
        for t in range(len(rows)):  # heights in the chosen order (a column may receive twice)
            i, j = int(a[t, 0]), int(a[t, 1])
            x, y = int(b[t, 0]), int(b[t, 1])
            p[t, 2] = h[i, j] - 1
            q[t, 2] = h[x, y]
            h[i, j] -= 1
            h[x, y] += 1
        last = q[-1]
        picks.append(p)
        places.append(q)
        stages.append(np.full(len(rows), stage, dtype=np.int64))
    return pack_sequence(picks, places, stages, cols.z_max)


def los(cols: Columns) -> Sequence:
    """Local Optimization Strategy: one rectangular Hungarian assignment per stage.

    The pairs of a stage are independent (the paper: "in any order"); pnpcam orders them by
    nearest neighbour — each next pick is the one closest (x + y) to the last place — which
    shortens the empty travel the paper's cost leaves out, without changing that cost.
    """
    h = cols.h0.copy()
    picks, places, stages = [], [], []
    stage = 0
    last: IntArray | None = None
    while True:
        am, av = accessible(h, cols.hf)
        if len(am) == 0:
            break
        stage += 1
        r, c = linear_sum_assignment(cost_matrix(am, av, cols.z_max))
        order = nearest_neighbour_order(am[r], av[c], last)
        p, q = am[r][order], av[c][order]
        last = q[-1]
        picks.append(p)
        places.append(q)
        stages.append(np.full(len(r), stage))
        h[p[:, 0], p[:, 1]] -= 1
        h[q[:, 0], q[:, 1]] += 1
    return pack_sequence(picks, places, stages, cols.z_max)


def nearest_neighbour_order(p: IntArray, q: IntArray, start: IntArray | None) -> IntArray:
    """Order of the independent moves ``p[n] -> q[n]``: greedily the pick nearest (L1 in xy)
    to the previous place, from ``start`` (or the first move).  ``int64 (n,)``."""
    n = len(p)
    left = np.ones(n, dtype=bool)
    order = np.empty(n, dtype=np.int64)
    at = p[0, :2] if start is None else start[:2]
    for t in range(n):
        d = np.abs(p[:, 0] - at[0]) + np.abs(p[:, 1] - at[1])
        d[~left] = np.iinfo(np.int64).max
        k = int(np.argmin(d))
        order[t] = k
        left[k] = False
        at = q[k, :2]
    return order


