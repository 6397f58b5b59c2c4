"""Every motion of a whole program against the heights of its own moment, at once: the exact
sweep (no part or gripper passes through a column) and the profile's margins.

**Sweep.** The test of :func:`pnpcam.verify.sweep.sweep_hit`, for many segments in one numpy
pass: a segment *hits* a column when, somewhere along it, the moving body's footprint meets the
column's square shrunk by the tolerance and its lowest point is more than the tolerance below
the column's top; the first column entered (least parameter, then grid order) is reported.

**Margins.** Every profile (each ``motion.clearance_mode``: fixed, adaptive, overlap) promises
more than an exact miss: while the tip moves sideways, every column the moving body's footprint
*grown by* ``motion.side_margin_mm`` meets stays ``motion.clearance_margin_mm`` below the body
(the carried cube's bottom, or the empty gripper's tip), the requirement capped at the
clearance plane ``motion.clearance_mm``.  Exempt are the two columns a travel joins (the column
of the vacuum switch before it and of the one after it, where the tip leaves and reaches the
part vertically) and vertical motion (a lift or an approach: a part rises out of its
neighbours and settles between them).  A real part does not slide face to face past a column
or skim its top: the margins keep it clear of a neighbour a little out of place, a part
hanging a little askew in the cup, a column a little taller than its cells.  The lower bound
on machine time (:mod:`pnpcam.timing.bound`) counts exactly these margins, so it bounds every
program that passes.  Faces of the grown footprint may touch, and heights fall short, by
:data:`~pnpcam.geometry.MARGIN_TOL_MM` (the written coordinates are rounded).

Both tests are exact over each straight segment: per column the parameter interval where the
footprint overlaps its square is the intersection of two slabs, and the tip's height is linear
in the parameter, so its least value there is at one end.  During the dry run
:class:`SegmentLog` records the segments to test and every change of the world; at the end
each is tested against the heights of its moment (:class:`~pnpcam.geometry.HeightLog`), every
candidate column of every segment at once, in chunks of :data:`CHUNK` pairs.
"""

from __future__ import annotations

from array import array
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from pnpcam.geometry import MARGIN_TOL_MM, HeightLog, slabs
from pnpcam.verify.world import GridGeometry

Point = tuple[float, float, float]
F64 = npt.NDArray[np.float64]
IP = npt.NDArray[np.intp]
CHUNK = 1 << 18  # candidate (segment, column) pairs tested per numpy pass
Low = Callable[[F64, F64, IP], npt.NDArray[np.bool_]]  # (tip z, column top, segment) -> too low


@dataclass(frozen=True)
class Margins:
    """The profile's margins (mm): ``side_mm`` beside the footprint, ``clear_mm`` below the
    body, the tip's requirement capped at ``cap_mm`` (the clearance plane)."""

    side_mm: float
    clear_mm: float
    cap_mm: float


