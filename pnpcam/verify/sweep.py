"""Exact sweep test of the gripper tip or the carried part along a straight 3-D segment.

Geometry (work mm): the empty gripper is a square footprint of half-width
``geom.gripper_half_mm`` at the tip, reaching up (the cup and the body above it: a column can only
meet it below its top, so the footprint at the tip's height decides); a carried part is the cube of edge
``part_mm`` hanging below the tip (``x, y`` within ``part_mm / 2`` of the tip, ``z`` from
``tip_z - part_mm`` to ``tip_z``).  A column ``(i, j)`` of height ``h`` is the box over its
cell square from the floor to ``origin_z + h·part_mm``.  Faces may touch or overlap by
``tol_mm``: the sweep *hits* a column when, at some point of the segment, the moving body's
footprint meets the column's square shrunk by ``tol_mm`` on every side (for the cube: overlaps
the square by more than ``tol_mm`` on both axes) and its lowest point is more than ``tol_mm``
below the column's top.

The test is exact, with no sampling: the parameter interval in which the moving footprint
overlaps a column's square is the intersection of two slab intervals (x and y), and the body's
lowest point is linear in the parameter, so its minimum over that interval is at one end.
Every candidate column of the segment's bounding box is tested at once with numpy.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from pnpcam.geometry import clip_to_columns
from pnpcam.verify.world import GridGeometry

Point = tuple[float, float, float]


def sweep_hit(top: npt.NDArray[np.int64], geom: GridGeometry, a: Point, b: Point,
              carrying: bool) -> tuple[int, int, int] | None:
    """The top cell of the first column the sweep from ``a`` to ``b`` hits, or None.

    Args:
        top: ``int64 (nx, ny)`` column heights in cells (1 + highest occupied, 0 empty).
        geom: cell size, origin and tolerance.
        a, b: tip positions at the segment's ends (work mm).
        carrying: a part hangs below the tip.
    """
    p, o, tol = geom.part_mm, geom.origin_mm, geom.tol_mm
    below = p if carrying else 0.0
    half = p / 2 if carrying else geom.gripper_half_mm  # footprint half-width
    nx, ny = top.shape
    x_lo, x_hi = min(a[0], b[0]) - half, max(a[0], b[0]) + half
    y_lo, y_hi = min(a[1], b[1]) - half, max(a[1], b[1]) + half
    # only columns the footprint overlaps by more than tol can be hit
    i0 = max(0, math.floor((x_lo + tol - o[0]) / p))
    i1 = min(nx - 1, math.floor((x_hi - tol - o[0]) / p))
    j0 = max(0, math.floor((y_lo + tol - o[1]) / p))
    j1 = min(ny - 1, math.floor((y_hi - tol - o[1]) / p))
    if i1 < i0 or j1 < j0:
        return None
    zlow = min(a[2], b[2]) - below
    if i0 == i1 and j0 == j1:  # one candidate column (a vertical move over a cell centre)
        h1 = int(top[i0, j0])
        if h1 == 0 or zlow >= o[2] + h1 * p - tol:
            return None
    h = top[i0 : i1 + 1, j0 : j1 + 1]
    # fast exit: the whole segment stays above every candidate column
    if zlow >= o[2] + int(h.max()) * p - tol:
        return None
    ii, jj = np.nonzero(h > 0)
    hh = h[ii, jj].astype(np.float64)
    ii = ii + i0
    jj = jj + j0
    # column squares shrunk by tol (faces may touch), grown by the footprint
    t0, t1 = clip_to_columns(a, b, ii, jj, o, p, half - tol)
    dz = b[2] - a[2]
    z_at = np.minimum(a[2] + t0 * dz, a[2] + t1 * dz) - below
    tops = o[2] + hh * p
    hit = (t0 < t1) & (z_at < tops - tol)  # an open interval of overlap, low enough
    if not hit.any():
        return None
    first = int(np.argmin(np.where(hit, t0, np.inf)))
    return (int(ii[first]), int(jj[first]), int(hh[first]) - 1)
