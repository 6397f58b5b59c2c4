"""Segment against column squares (pure): the slab clip the toolpath and the verifier share."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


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
        hi = origin_xy[axis] + (idx + 1) * pitch_mm + grow_mm
        s, d = a[axis], b[axis] - a[axis]
        if abs(d) < 1e-12:
            inside = (lo < s) & (s < hi)
            t0 = np.where(inside, t0, 1.0)
            t1 = np.where(inside, t1, 0.0)
        else:
            ta, tb = (lo - s) / d, (hi - s) / d
            t0 = np.maximum(t0, np.minimum(ta, tb))
            t1 = np.minimum(t1, np.maximum(ta, tb))
    return t0, t1
