"""The lowest height any carried part must reach between its pick and its seat (pure).

The verifier (:mod:`pnpcam.verify.sweep`) lets the carried cube (edge ``p``, centred under
the tip) pass a column only with its lowest point at most ``tol`` below the column's top.
Wherever the tip is, its ``(x, y)`` lies in the closed square of at least one column (or
outside the grid, where nothing stands), and the cube's footprint overlaps every such column by
at least ``p / 2 > tol`` on both axes, so the tip is then at least ``top + p - tol`` high over
it.  The tip's horizontal path is continuous, so the squares it visits form a chain of columns
in which consecutive ones share an edge or a corner; at a corner the tip is in all four
squares at once, so the chain always contains a 4-connected one.  Hence the highest point of
*any* safe carried path is at least the *bottleneck* (minimax) height of the 4-connected
paths between the two columns over the heights of that moment (the grid padded with empty
columns: a path may leave the grid).  Computed per move by bisection on the level with
``scipy.ndimage.label`` (the levels are the integer column heights).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import ndimage

I64 = npt.NDArray[np.int64]


def pass_levels(h0: I64, picks: I64, places: I64) -> I64:
    """Per move, the least level ``L`` (cells) such that pick and place column are joined by a
    4-connected path of columns no higher than ``L``, with the heights after the pick.

    Args:
        h0: ``int64 (nx, ny)`` column heights (cells) before the first move.
        picks, places: ``int64 (n, ≥2)`` cells of each move, in program order.

    Returns:
        ``int64 (n,)``: the bottleneck level of each move (at least both end columns' heights).
    """
    nx, ny = h0.shape
    h = np.zeros((nx + 2, ny + 2), dtype=np.int64)  # a ring of empty columns round the grid
    h[1:-1, 1:-1] = h0
    out = np.empty(len(picks), dtype=np.int64)
    for m, (pc, qc) in enumerate(zip(picks[:, :2].tolist(), places[:, :2].tolist(), strict=True)):
        pi, pj = pc[0] + 1, pc[1] + 1
        qi, qj = qc[0] + 1, qc[1] + 1
        h[pi, pj] -= 1
        lo = max(int(h[pi, pj]), int(h[qi, qj]))
        # two 4-connected paths (x then y, y then x): the bottleneck is at most the lower one's top
        i0, i1 = min(pi, qi), max(pi, qi)
        j0, j1 = min(pj, qj), max(pj, qj)
        hi = min(max(int(h[i0 : i1 + 1, pj].max()), int(h[qi, j0 : j1 + 1].max())),
                 max(int(h[pi, j0 : j1 + 1].max()), int(h[i0 : i1 + 1, qj].max())))
        while lo < hi:  # invariant: the level hi joins them, every level below lo does not
            mid = (lo + hi) // 2
            lab, _ = ndimage.label(h <= mid)
            if lab[pi, pj] == lab[qi, qj]:
                hi = mid
            else:
                lo = mid + 1
        out[m] = lo
        h[qi, qj] += 1
    return out
