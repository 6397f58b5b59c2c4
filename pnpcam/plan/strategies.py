"""The paper's four sequencing strategies (§3.5: GOS, LOS, GSS, RSS) on the column model.

The fifth strategy pnpcam offers, OPT, is not the paper's and lives in :mod:`pnpcam.plan.flow`
(listed last below); every strategy is run by name through :mod:`pnpcam.plan.registry`.

Both structures and the stock are solid stacks (checked by :func:`make_scene`), so every
column either only loses parts (source height ``h0`` > final height ``hf``: movers
``k ∈ [hf, h0)``, picked top-down) or only gains them (voids ``k ∈ [h0, hf)``, filled
bottom-up).  At any moment the accessible movers are the tops of the shrinking columns and the
accessible voids the next cells of the growing ones, so the state is one height per column.

Cells are ordered canonically by ``(k, j, i)`` — layer, then y, then x, the numbering of the
paper's worked example — which fixes the rows and columns of every cost matrix.

* **GOS** one Hungarian assignment of all movers to all voids: the lower bound; its pairs may
  admit no feasible order, which :func:`gos` reports (and orders them when they do).
* **LOS** repeat: Hungarian on the accessible movers × voids (rectangular), move all pairs.
* **GSS** repeat: move the first lowest-cost pair of the accessible matrix (row-major).
* **RSS** repeat: move a uniformly random accessible pair (seeded).
* **OPT** (not in the paper, :mod:`pnpcam.plan.flow`): the GOS cost in a feasible order.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from pnpcam.errors import PlanError
from pnpcam.plan.cost import cost_matrix_f64, pair_costs
from pnpcam.plan.model import (
    NO_BUDGET,
    Budget,
    Columns,
    Sequence,
    canonical,
    cell_key,
    pack_sequence,
)
from pnpcam.plan.order import nearest_neighbour_order
from pnpcam.plan.transport import decompose, grid_graph, solve
from pnpcam.voxel.grid import IntArray

__all__ = ["gos", "gss", "los", "movers", "rss", "stage_pairs", "voids"]

#: GOS builds a dense n×n float64 matrix (8·n² bytes) and runs an O(n³) assignment: refuse
#: beyond this many movers.
GOS_MAX_PAIRS = 16_000

#: GSS re-finds the best void of many rows at once by one grid transform when rows × voids
#: exceeds this many times the grid's cells (both ways give the same moves; tested)
GSS_TRANSFORM_FACTOR = 16  # measured: below it the dense search wins at 2,400 parts

#: GSS runs compiled (:func:`pnpcam.plan.kernels.gss_steps`, the same steps) above this many
#: moves; below, numpy (no numba import for small jobs)
GSS_JIT_MOVES = 4096

#: LOS solves a stage by a min-cost flow on the grid when it pairs more than this many
#: movers with voids, min(rows, columns) (dense Hungarian below; both optimal, tested).
#: Measured on starfish -> eiger: the Hungarian wins below ~1,200 pairs (0.44 s each way at
#: 1,227; 2.4 s against 0.66 s at 1,862), and by far on lopsided stages (wall -> pyramid).
LOS_FLOW_PAIRS = 1_200

#: ... or when its dense matrix would exceed this many cells (8 bytes each: 8 MiB).  Measured
#: with the network simplex: LOS on cube -> stairs at 250,000 parts (64 lopsided stages of
#: ≤ 1,200 pairs against ~10,000 columns, the Hungarian ~0.75 s a stage, the grid flow ~0.1 s)
#: 15.8 s at 2**20 cells against 33.6 s at 4·2**20 on a loaded machine (benchmark: 18.0 s at
#: 16·2**20 -> 8.2 s); wall -> pyramid unchanged (14.9 s), 25,000 parts no slower
LOS_DENSE_MAX_CELLS = 2**20


def movers(cols: Columns) -> IntArray:
    """All movers, ``int64 (n, 3)``, canonical order."""
    return canonical(_spans(cols.hf, cols.h0))


def voids(cols: Columns) -> IntArray:
    """All voids, ``int64 (n, 3)``, canonical order."""
    return canonical(_spans(cols.h0, cols.hf))


def _spans(lo: IntArray, hi: IntArray) -> IntArray:
    """Cells ``[i, j, k]`` with ``lo[i, j] <= k < hi[i, j]``."""
    n = np.maximum(hi - lo, 0)
    i, j = np.nonzero(n)
    cnt = n[i, j]
    rep_i, rep_j = np.repeat(i, cnt), np.repeat(j, cnt)
    first = np.cumsum(cnt) - cnt
    k = np.repeat(lo[i, j], cnt) + np.arange(int(cnt.sum())) - np.repeat(first, cnt)
    return np.stack([rep_i, rep_j, k], axis=1).astype(np.int64)


def accessible(h: IntArray, hf: IntArray) -> tuple[IntArray, IntArray]:
    """Accessible movers and voids for current heights ``h`` (canonical order each)."""
    mi, mj = np.nonzero(h > hf)
    vi, vj = np.nonzero(h < hf)
    am = np.stack([mi, mj, h[mi, mj] - 1], axis=1).astype(np.int64)
    av = np.stack([vi, vj, h[vi, vj]], axis=1).astype(np.int64)
    return canonical(am), canonical(av)


def los(cols: Columns, budget: Budget = NO_BUDGET) -> Sequence:
    """Local Optimization Strategy: one rectangular optimal assignment per stage.

    Each stage pairs the accessible movers with the accessible voids at the least total
    Eq. 1 cost: by the Hungarian method on the dense matrix when it pairs at most
    :data:`LOS_FLOW_PAIRS` parts, otherwise by a min-cost flow on the grid of columns (the
    same optimum, in memory linear in the grid; see :func:`stage_pairs`).

    The pairs of a stage are independent (the paper: "in any order"); pnpcam orders them by
    nearest neighbour — each next pick is the one closest (x + y) to the last place — which
    shortens the empty travel the paper's cost leaves out, without changing that cost.
    """
    h = cols.h0.copy()
    picks, places, stages = [], [], []
    stage = 0
    last: IntArray | None = None
    n_stages = int(np.abs(cols.h0 - cols.hf).max(initial=0))  # a lower bound on the stages
    while True:
        am, av = accessible(h, cols.hf)
        if len(am) == 0:
            break
        stage += 1
        budget.tick("los stages", stage, max(n_stages, stage))
        r, c = stage_pairs(am, av, cols.z_max)
        order = nearest_neighbour_order(am[r], av[c], last)
        p, q = am[r][order], av[c][order]
        last = q[-1]
        picks.append(p)
        places.append(q)
        stages.append(np.full(len(r), stage))
        h[p[:, 0], p[:, 1]] -= 1
        h[q[:, 0], q[:, 1]] += 1
    return pack_sequence(picks, places, stages, cols.z_max)


def stage_pairs(am: IntArray, av: IntArray, z_max: int) -> tuple[IntArray, IntArray]:
    """An optimal assignment of accessible movers ``am`` to voids ``av`` (one cell per column
    each, ``int64 (R, 3)`` / ``(C, 3)``): ``min(R, C)`` pairs ``(rows, cols)`` minimizing Σ Eq. 1.

    Small stages: scipy's Hungarian on one float64 matrix, built in place with the shorter
    side as rows (scipy would copy a transposed or int64 matrix), so a stage holds one dense
    matrix of at most :data:`LOS_DENSE_MAX_CELLS` cells and row-block temporaries.
    Large ones: a min-cost flow on the grid of columns (L1 = the grid's shortest path) whose
    value is the assignment optimum.  The shorter side is paired whole, so its ``z_max − z`` sum is
    a constant: each of its columns supplies one part; each column of the longer side may
    drain one, through an arc costing its ``z_max − z`` to one node per layer (demands that
    may go unmet: LEMON's ``GEQ`` supply type).  The grid is the Hanan grid of the accessible
    columns (only the lines through them, arcs costing the gaps: the same L1 shortest paths;
    starfish -> eiger at 250,000 parts: 41,400 nodes on the first stages, a third of that
    once half the columns are done).
    """
    if min(len(am), len(av)) <= LOS_FLOW_PAIRS and len(am) * len(av) <= LOS_DENSE_MAX_CELLS:
        flip = len(am) > len(av)
        a, b = (av, am) if flip else (am, av)
        d = np.subtract.outer(a[:, 0].astype(np.float64), b[:, 0].astype(np.float64))
        np.abs(d, out=d)
        by = b[:, 1].astype(np.float64)
        for lo in range(0, len(a), 256):  # row blocks: temporaries of 256 rows at most
            d[lo : lo + 256] += np.abs(np.subtract.outer(a[lo : lo + 256, 1].astype(np.float64), by))
        d += (z_max - a[:, 2]).astype(np.float64)[:, None]
        d += (z_max - b[:, 2]).astype(np.float64)[None, :]
        r, c = linear_sum_assignment(d)
        if flip:
            order = np.argsort(c)
            r, c = c[order], r[order]
        return r.astype(np.int64), c.astype(np.int64)
    both = np.concatenate([am[:, :2], av[:, :2]])
    xs, xi = np.unique(both[:, 0], return_inverse=True)
    ys, yi = np.unique(both[:, 1], return_inverse=True)
    nx, ny = len(xs), len(ys)
    n = nx * ny
    g = grid_graph(nx, ny, xs, ys)
    node = xi.reshape(-1).astype(np.int64) * ny + yi.reshape(-1)
    mnode, vnode = node[: len(am)], node[len(am) :]
    # the shorter side is used whole, so its z part is a constant: it ships one part from each
    # of its columns; the longer side's columns drain, each at most one, into one node per
    # layer through arcs that cost its z part (fewer nodes than a source and a sink and an arc
    # per column: 1.8 -> 1.1 s on the first stage of starfish -> eiger at 250,000 parts)
    flip = len(am) > len(av)
    snode, (dnode, d_cells) = (vnode, (mnode, am)) if flip else (mnode, (vnode, av))
    layers, layer_of = np.unique(d_cells[:, 2], return_inverse=True)
    supply = np.zeros(n + len(layers), dtype=np.int64)
    supply[snode] = 1
    supply[n:] = -np.bincount(layer_of, minlength=len(layers))
    ecost = (z_max - d_cells[:, 2]).astype(np.int64)
    f = solve(g, supply, dnode, n + layer_of.astype(np.int64), np.ones(len(dnode), dtype=np.int64), ecost,
              n_extra_nodes=len(layers))
    m = len(g.tails)
    used = f[m:] > 0
    grid_supply = np.zeros(n, dtype=np.int64)
    grid_supply[snode] = 1
    grid_supply[dnode[used]] -= 1
    s, v, amount = decompose(f[:m], g.tails, g.heads, grid_supply)
    if len(s) != len(snode) or (amount != 1).any():
        raise PlanError("the LOS stage flow did not decompose into unit pairs; please report this input")
    row_of = np.full(n, -1, dtype=np.int64)
    row_of[mnode] = np.arange(len(am))
    col_of = np.full(n, -1, dtype=np.int64)
    col_of[vnode] = np.arange(len(av))
    r, c = (row_of[v], col_of[s]) if flip else (row_of[s], col_of[v])
    o = np.argsort(r)
    return r[o], c[o]


def gss(cols: Columns, budget: Budget = NO_BUDGET) -> Sequence:
    """Greedy Selection Strategy: the first lowest-cost accessible pair, one at a time.

    "First" is row-major in the canonical order of the accessible matrix (rows = movers,
    columns = voids, each by (k, j, i)).  Incremental: with one accessible cell per column of
    the grid, the matrix is ``D[r, c] − z_r − z_c + 2·z_max`` over shrinking columns r and
    growing columns c, with ``D`` the fixed xy distance; each row keeps its best void, and a
    move only changes one row and one column, so a step costs O(rows + columns), not
    O(rows × columns).  Same moves as recomputing the matrix each step (tested).

    No rows × columns matrix is kept: ``D`` is recomputed for the rows or the column at
    hand, and a re-search over more than ``GSS_TRANSFORM_FACTOR`` × grid cells pairs goes
    through the grid distance transform, so memory grows with the grid, not surface².

    Above :data:`GSS_JIT_MOVES` moves the same steps run compiled
    (:func:`pnpcam.plan.kernels.gss_steps`, numba): the O(rows + columns) work of a step is
    then a few µs of scalar loops instead of a dozen numpy calls (starfish -> eiger at
    250,000 parts: 20 s -> 7 s; the same moves, tested).
    """
    nx, ny = cols.h0.shape
    h = cols.h0.copy()
    ri, rj = np.nonzero(cols.h0 > cols.hf)  # shrinking columns (rows)
    ci, cj = np.nonzero(cols.h0 < cols.hf)  # growing columns (cols)
    n = int(np.maximum(cols.h0 - cols.hf, 0).sum())
    picks = np.zeros((n, 3), dtype=np.int64)
    places = np.zeros((n, 3), dtype=np.int64)
    if n == 0:
        return Sequence(picks, places, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    if n > GSS_JIT_MOVES:
        from pnpcam.plan.kernels import gss_steps  # numba: only for jobs this large

        (row, pz), (col, qz) = gss_steps(ri, rj, h[ri, rj] - 1, ci, cj, h[ci, cj], (h - cols.hf)[ri, rj],
                                         (cols.hf - h)[ci, cj], nx, ny, n, GSS_TRANSFORM_FACTOR)
        picks = np.stack([ri[row], rj[row], pz], axis=1).astype(np.int64)
        places = np.stack([ci[col], cj[col], qz], axis=1).astype(np.int64)
        return Sequence(picks, places, np.arange(1, n + 1, dtype=np.int64), pair_costs(picks, places, cols.z_max))
    zr = h[ri, rj] - 1  # layer of each row's accessible mover
    zc = h[ci, cj].copy()  # layer of each column's accessible void
    r_on = np.ones(len(ri), dtype=bool)
    c_on = np.ones(len(ci), dtype=bool)
    big = 4 * (nx + ny + int(h.max()) + int(cols.hf.max()) + 4) * nx * ny  # > any key
    inf = np.iinfo(np.int64).max // 4

    plane = nx * ny
    ck = cell_key(ci, cj, zc, nx, ny)  # canonical (k, j, i) rank of each column's void (kept current)
    rkey = cell_key(ri, rj, zr, nx, ny)  # the same for each row's mover

    colmap = np.full((nx, ny), -1, dtype=np.int64)
    colmap[ci, cj] = np.arange(len(ci))

    def best_cols(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if len(rows) * len(ci) > GSS_TRANSFORM_FACTOR * nx * ny:
            # many rows: one L1 distance transform of the active columns' keys over the grid
            # gives every cell's min over columns of D·big − z_c·big + key, the same argmin
            g = np.full((nx, ny), inf, dtype=np.int64)
            g[ci[c_on], cj[c_on]] = -zc[c_on] * big + ck[c_on]
            key = _l1_min(g, big)[ri[rows], rj[rows]]
            kc = key % big  # the column's canonical key: (z·NY + j)·NX + i
            arg = colmap[kc % nx, (kc // nx) % ny]
            return arg, (key - kc) // big
        dr = np.abs(ri[rows, None] - ci[None, :]) + np.abs(rj[rows, None] - cj[None, :])
        v = np.where(c_on[None, :], (dr - zc[None, :]) * big + ck[None, :], inf)
        arg = np.argmin(v, axis=1)
        return arg, dr[np.arange(len(rows)), arg] - zc[arg]

    all_rows = np.arange(len(ri))
    r_arg, r_val = best_cols(all_rows)  # per row: best column and D − z_c there
    for step in range(n):
        if step % 1024 == 0:
            budget.tick("gss moves", step, n)
        score = np.where(r_on, (r_val - zr) * big + rkey, inf)
        r = int(np.argmin(score))
        c = int(r_arg[r])
        picks[step] = (ri[r], rj[r], zr[r])
        places[step] = (ci[c], cj[c], zc[c])
        h[ri[r], rj[r]] -= 1
        h[ci[c], cj[c]] += 1
        zr[r] -= 1
        rkey[r] -= plane
        r_on[r] = h[ri[r], rj[r]] > cols.hf[ri[r], rj[r]]
        zc[c] += 1
        ck[c] += plane
        if h[ci[c], cj[c]] >= cols.hf[ci[c], cj[c]]:
            c_on[c] = False
            stale = np.nonzero(r_on & (r_arg == c))[0]
        else:
            # column c got one cheaper for every row: it may become (or stay) their best
            new = np.abs(ri - ci[c]) + np.abs(rj - cj[c]) - zc[c]
            better = (new < r_val) | ((new == r_val) & (ck[c] < ck[r_arg]))
            better |= r_arg == c
            r_arg = np.where(better, c, r_arg)
            r_val = np.where(better, new, r_val)
            stale = np.zeros(0, dtype=np.int64)
        if len(stale) and c_on.any():
            a, v = best_cols(stale)
            r_arg[stale], r_val[stale] = a, v
    return Sequence(picks, places, np.arange(1, n + 1, dtype=np.int64), pair_costs(picks, places, cols.z_max))


def _l1_min(g: IntArray, step: int) -> IntArray:
    """``out[x, y] = min over cells (a, b) of g[a, b] + step·(|x − a| + |y − b|)``, exactly,
    for ``int64 (NX, NY)`` ``g`` (empty cells hold a huge value): two cumulative-minimum sweeps
    per axis (L1 is separable).  O(NX·NY)."""
    out = g
    for axis in (0, 1):
        n = out.shape[axis]
        idx = (np.arange(n, dtype=np.int64) * step).reshape((-1, 1) if axis == 0 else (1, -1))
        fwd = np.minimum.accumulate(out - idx, axis=axis) + idx
        rev = np.flip(np.minimum.accumulate(np.flip(out + idx, axis=axis), axis=axis), axis=axis) - idx
        out = np.minimum(fwd, rev)
    return out


def rss(cols: Columns, seed: int = 0, budget: Budget = NO_BUDGET) -> Sequence:
    """Random Selection Strategy: a uniformly random accessible pair each step (seeded).

    Draws ``rng.integers(len(movers))`` and ``rng.integers(len(voids))`` over the accessible
    lists in canonical (k, j, i) order, like rebuilding them every step, but keeps both lists
    sorted incrementally (one removal and at most one insertion per step, by bisection) so a
    step costs O(columns) memory moves instead of a full rebuild.  Same moves as the rebuild
    (tested).
    """
    if seed < 0:
        raise PlanError(f"the rss seed must be a non-negative integer, got {seed}")
    rng = np.random.default_rng(seed)
    nx, ny = cols.h0.shape
    n = cols.n_moves
    plane = nx * ny
    am, av = accessible(cols.h0, cols.hf)
    # canonical rank key of a cell: (k, j, i) -> (k·NY + j)·NX + i
    mkeys = cell_key(am[:, 0], am[:, 1], am[:, 2], nx, ny).tolist()
    vkeys = cell_key(av[:, 0], av[:, 1], av[:, 2], nx, ny).tolist()
    # final height of the column of a key (indexed by key mod NX·NY = j·NX + i): the cell below
    # a picked mover is a mover while its layer is ≥ hf, the cell above a filled void a void
    # while its layer is < hf, so no height map is needed
    hf = cols.hf.T.reshape(-1).tolist()
    picked: list[int] = []
    placed: list[int] = []
    for step in range(n):
        if step % 16384 == 0:
            budget.tick("rss moves", step, n)
        mk = mkeys.pop(int(rng.integers(len(mkeys))))
        vk = vkeys.pop(int(rng.integers(len(vkeys))))
        picked.append(mk)
        placed.append(vk)
        if mk // plane - 1 >= hf[mk % plane]:
            bisect.insort(mkeys, mk - plane)
        if vk // plane + 1 < hf[vk % plane]:
            bisect.insort(vkeys, vk + plane)
    picks, places = _key_cells(np.array(picked, dtype=np.int64), nx, ny), _key_cells(np.array(placed, dtype=np.int64), nx, ny)
    return Sequence(picks, places, np.arange(1, n + 1, dtype=np.int64), pair_costs(picks, places, cols.z_max))


def _key_cells(keys: IntArray, nx: int, ny: int) -> IntArray:
    """Cells ``int64 (n, 3)`` of canonical keys ``(k·NY + j)·NX + i``."""
    k, rest = np.divmod(keys, nx * ny)
    j, i = np.divmod(rest, nx)
    return np.stack([i, j, k], axis=1).reshape(-1, 3).astype(np.int64)


@dataclass(frozen=True)
class GosResult:
    """GOS outcome: the sequence (ordered if feasible) and the lower bound it proves."""

    sequence: Sequence
    lower_bound: int


def gos(cols: Columns) -> GosResult:
    """Global Optimization Strategy: one Hungarian assignment of all movers to all voids.

    The order is found by a topological sort of the precedence graph (a mover is picked after
    every mover above it; a void is filled after every void below it).  A cycle means the
    assignment has no feasible order (the paper's deadlock, Fig. 5); the sequence is then
    returned in mover order with ``feasible=False``.
    """
    m, v = movers(cols), voids(cols)
    if len(m) == 0:
        return GosResult(pack_sequence([], [], [], cols.z_max), 0)
    if len(m) > GOS_MAX_PAIRS:
        raise PlanError(
            f"GOS on {len(m):,} pairs needs a {len(m):,}² cost matrix ({8 * len(m) ** 2 / 1e9:.1f} GB); "
            f"the limit is {GOS_MAX_PAIRS:,} pairs — use opt (the same cost, by a column flow), los, gss or rss"
        )
    r, c = linear_sum_assignment(cost_matrix_f64(m, v, cols.z_max))  # one float64 n × n matrix
    p, q = m[r], v[c]
    levels = _order_levels(p, q)
    costs = pair_costs(p, q, cols.z_max)
    bound = int(costs.sum())
    if levels is None:
        return GosResult(Sequence(p, q, np.ones(len(p), dtype=np.int64), costs, feasible=False), bound)
    order = np.lexsort((np.arange(len(p)), levels))
    seq = Sequence(p[order], q[order], levels[order] + 1, costs[order])
    return GosResult(seq, bound)


def _order_levels(picks: IntArray, places: IntArray) -> IntArray | None:
    """Dependency level of each move (0 = no predecessor), or None if the graph has a cycle."""
    n = len(picks)
    succ: list[list[int]] = [[] for _ in range(n)]
    indeg = np.zeros(n, dtype=np.int64)
    # movers in one column: the upper one (larger k) goes first
    for cells, top_first in ((picks, True), (places, False)):
        key = np.lexsort((-cells[:, 2] if top_first else cells[:, 2], cells[:, 1], cells[:, 0]))
        sc = cells[key]
        same = (sc[1:, 0] == sc[:-1, 0]) & (sc[1:, 1] == sc[:-1, 1])
        for a, b in zip(key[:-1][same].tolist(), key[1:][same].tolist(), strict=True):
            succ[a].append(b)
            indeg[b] += 1
    level = np.zeros(n, dtype=np.int64)
    queue = deque(np.nonzero(indeg == 0)[0].tolist())
    seen = 0
    while queue:
        a = queue.popleft()
        seen += 1
        for b in succ[a]:
            level[b] = max(level[b], level[a] + 1)
            indeg[b] -= 1
            if indeg[b] == 0:
                queue.append(b)
    return level if seen == n else None
