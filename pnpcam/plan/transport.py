"""Min-cost flow on the 4-connected grid of columns (LEMON's network simplex through
``pylmcf``).

L1 distance is the shortest-path length on the 4-connected grid, so moving parts between
columns at L1 cost is one min-cost flow on that grid (≈ 4·NX·NY unit-cost arcs) instead of a
dense columns × columns transport.  The network simplex solves it in integers (no LP, no
vertex rounding); the values equal the HiGHS network LP of 0.2.0 (tested).  Measured on the
207 × 200 grid of starfish -> eiger at 250,000 parts: 0.6–0.8 s against 6.3 s for OR-Tools'
cost-scaling ``min_cost_flow`` and ~21 s for the HiGHS LP (docs/benchmarks.md).
:func:`decompose` splits the optimal flow into source→sink amounts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pylmcf

from pnpcam.errors import PlanError
from pnpcam.voxel.grid import IntArray

#: flows on more arcs than this, or carrying more than :data:`JIT_STEPS` part-steps, are
#: decomposed by the compiled kernel (numba), smaller ones in Python (no numba import for
#: small jobs; both walk the same paths, tested)
JIT_ARCS = 16384

#: ... the Python walk costs about a µs per part-step: a LOS stage of starfish -> eiger at
#: 250,000 parts carries ~1.6 M on fewer than JIT_ARCS arcs (6.4 s of Python over its stages);
#: paper-size jobs carry under 20,000
JIT_STEPS = 2**17

#: LEMON's pivot rule: the candidate list was the fastest of LEMON's rules on the 250,000-part
#: grids (0.60 s against 0.82 s for the block search on starfish -> eiger)
PIVOT_RULE = "candidate_list"


@dataclass(frozen=True)
class GridGraph:
    """The directed 4-connected grid of ``NX × NY`` columns (node ``i·NY + j``).

    Attributes:
        shape: ``(NX, NY)``.
        tails, heads: ``int64 (m,)`` arc ends, both directions of every neighbour pair.
        costs: ``int64 (m,)`` arc lengths in columns: 1 on the full grid; on a Hanan grid
            (:func:`grid_graph` with coordinates) the gap between the neighbouring lines.
    """

    shape: tuple[int, int]
    tails: IntArray
    heads: IntArray
    costs: IntArray


def grid_graph(nx: int, ny: int, xs: IntArray | None = None, ys: IntArray | None = None) -> GridGraph:
    """The 4-connected grid graph of ``nx × ny`` columns, or with ``xs`` / ``ys`` (sorted
    ``int64 (nx,)`` / ``(ny,)`` column coordinates) the Hanan grid on those lines: node
    ``(a, b)`` stands for column ``(xs[a], ys[b])`` and an arc costs the gap it spans.

    The Hanan grid of a set of points keeps their L1 distances as shortest paths (a monotone
    staircase between two of them runs on their own lines), so a transport between them is
    the same min-cost flow on it, on fewer nodes where the points leave lines empty.
    """
    node = np.arange(nx * ny, dtype=np.int64).reshape(nx, ny)
    dx = np.diff(xs).astype(np.int64) if xs is not None else np.ones(max(nx - 1, 0), dtype=np.int64)
    dy = np.diff(ys).astype(np.int64) if ys is not None else np.ones(max(ny - 1, 0), dtype=np.int64)
    tails, heads, costs = [], [], []
    for (a, b), gap in (((node[:-1, :], node[1:, :]), np.repeat(dx, ny)), ((node[:, :-1], node[:, 1:]), np.tile(dy, nx))):
        tails += [a.ravel(), b.ravel()]
        heads += [b.ravel(), a.ravel()]
        costs += [gap, gap]
    return GridGraph((nx, ny), np.concatenate(tails), np.concatenate(heads), np.concatenate(costs))


def solve(g: GridGraph, supply: IntArray, extra_tails: IntArray | None = None, extra_heads: IntArray | None = None,
          extra_caps: IntArray | None = None, extra_costs: IntArray | None = None,
          n_extra_nodes: int = 0) -> IntArray:
    """Optimal flow: ``int64`` per arc (the grid arcs first, then the extra ones); its cost is
    ``(flow * costs).sum()`` (on the full grid alone: ``flow.sum()``).

    ``supply`` is ``int64 (NX·NY + n_extra_nodes,)`` (> 0 supply, < 0 demand, summing to at
    most 0: every supply is shipped, demands beyond it may go unmet — LEMON's ``GEQ`` type);
    grid arcs cost ``g.costs`` per part (1 on the full grid) and are uncapacitated; extra arcs (to or from the extra nodes
    ``NX·NY …``) have the capacities and costs given.
    """
    m = len(g.tails)
    total = int(np.abs(supply).sum()) // 2 + 1
    tails, heads = g.tails, g.heads
    caps, costs = np.full(m, total, dtype=np.int64), g.costs
    if extra_tails is not None and extra_heads is not None and extra_caps is not None and extra_costs is not None:
        tails, heads = np.concatenate([tails, extra_tails]), np.concatenate([heads, extra_heads])
        caps, costs = np.concatenate([caps, extra_caps]), np.concatenate([costs, extra_costs])
    n_nodes = g.shape[0] * g.shape[1] + n_extra_nodes
    order = np.lexsort((heads, tails))  # pylmcf takes the arcs sorted by (tail, head)
    graph = pylmcf.Graph(n_nodes, tails[order].astype(np.int32), heads[order].astype(np.int32))
    graph.set_node_supply(np.ascontiguousarray(supply, dtype=np.int64))
    graph.set_edge_capacities(caps[order])
    graph.set_edge_costs(costs[order])
    graph.set_pivot_rule(PIVOT_RULE)
    try:
        graph.solve()
    except (RuntimeError, ValueError) as e:
        raise PlanError(f"the column min-cost flow failed ({e}); please report this input") from e
    flows = np.empty(len(tails), dtype=np.int64)
    flows[order] = graph.result()
    return flows


def decompose(f: IntArray, t: IntArray, h: IntArray, supply: IntArray) -> tuple[IntArray, IntArray, IntArray]:
    """Split a flow ``f`` on arcs ``t -> h`` with node ``supply`` into paths: ``(s, v, amount)``
    ``int64`` node arrays, sorted by ``(s, v)``, ``amount[r]`` units from ``s[r]`` to ``v[r]``.

    Positive-cost arcs only (no flow cycles), so each path walk ends at a demand node.  Flows
    on more than :data:`JIT_ARCS` arcs or of more than :data:`JIT_STEPS` part-steps are walked
    by the compiled kernel
    (:func:`pnpcam.plan.kernels.decompose_paths`, the same walks).
    """
    if int(np.count_nonzero(f)) > JIT_ARCS or int(f.sum()) > JIT_STEPS:
        from pnpcam.plan.kernels import decompose_paths  # numba: only for flows this large

        ws, wv, wa = decompose_paths(f, t, h, supply)
        if int(wa.sum()) != int(supply[supply > 0].sum()):
            raise PlanError("column flow decomposition failed (flow not conserved)")
        key = ws * len(supply) + wv
        order = np.argsort(key, kind="stable")
        key = key[order]
        first = np.r_[True, key[1:] != key[:-1]] if len(key) else np.zeros(0, dtype=bool)
        starts = np.nonzero(first)[0]
        amounts = np.add.reduceat(wa[order], starts) if len(starts) else np.zeros(0, dtype=np.int64)
        return ws[order][starts], wv[order][starts], amounts.astype(np.int64)
    out_edges: dict[int, list[int]] = {}
    for e in np.nonzero(f > 0)[0].tolist():
        out_edges.setdefault(int(t[e]), []).append(e)
    flow = f.tolist()
    head = h.tolist()
    remaining = supply.tolist()  # >0 supply left, <0 demand left
    pairs: dict[tuple[int, int], int] = {}
    for s in np.nonzero(supply > 0)[0].tolist():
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
                v = head[e]
            amount = min(remaining[s], -remaining[v], min(flow[e] for e in path))
            for e in path:
                flow[e] -= amount
            remaining[s] -= amount
            remaining[v] += amount
            pairs[(s, v)] = pairs.get((s, v), 0) + amount
    keys = sorted(pairs)
    src = np.array([a for a, _ in keys], dtype=np.int64)
    dst = np.array([b for _, b in keys], dtype=np.int64)
    return src, dst, np.array([pairs[k] for k in keys], dtype=np.int64)
