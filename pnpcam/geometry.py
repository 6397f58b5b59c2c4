"""Segment against column squares (pure): the slab clip the toolpath and the verifier share."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


def slab(s: float, d: float, lo: npt.NDArray[np.floating], hi: npt.NDArray[np.floating]) -> tuple[F64, F64]:
    """Parameters ``t`` in [0, 1] where ``s + t d`` lies in the open slabs ``(lo, hi)``:
    ``(t0, t1)``, empty when ``t0 >= t1`` (``t0 = 1, t1 = 0`` when ``d = 0`` and ``s`` is outside)."""
    if abs(d) < 1e-12:
        inside = (lo < s) & (s < hi)
        return np.where(inside, 0.0, 1.0), np.where(inside, 1.0, 0.0)
    ta, tb = (lo - s) / d, (hi - s) / d
    return (np.maximum(0.0, np.minimum(ta, tb)).astype(np.float64, copy=False),
            np.minimum(1.0, np.maximum(ta, tb)).astype(np.float64, copy=False))


def clip_to_columns(a: tuple[float, ...], b: tuple[float, ...], ii: npt.NDArray[np.intp], jj: npt.NDArray[np.intp],
                    origin_xy: tuple[float, ...], pitch_mm: float, grow_mm: float) -> tuple[F64, F64]:
    """Where the XY segment ``a -> b`` (mm) is inside each column's square, grown by ``grow_mm``
    on every side (negative shrinks): ``(t0, t1)``, ``float64 (n,)`` parameters in [0, 1] of
    ``a + t (b - a)``, open overlap when ``t0 < t1``.  Columns ``(ii, jj)``: ``intp (n,)`` grid
    indices; square of column i along an axis: ``origin + [i, i + 1] * pitch``."""
    t0 = np.zeros(len(ii))
    t1 = np.ones(len(ii))
    for axis, idx in ((0, ii), (1, jj)):
        lo = origin_xy[axis] + idx * pitch_mm - grow_mm
        u0, u1 = slab(a[axis], b[axis] - a[axis], lo, lo + pitch_mm + 2 * grow_mm)
        t0 = np.maximum(t0, u0)
        t1 = np.minimum(t1, u1)
    return t0, t1


def clip_to_block(a: tuple[float, ...], b: tuple[float, ...], i0: int, i1: int, j0: int, j1: int,
                  origin_xy: tuple[float, ...], pitch_mm: float, grow_mm: float) -> tuple[F64, F64]:
    """:func:`clip_to_columns` for every column of the block ``i0..i1 × j0..j1`` at once, one
    slab per row and per column of the block: ``(t0, t1)``, ``float64 (i1 - i0 + 1, j1 - j0 + 1)``."""
    out = []
    for axis, k0, k1 in ((0, i0, i1), (1, j0, j1)):
        lo = origin_xy[axis] + np.arange(k0, k1 + 1) * pitch_mm - grow_mm
        out.append(slab(a[axis], b[axis] - a[axis], lo, lo + pitch_mm + 2 * grow_mm))
    (x0, x1), (y0, y1) = out
    return np.maximum(x0[:, None], y0[None, :]), np.minimum(x1[:, None], y1[None, :])
