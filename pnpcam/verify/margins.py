"""The profile's margins, checked for every sideways motion of a whole program at once.

A profile with overlapped motion (``motion.clearance_mode = "overlap"``) promises more than
an exact miss: while the tip moves sideways, every column the moving body's footprint *grown
by* ``motion.side_margin_mm`` meets stays ``motion.clearance_margin_mm`` below the body (the
carried cube's bottom, or the empty gripper's tip), the requirement capped at the clearance
plane ``motion.clearance_mm``.  Exempt are the two columns a travel joins (the column of the
vacuum switch before it and of the one after it, where the tip leaves and reaches the part
vertically) and vertical motion (a lift or an approach: a part rises out of its neighbours and
settles between them).  A real part does not slide face to face past a column or skim its top:
this is what keeps it clear of a neighbour a little out of place, a part hanging a little
askew in the cup, a column a little taller than its cells.  The lower bound on machine time
(:mod:`pnpcam.timing.bound`) counts exactly these margins, so it bounds every program that
passes this check.

The test is exact over each straight segment, like :mod:`pnpcam.verify.sweep`: per column the
parameter interval where the grown footprint overlaps its square is the intersection of two
slabs, and the tip's height is linear in the parameter, so its least value there is at one
end.  Faces of the grown footprint may touch, and heights may fall short, by
:data:`~pnpcam.geometry.MARGIN_TOL_MM` (the written coordinates are rounded).  During the dry
run :class:`MarginLog` records each sideways segment and each change of the world; at the end
every segment is tested against the heights of its own moment at once (numpy, in chunks).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from pnpcam.geometry import MARGIN_TOL_MM, HeightLog, slabs
from pnpcam.verify.world import GridGeometry

Point = tuple[float, float, float]
CHUNK = 1 << 20  # candidate (segment, column) pairs tested per numpy pass


@dataclass(frozen=True)
class Margins:
    """The profile's margins (mm): ``side_mm`` beside the footprint, ``clear_mm`` below the
    body, the tip's requirement capped at ``cap_mm`` (the clearance plane)."""

    side_mm: float
    clear_mm: float
    cap_mm: float


@dataclass(frozen=True)
class MarginMiss:
    """A sideways segment that comes within the margins of a column.

    Attributes:
        line: 1-based program line; move: the move marker in force (or None).
        carrying: a part hangs below the tip.
        column: ``(i, j)`` grid column; height: its height in cells at that moment.
        gap_mm: how far the body's lowest point passes above the column's top (negative: below
            it, beside the column) where the grown footprint meets it.
    """

    line: int
    move: int | None
    carrying: bool
    column: tuple[int, int]
    height: int
    gap_mm: float


@dataclass
class MarginLog:
    """What the dry run records for the margin check: ``top0`` (``int64 (nx, ny)`` column
    heights in cells at the start), then sideways segments and world changes in program order."""

    top0: npt.NDArray[np.int64]
    seg: list[tuple[float, float, float, float, float, float, float]] = field(default_factory=list)  # a, b, carrying
    where: list[tuple[int, int]] = field(default_factory=list)  # (line, move or 0) of each segment
    travel: list[int] = field(default_factory=list)  # how many world changes came before each segment
    changes: list[tuple[int, int, int]] = field(default_factory=list)  # (i, j, ±1) of each world change

    def motion(self, line: int, move: int | None, a: Point, b: Point, carrying: bool) -> None:
        """A straight motion from tip ``a`` to tip ``b`` (mm); only sideways ones are kept."""
        if abs(b[0] - a[0]) < 1e-9 and abs(b[1] - a[1]) < 1e-9:
            return
        self.seg.append((*a, *b, 1.0 if carrying else 0.0))
        self.where.append((line, move or 0))
        self.travel.append(len(self.changes))

    def change(self, column: tuple[int, int], delta: int) -> None:
        """Column ``column`` lost (``delta = -1``) or gained (``+1``) a part."""
        self.changes.append((column[0], column[1], delta))

    def misses(self, geom: GridGeometry, m: Margins) -> list[MarginMiss]:
        """The first column (in the direction of motion) each recorded segment comes within the
        margins of, in program order."""
        if not self.seg:
            return []
        s = np.asarray(self.seg, dtype=np.float64)
        travel = np.asarray(self.travel, dtype=np.intp)
        ch = np.asarray(self.changes, dtype=np.int64).reshape(-1, 3)
        log = HeightLog(self.top0, ch[:, :2].astype(np.intp), ch[:, 2])
        # the columns a travel joins: the one changed before it and the one changed after it
        joined = np.full((len(ch) + 1, 2, 2), -1, dtype=np.intp)
        joined[1:, 0] = ch[:, :2]
        joined[:-1, 1] = ch[:, :2]
        found: dict[int, tuple[float, int, int, int, float]] = {}
        bounds = _blocks(s, geom, m, self.top0.shape)
        sizes = np.maximum(bounds[:, 1] - bounds[:, 0] + 1, 0) * np.maximum(bounds[:, 3] - bounds[:, 2] + 1, 0)
        start = 0
        while start < len(s):
            stop = start + 1 + int(np.searchsorted(np.cumsum(sizes[start:]), CHUNK, side="right"))
            stop = min(stop, len(s))
            _test(s, travel, bounds, sizes, start, stop, log, joined, geom, m, found)
            start = stop
        out = []
        for k in sorted(found):
            _, i, j, h, gap = found[k]
            line, move = self.where[k]
            out.append(MarginMiss(line, move or None, bool(s[k, 6]), (i, j), h, gap))
        return out