@dataclass(frozen=True)
class Hit:
    """A segment that sweeps through a column: ``line`` (1-based), ``move`` marker in force (or
    None), whether a part was carried, and the top cell ``(i, j, k)`` of the first column hit."""

    line: int
    move: int | None
    carrying: bool
    cell: tuple[int, int, int]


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
class SegmentLog:
    """What the dry run records: ``top0`` (``int64 (nx, ny)`` column heights in cells at the
    start), then, in program order, the segments to test and each change of the world."""

    top0: npt.NDArray[np.int64]
    # flat typed buffers (a program may have millions of segments): per segment 7 doubles
    # (a, b, carrying), its line and move (0: none), how many world changes came before it
    seg: array[float] = field(default_factory=lambda: array("d"))
    where: array[int] = field(default_factory=lambda: array("q"))
    travel: array[int] = field(default_factory=lambda: array("q"))
    sweep: array[int] = field(default_factory=lambda: array("q"))  # the segments to sweep
    sideways: array[int] = field(default_factory=lambda: array("q"))  # the segments to hold to the margins
    changes: list[tuple[int, int, int]] = field(default_factory=list)  # (i, j, height change) of each world change

    def motion(self, line: int, move: int | None, a: Point, b: Point, carrying: bool, sweep: bool,
               margins: bool) -> None:
        """A straight motion from tip ``a`` to tip ``b`` (mm), to be swept (``sweep``) and held to
        the margins (``margins``; only sideways motion is)."""
        margins = margins and (abs(b[0] - a[0]) >= 1e-9 or abs(b[1] - a[1]) >= 1e-9)
        if not (sweep or margins):
            return
        k = len(self.travel)
        self.seg.extend((*a, *b, 1.0 if carrying else 0.0))
        self.where.extend((line, move or 0))
        self.travel.append(len(self.changes))
        if sweep:
            self.sweep.append(k)
        if margins:
            self.sideways.append(k)

    def change(self, column: tuple[int, int], delta: int) -> None:
        """Column ``column``'s height changed by ``delta`` cells (a part taken or set down; more
        than one where the column has a gap)."""
        self.changes.append((column[0], column[1], delta))

    def _log(self) -> HeightLog:
        ch = np.asarray(self.changes, dtype=np.int64).reshape(-1, 3)
        return HeightLog(self.top0, ch[:, :2].astype(np.intp), ch[:, 2])

    def _chosen(self, which: array[int]) -> tuple[IP, F64, IP]:
        """The segments listed in ``which``: their indices, ``float64 (k, 7)`` rows and travels."""
        idx = np.frombuffer(which, dtype=np.int64).astype(np.intp)
        s = np.frombuffer(self.seg, dtype=np.float64).reshape(-1, 7)[idx]
        return idx, s, np.frombuffer(self.travel, dtype=np.int64).astype(np.intp)[idx]

    def _where(self, k: int) -> tuple[int, int | None]:
        """Line and move (or None) of segment ``k``."""
        return self.where[2 * k], self.where[2 * k + 1] or None

    def hits(self, geom: GridGeometry) -> list[Hit]:
        """The first column each swept segment passes through, in program order."""
        if not self.sweep:
            return []
        idx, s, travel = self._chosen(self.sweep)
        grow = np.where(s[:, 6] > 0, geom.part_mm / 2, geom.gripper_half_mm) - geom.tol_mm
        below = np.where(s[:, 6] > 0, geom.part_mm, 0.0)

        def deep(z: F64, top: F64, c: IP) -> npt.NDArray[np.bool_]:
            return np.asarray(z - below[c] < top - geom.tol_mm)

        out = []
        for k, (i, j, h, _) in _first(s, travel, grow, self._log(), None, geom, deep).items():
            out.append(Hit(*self._where(int(idx[k])), bool(s[k, 6]), (i, j, h - 1)))
        return out

    def misses(self, geom: GridGeometry, m: Margins) -> list[MarginMiss]:
        """The first column (in the direction of motion) each sideways segment comes within the
        margins of, in program order."""
        if not self.sideways:
            return []
        idx, s, travel = self._chosen(self.sideways)
        grow = np.where(s[:, 6] > 0, geom.part_mm / 2, geom.gripper_half_mm) + m.side_mm - MARGIN_TOL_MM
        below = np.where(s[:, 6] > 0, geom.part_mm, 0.0)
        ch = np.asarray(self.changes, dtype=np.intp).reshape(-1, 3)
        # the columns a travel joins: the one changed before it and the one changed after it
        joined = np.full((len(ch) + 1, 2, 2), -1, dtype=np.intp)
        joined[1:, 0] = ch[:, :2]
        joined[:-1, 1] = ch[:, :2]

        def short(z: F64, top: F64, c: IP) -> npt.NDArray[np.bool_]:
            return np.asarray(z < np.minimum(top + below[c] + m.clear_mm, m.cap_mm) - MARGIN_TOL_MM)

        out = []
        for k, (i, j, h, z) in _first(s, travel, grow, self._log(), joined, geom, short).items():
            top = geom.origin_mm[2] + h * geom.part_mm
            out.append(MarginMiss(*self._where(int(idx[k])), bool(s[k, 6]), (i, j), h, z - float(below[k]) - top))
        return out


