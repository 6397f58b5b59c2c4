"""The lowest height any carried part, and any empty gripper, must reach between two columns (pure).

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

The empty gripper is a body too: a square footprint of half-width ``w/2`` at the tip, reaching
up; the verifier lets it pass a column only where its footprint misses the column's square
shrunk by ``tol`` or the tip is at most ``tol`` below the column's top.  When ``w/2 > tol``,
a footprint centred anywhere in a column's closed square meets that shrunk square (it reaches
more than ``tol`` into it from any point of the closed square), so the same chain argument
holds with ``top - tol``: every safe empty path from a seat to the next pick reaches at least
the bottleneck height of the 4-connected column paths between them, with the heights after
the place and before the pick (:func:`travel_levels`).  With ``w/2 <= tol`` the gripper may
slip between two columns and only its ends count.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy import ndimage

I64 = npt.NDArray[np.int64]
_CROSS = ndimage.generate_binary_structure(2, 1)  # 4-connected


def _bottleneck(h: I64, pi: int, pj: int, qi: int, qj: int) -> int:
    """Least level ``L`` (cells) such that the columns ``(pi, pj)`` and ``(qi, qj)`` of the
    padded heights ``h`` are joined by a 4-connected path of columns no higher than ``L``."""
    lo = max(int(h[pi, pj]), int(h[qi, qj]))
    # two 4-connected paths (x then y, y then x): the bottleneck is at most the lower one's top
    i0, i1 = min(pi, qi), max(pi, qi)
    j0, j1 = min(pj, qj), max(pj, qj)
    hi = min(max(int(h[i0 : i1 + 1, pj].max()), int(h[qi, j0 : j1 + 1].max())),
             max(int(h[pi, j0 : j1 + 1].max()), int(h[i0 : i1 + 1, qj].max())))
    first = True
    while lo < hi:  # invariant: the level hi joins them, every level below lo does not
        # the least level first: where a way round exists (often beside the grid, through the
        # ring of empty columns) it is the answer, found with one labelling instead of log2 of the span
        mid, first = (lo if first else (lo + hi) // 2), False
        lab, _ = ndimage.label(h <= mid, _CROSS)
        if lab[pi, pj] == lab[qi, qj]:
            hi = mid
        else:
            lo = mid + 1
    return lo


def travel_levels(h0: I64, picks: I64, places: I64) -> tuple[I64, I64]:
    """Per move, the bottleneck levels (cells) of its two travels, with the heights of that moment.

    Args:
        h0: ``int64 (nx, ny)`` column heights (cells) before the first move.
        picks, places: ``int64 (n, ≥2)`` cells of each move, in program order.

    Returns:
        ``(carried, empty)``: ``int64 (n,)``, the least level ``L`` joining each move's pick and
        place column by a 4-connected path of columns no higher than ``L``, with the heights
        after the pick; ``int64 (n - 1,)`` (empty when ``n < 2``), the same between move ``m``'s
        place and move ``m + 1``'s pick, with the heights after the place.  Each is at least both
        end columns' heights.
    """
    nx, ny = h0.shape
    h = np.zeros((nx + 2, ny + 2), dtype=np.int64)  # a ring of empty columns round the grid
    h[1:-1, 1:-1] = h0
    n = len(picks)
    carried = np.empty(n, dtype=np.int64)
    empty = np.empty(max(n - 1, 0), dtype=np.int64)
    pk = (picks[:, :2] + 1).tolist()
    pc = (places[:, :2] + 1).tolist()
    for m in range(n):
        (pi, pj), (qi, qj) = pk[m], pc[m]
        h[pi, pj] -= 1
        carried[m] = _bottleneck(h, pi, pj, qi, qj)
        h[qi, qj] += 1
        if m + 1 < n:
            empty[m] = _bottleneck(h, qi, qj, pk[m + 1][0], pk[m + 1][1])
    return carried, empty


def pass_levels(h0: I64, picks: I64, places: I64) -> I64:
    """The carried levels of :func:`travel_levels`: per move, the least level ``L`` (cells) such
    that pick and place column are joined by a 4-connected path of columns no higher than
    ``L``, with the heights after the pick, ``int64 (n,)``."""
    return travel_levels(h0, picks, places)[0]


def corner_levels(h: I64) -> I64:
    """Per grid corner of the padded heights ``h`` (``(a, b)``: the corner at the min x, min y of
    padded column ``(a, b)``), the highest of the (up to) four columns round it,
    ``int64 (nx + 1, ny + 1)`` for ``h`` of shape ``(nx, ny)``."""
    pp = np.pad(h, 1)  # (only corners of real columns matter; the outer ring is empty)
    return np.maximum(np.maximum(pp[:-1, :-1], pp[1:, :-1]), np.maximum(pp[:-1, 1:], pp[1:, 1:]))


def _margin_level(hh: I64, c: I64, s: tuple[int, int], t: tuple[int, int]) -> tuple[int, int, int]:
    """The least level (cells) a body that always meets the four columns round its nearest grid
    corner must pass between columns ``s`` and ``t`` of the padded heights ``hh`` with corner
    levels ``c`` (:func:`corner_levels`; both with the two own columns left out, see
    :func:`margin_levels`): the highest neighbour of either end (the body meets all eight as
    soon as it moves off the centre) and the bottleneck of the 4-connected corner paths from a
    corner of ``s`` to one of ``t``; and the highest neighbour of ``s`` and of ``t``."""
    at_s, at_t = int(hh[s[0] - 1 : s[0] + 2, s[1] - 1 : s[1] + 2].max()), int(hh[t[0] - 1 : t[0] + 2, t[1] - 1 : t[1] + 2].max())
    lo = max(at_s, at_t)
    # the corners of column (i, j) of hh are (i .. i + 1, j .. j + 1) of c; the two L-shaped
    # corner paths from the start's low corner to the end's bound the bottleneck from above
    (si, sj), (ti, tj) = s, t
    i0, i1 = min(si, ti), max(si, ti) + 1
    j0, j1 = min(sj, tj), max(sj, tj) + 1
    hi = min(max(int(c[i0 : i1 + 1, sj].max()), int(c[ti, j0 : j1 + 1].max())),
             max(int(c[si, j0 : j1 + 1].max()), int(c[i0 : i1 + 1, tj].max())))
    if hi <= lo:
        return lo, at_s, at_t
    src = [(si + di, sj + dj) for di in (0, 1) for dj in (0, 1)]
    dst = [(ti + di, tj + dj) for di in (0, 1) for dj in (0, 1)]

    def joined(level: int) -> bool:
        lab, _ = ndimage.label(c <= level, _CROSS)
        a = {int(lab[q]) for q in src} - {0}
        return bool(a & ({int(lab[q]) for q in dst} - {0}))

    first = True
    while lo < hi:  # invariant: the level hi joins them, every level below lo does not
        # the least level first: where a way round exists (often beside the grid, through the
        # ring of empty columns) it is the answer, found with one labelling instead of log2 of the span
        mid, first = (lo if first else (lo + hi) // 2), False
        if joined(mid):
            hi = mid
        else:
            lo = mid + 1
    return lo, at_s, at_t


class MarginLevels(NamedTuple):
    """:func:`margin_levels`: ``carried`` ``int64 (n,)`` and ``empty`` ``int64 (n - 1,)`` levels
    (cells) of each move's two travels, and ``carried_ends`` ``int64 (n, 2)``, ``empty_ends``
    ``int64 (n - 1, 2)``: the highest neighbour of the travel's start and of its end column (the
    body meets all eight while it is off the centre, so it leaves and reaches the centre
    vertically above them)."""

    carried: I64
    empty: I64
    carried_ends: I64
    empty_ends: I64


def margin_levels(h0: I64, picks: I64, places: I64) -> MarginLevels:
    """The travel levels of a body grown by a side margin wider than a part (pure).

    pnpcam's overlapped toolpath keeps every column the moving body's footprint, grown by
    ``side_margin_mm`` on every side, meets ``clearance_margin_mm`` below the body (the start
    and end columns without margin, the vertical lift and approach at the two ends excepted).  A
    footprint of half-width more than ``p / 2`` centred anywhere meets the four columns round
    its nearest grid corner; as the tip moves, the nearest corner changes to a 4-adjacent one
    (at a cell centre the footprint meets all nine columns round it, so the chain of corners can
    be taken 4-connected), and as soon as it leaves the centre of its start column it meets all
    eight neighbours, and likewise just before it reaches the centre of the end column.  So the
    body passes at least the level of :func:`_margin_level` (the own columns left out: their
    requirement has no margin and is at most the ends).

    Args as :func:`travel_levels`; returns :class:`MarginLevels`, a level 0 means no column
    with a margin is met.
    """
    nx, ny = h0.shape
    h = np.zeros((nx + 2, ny + 2), dtype=np.int64)
    h[1:-1, 1:-1] = h0
    n = len(picks)
    carried = np.zeros((n, 3), dtype=np.int64)
    empty = np.zeros((max(n - 1, 0), 3), dtype=np.int64)
    pk = [(int(i) + 1, int(j) + 1) for i, j in picks[:, :2].tolist()]
    pc = [(int(i) + 1, int(j) + 1) for i, j in places[:, :2].tolist()]
    c = corner_levels(h)

    def level(a: tuple[int, int], b: tuple[int, int]) -> tuple[int, int, int]:
        if a == b:
            return 0, 0, 0
        keep = h[a], h[b]
        corners_a = c[a[0] : a[0] + 2, a[1] : a[1] + 2].copy()  # both saved before either changes
        corners_b = c[b[0] : b[0] + 2, b[1] : b[1] + 2].copy()
        h[a] = h[b] = 0  # the own columns: no margin
        _refresh(h, c, a)
        _refresh(h, c, b)
        out = _margin_level(h, c, a, b)
        h[a], h[b] = keep
        c[a[0] : a[0] + 2, a[1] : a[1] + 2] = corners_a  # the corner levels as they were
        c[b[0] : b[0] + 2, b[1] : b[1] + 2] = corners_b
        return out

    for m in range(n):
        h[pk[m]] -= 1
        _refresh(h, c, pk[m])
        carried[m] = level(pk[m], pc[m])
        h[pc[m]] += 1
        _refresh(h, c, pc[m])
        if m + 1 < n:
            empty[m] = level(pc[m], pk[m + 1])
    return MarginLevels(carried[:, 0], empty[:, 0], carried[:, 1:], empty[:, 1:])


def margin_level(h: I64, s: tuple[int, int], t: tuple[int, int]) -> int:
    """One travel's level of :func:`margin_levels`, from scratch: between columns ``s`` and ``t``
    (cells ``(i, j)``) of the heights ``h`` (``int64 (nx, ny)`` cells) of that moment."""
    if s == t:
        return 0
    hh = np.pad(h.astype(np.int64), 1)
    a, b = (s[0] + 1, s[1] + 1), (t[0] + 1, t[1] + 1)
    hh[a] = hh[b] = 0
    return _margin_level(hh, corner_levels(hh), a, b)[0]


def _refresh(h: I64, c: I64, col: tuple[int, int]) -> None:
    """Recompute the four corner levels ``c`` round column ``col`` of the padded heights ``h``
    (:func:`corner_levels`) after that column changed."""
    i, j = col  # inside the ring of empty columns: its 3 × 3 block is in the array
    (w00, w01, w02), (w10, w11, w12), (w20, w21, w22) = h[i - 1 : i + 2, j - 1 : j + 2].tolist()
    c[i : i + 2, j : j + 2] = ((max(w00, w10, w01, w11), max(w01, w11, w02, w12)),
                               (max(w10, w20, w11, w21), max(w11, w21, w12, w22)))