def _half(s: npt.NDArray[np.float64], geom: GridGeometry, m: Margins) -> npt.NDArray[np.float64]:
    """The grown footprint's half-width of each segment (the carried cube's or the gripper's)."""
    return np.where(s[:, 6] > 0, geom.part_mm / 2, geom.gripper_half_mm) + m.side_mm - MARGIN_TOL_MM


def _blocks(s: npt.NDArray[np.float64], geom: GridGeometry, m: Margins, shape: tuple[int, ...]) -> npt.NDArray[np.intp]:
    """Per segment the block of columns ``(i0, i1, j0, j1)`` its grown footprint can meet."""
    p, o = geom.part_mm, geom.origin_mm
    half = _half(s, geom, m)
    out = np.empty((len(s), 4), dtype=np.intp)
    for axis, (lo_col, hi_col), n in ((0, (0, 1), shape[0]), (1, (2, 3), shape[1])):
        lo = np.minimum(s[:, axis], s[:, 3 + axis]) - half
        hi = np.maximum(s[:, axis], s[:, 3 + axis]) + half
        out[:, lo_col] = np.maximum(np.floor((lo - o[axis]) / p), 0)
        out[:, hi_col] = np.minimum(np.floor((hi - o[axis]) / p), n - 1)
    return out


def _test(s: npt.NDArray[np.float64], travel: npt.NDArray[np.intp], bounds: npt.NDArray[np.intp],
          sizes: npt.NDArray[np.intp], start: int, stop: int, log: HeightLog, joined: npt.NDArray[np.intp],
          geom: GridGeometry, m: Margins, found: dict[int, tuple[float, int, int, int, float]]) -> None:
    """Test segments ``start:stop`` against every column of their blocks; the first miss of
    each goes into ``found`` (segment -> (t, i, j, height, gap_mm))."""
    p, o = geom.part_mm, geom.origin_mm
    n = sizes[start:stop]
    if not n.sum():
        return
    k = np.repeat(np.arange(start, stop), n)
    local = np.arange(len(k)) - np.repeat(np.cumsum(n) - n, n)
    b = bounds[k]
    nj = b[:, 3] - b[:, 2] + 1
    ii = b[:, 0] + local // nj
    jj = b[:, 2] + local % nj
    h = log.at(travel[k], ii, jj)
    own = joined[travel[k]]
    keep = (h > 0) & ~((ii == own[:, 0, 0]) & (jj == own[:, 0, 1])) & ~((ii == own[:, 1, 0]) & (jj == own[:, 1, 1]))
    k, ii, jj, h = k[keep], ii[keep], jj[keep], h[keep]
    seg = s[k]
    half = _half(seg, geom, m)
    t0 = np.zeros(len(k))
    t1 = np.ones(len(k))
    for axis, idx in ((0, ii), (1, jj)):
        lo = o[axis] + idx * p - half
        u0, u1 = slabs(seg[:, axis], seg[:, 3 + axis] - seg[:, axis], lo, lo + p + 2 * half)
        t0 = np.maximum(t0, u0)
        t1 = np.minimum(t1, u1)
    dz = seg[:, 5] - seg[:, 2]
    z_tip = np.minimum(seg[:, 2] + t0 * dz, seg[:, 2] + t1 * dz)
    below = np.where(seg[:, 6] > 0, p, 0.0)
    top = o[2] + h * p
    req = np.minimum(top + below + m.clear_mm, m.cap_mm)
    miss = (t0 < t1) & (z_tip < req - MARGIN_TOL_MM)
    for idx in np.nonzero(miss)[0].tolist():
        key = int(k[idx])
        cand = (float(t0[idx]), int(ii[idx]), int(jj[idx]), int(h[idx]), float(z_tip[idx] - below[idx] - top[idx]))
        if key not in found or cand[0] < found[key][0]:
            found[key] = cand