def _blocks(s: F64, grow: F64, geom: GridGeometry, shape: tuple[int, ...]) -> IP:
    """Per segment the block of columns ``(i0, i1, j0, j1)`` its footprint (half-width
    ``grow``) can meet."""
    p, o = geom.part_mm, geom.origin_mm
    out = np.empty((len(s), 4), dtype=np.intp)
    for axis, (lo_col, hi_col), n in ((0, (0, 1), shape[0]), (1, (2, 3), shape[1])):
        lo = np.minimum(s[:, axis], s[:, 3 + axis]) - grow
        hi = np.maximum(s[:, axis], s[:, 3 + axis]) + grow
        out[:, lo_col] = np.maximum(np.floor((lo - o[axis]) / p), 0)
        out[:, hi_col] = np.minimum(np.floor((hi - o[axis]) / p), n - 1)
    return out


def _first(s: F64, travel: IP, grow: F64, log: HeightLog, joined: IP | None, geom: GridGeometry,
           low: Low) -> dict[int, tuple[int, int, int, float]]:
    """Segments ``s`` (``float64 (S, 7)``: a, b, carrying) whose footprint (half-width ``grow``,
    ``float64 (S,)``) overlaps a non-empty column's square (not one of its travel's ``joined``
    columns, when given) where ``low(z_tip, top_mm, segment)`` holds at the tip's least height
    there: per such segment ``k`` its first column ``(i, j, height, z_tip)``."""
    p, o = geom.part_mm, geom.origin_mm
    bounds = _blocks(s, grow, geom, log.h0.shape)
    sizes = np.maximum(bounds[:, 1] - bounds[:, 0] + 1, 0) * np.maximum(bounds[:, 3] - bounds[:, 2] + 1, 0)
    ends = np.cumsum(sizes)
    found: dict[int, tuple[float, int, int, int, float]] = {}
    start = 0
    while start < len(s):
        base = ends[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, base + CHUNK, side="right")))
        n = sizes[start:stop]
        if n.sum():
            k = np.repeat(np.arange(start, stop), n)
            local = np.arange(len(k)) - np.repeat(np.cumsum(n) - n, n)
            b = bounds[k]
            nj = b[:, 3] - b[:, 2] + 1
            ii = b[:, 0] + local // nj
            jj = b[:, 2] + local % nj
            h = log.at(travel[k], ii, jj)
            keep = h > 0
            if joined is not None:
                own = joined[travel[k]]
                keep &= ~((ii == own[:, 0, 0]) & (jj == own[:, 0, 1])) & ~((ii == own[:, 1, 0]) & (jj == own[:, 1, 1]))
            k, ii, jj, h = k[keep], ii[keep], jj[keep], h[keep]
            seg = s[k]
            g = grow[k]
            t0 = np.zeros(len(k))
            t1 = np.ones(len(k))
            for axis, col in ((0, ii), (1, jj)):
                lo = o[axis] + col * p - g
                u0, u1 = slabs(seg[:, axis], seg[:, 3 + axis] - seg[:, axis], lo, lo + p + 2 * g)
                t0 = np.maximum(t0, u0)
                t1 = np.minimum(t1, u1)
            dz = seg[:, 5] - seg[:, 2]
            z = np.minimum(seg[:, 2] + t0 * dz, seg[:, 2] + t1 * dz)
            bad = (t0 < t1) & low(z, o[2] + h * p, k)
            for x in np.nonzero(bad)[0].tolist():  # candidates of a segment come in grid order
                key = int(k[x])
                if key not in found or t0[x] < found[key][0]:
                    found[key] = (float(t0[x]), int(ii[x]), int(jj[x]), int(h[x]), float(z[x]))
        start = stop
    return {key: v[1:] for key, v in sorted(found.items())}
