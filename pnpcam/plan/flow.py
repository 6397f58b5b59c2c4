"""The optimal strategy OPT (beyond the paper): the GOS cost, always in a feasible order.

Two facts about Eq. 1 on stable structures (see ``docs/algorithms.md``):

1. The z part ``2·z_max − z_i − z_j`` sums to the same constant over every complete
   assignment, so only the xy part ``|Δx| + |Δy|`` differs: GOS = an earth-mover problem
   between the shrinking and the growing columns with the L1 ground distance.
2. Any column-to-column flow can be executed in a feasible order: a move always takes the
   top of a shrinking column to the next cell of a growing one, both accessible.

L1 distance is the shortest-path length on the 4-connected grid of columns, so the whole
problem is one min-cost flow on that grid (≈ 4·NX·NY unit-cost edges), solved exactly as a
linear program by HiGHS (``scipy.optimize.linprog``; network LPs have integral vertex
solutions).  Decomposing the flow into paths pairs columns; the sequence then moves the top
of each source column to the next cell of its paired column.  Its cost equals the GOS lower
bound, with no O(n³) assignment and no deadlock.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from pnpcam.errors import PlanError
from pnpcam.plan.strategies import Columns, Sequence, nearest_neighbour_order, pack_sequence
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


def flow_lower_bound(cols: Columns) -> int:
    """The GOS cost without the O(n³) assignment (equal to it: see the module doc)."""
    src, dst, amount = column_flow(cols)
    xy = int((np.abs(src - dst).sum(axis=1) * amount).sum())
    n_m = np.maximum(cols.h0 - cols.hf, 0)
    n_v = np.maximum(cols.hf - cols.h0, 0)
    # sum of z over all movers and all voids (their layer indices)
    z_m = int(sum(_span_sum(lo, hi) for lo, hi in zip(cols.hf[n_m > 0].tolist(), cols.h0[n_m > 0].tolist(), strict=True)))
    z_v = int(sum(_span_sum(lo, hi) for lo, hi in zip(cols.h0[n_v > 0].tolist(), cols.hf[n_v > 0].tolist(), strict=True)))
    return xy + 2 * cols.z_max * int(n_m.sum()) - z_m - z_v


def _span_sum(lo: int, hi: int) -> int:
    """lo + (lo+1) + … + (hi−1)."""
    return (hi - lo) * (lo + hi - 1) // 2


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
