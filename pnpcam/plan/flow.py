"""The optimal strategy OPT (beyond the paper): the GOS cost, always in a feasible order.

Two facts about Eq. 1 on stable structures (see ``docs/algorithms.md``):

1. The z part ``2·z_max − z_i − z_j`` sums to the same constant over every complete
   assignment, so only the xy part ``|Δx| + |Δy|`` differs: GOS = an earth-mover problem
   between the shrinking and the growing columns with the L1 ground distance.
2. Any column-to-column flow can be executed in a feasible order: a move always takes the
   top of a shrinking column to the next cell of a growing one, both accessible.

L1 distance is the shortest-path length on the 4-connected grid of columns, so the whole
problem is one min-cost flow on that grid (≈ 4·NX·NY unit-cost edges), solved exactly in
integers by LEMON's network simplex (:mod:`pnpcam.plan.transport`).  Decomposing the flow into paths pairs
columns; the sequence then moves the top of each source column to the next cell of its
paired column.  Its cost equals the GOS lower bound, with no O(n³) assignment and no
deadlock.  :func:`column_flow` is solved once per plan: :class:`ColumnFlow` carries it to
both the bound and OPT.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnpcam.plan.model import NO_BUDGET, Budget, Columns, Sequence, pack_sequence
from pnpcam.plan.order import nearest_neighbour_order
from pnpcam.plan.transport import decompose, grid_graph, solve
from pnpcam.voxel.grid import IntArray


@dataclass(frozen=True)
class ColumnFlow:
    """An optimal column pairing.

    Attributes:
        src, dst: ``int64 (m, 2)`` columns ``(i, j)``; rows sorted by (src, dst) node.
        amount: ``int64 (m,)`` parts from ``src[r]`` to ``dst[r]``; Σ amount·L1 is minimal.
    """

    src: IntArray
    dst: IntArray
    amount: IntArray

    @property
    def xy_cost(self) -> int:
        """Σ amount · L1(src, dst): the xy part of the GOS cost."""
        return int((np.abs(self.src - self.dst).sum(axis=1) * self.amount).sum())


def column_flow(cols: Columns) -> ColumnFlow:
    """The optimal column pairing of ``cols`` (one min-cost flow on the grid)."""
    nx, ny = cols.h0.shape
    supply = (cols.h0 - cols.hf).reshape(-1).astype(np.int64)
    if not supply.any():
        z = np.zeros((0, 2), dtype=np.int64)
        return ColumnFlow(z, z, np.zeros(0, dtype=np.int64))
    g = grid_graph(nx, ny)
    f = solve(g, supply)
    s, v, amount = decompose(f, g.tails, g.heads, supply)
    return ColumnFlow(np.stack(np.divmod(s, ny), axis=1), np.stack(np.divmod(v, ny), axis=1), amount)


def flow_lower_bound(cols: Columns, flow: ColumnFlow | None = None) -> int:
    """The GOS cost without the O(n³) assignment (equal to it: see the module doc).

    ``flow``: the column flow of ``cols`` if already solved (it is then not solved again).
    """
    if flow is not None:
        xy = flow.xy_cost
    else:  # the optimal flow's cost, without decomposing it into pairs (unit-cost grid arcs)
        nx, ny = cols.h0.shape
        supply = (cols.h0 - cols.hf).reshape(-1).astype(np.int64)
        xy = int(solve(grid_graph(nx, ny), supply).sum()) if supply.any() else 0
    n_m = np.maximum(cols.h0 - cols.hf, 0)
    # sum of z over all movers and all voids: layers [lo, hi) of each column, in closed form
    lo, hi = np.minimum(cols.h0, cols.hf), np.maximum(cols.h0, cols.hf)
    z_sum = int(((hi - lo) * (lo + hi - 1) // 2).sum())
    return xy + 2 * cols.z_max * int(n_m.sum()) - z_sum


def opt(cols: Columns, flow: ColumnFlow | None = None, budget: Budget = NO_BUDGET) -> Sequence:
    """Optimal-cost sequence: the column flow executed in rounds (stages).

    Round ``s`` takes one part from every source column that still owes parts, to the first
    of its paired columns still owed one.  Every move is physically valid by construction.
    Within a round the moves are ordered by nearest neighbour (as LOS orders its stages),
    which shortens the empty travel between them; a column that receives two parts in one
    round gets them in that order, so the total Eq. 1 cost is unchanged.

    ``flow``: the column flow of ``cols`` if already solved (for the bound).
    """
    fl = column_flow(cols) if flow is None else flow
    src, dst, amount = fl.src, fl.dst, fl.amount
    h = cols.h0.copy()
    order = np.lexsort((dst[:, 1], dst[:, 0], src[:, 1], src[:, 0]))
    src, dst, left = src[order], dst[order], amount[order].copy()
    picks: list[IntArray] = []
    places: list[IntArray] = []
    stages: list[IntArray] = []
    last: IntArray | None = None
    # rows of the same source column are contiguous; each round serves each column once:
    # the first row of its group with parts left (a pointer per group, advanced as rows empty)
    starts = np.nonzero(np.r_[True, (src[1:] != src[:-1]).any(axis=1)])[0] if len(src) else np.zeros(0, np.int64)
    ends = np.r_[starts[1:], len(src)].astype(np.int64)
    ptr = starts.astype(np.int64).copy()
    n_rounds = int(np.add.reduceat(left, starts).max()) if len(src) else 0
    stage = 0
    while len(ptr):
        stage += 1
        budget.tick("opt rounds", stage, n_rounds)
        rows = ptr
        left[rows] -= 1
        a, b = src[rows], dst[rows]
        seq = nearest_neighbour_order(a, b, last)
        a, b = a[seq], b[seq]
        p = np.empty((len(rows), 3), dtype=np.int64)
        q = np.empty((len(rows), 3), dtype=np.int64)
        p[:, :2], q[:, :2] = a, b
        # heights in the chosen order: picks are distinct columns; a column may receive twice
        p[:, 2] = h[a[:, 0], a[:, 1]] - 1
        h[a[:, 0], a[:, 1]] -= 1
        q[:, 2] = h[b[:, 0], b[:, 1]] + _rank_within(b[:, 0] * h.shape[1] + b[:, 1])
        np.add.at(h, (b[:, 0], b[:, 1]), 1)
        last = q[-1]
        picks.append(p)
        places.append(q)
        stages.append(np.full(len(rows), stage, dtype=np.int64))
        # advance each group's pointer past emptied rows; drop finished groups
        nxt = ptr + (left[ptr] == 0)
        keep = nxt < ends
        ptr, ends = nxt[keep], ends[keep]
    return pack_sequence(picks, places, stages, cols.z_max)


def _rank_within(keys: IntArray) -> IntArray:
    """For each position, how many earlier positions hold the same key. ``int64 (n,)``."""
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    start = np.r_[True, sk[1:] != sk[:-1]]
    grp_first = np.maximum.accumulate(np.where(start, np.arange(len(sk)), 0))
    rank = np.empty(len(keys), dtype=np.int64)
    rank[order] = np.arange(len(sk)) - grp_first
    return rank
