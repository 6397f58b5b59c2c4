"""Segment against column squares (pure): the slab clip the toolpath and the verifier share; the
column heights of every moment of a walk (:class:`HeightLog`), which both look up too."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

# how far the written program may fall short of the profile's margins (its coordinates are rounded
# to 0.001 mm or finer); the verifier allows it and the machine-time bound subtracts it
MARGIN_TOL_MM = 1e-3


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


def slabs(s: F64, d: F64, lo: F64, hi: F64) -> tuple[F64, F64]:
    """:func:`slab` elementwise, for many segments along one axis at once: segment ``k`` starts at
    ``s[k]`` with direction ``d[k]`` against the open slab ``(lo[k], hi[k])`` (all ``float64 (n,)``,
    mm).  Returns ``(t0, t1)``, ``float64 (n,)``, with the same arithmetic and the same
    convention for segments parallel to their slab."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # where d ~ 0: replaced below
        ta, tb = (lo - s) / d, (hi - s) / d
    u0 = np.maximum(0.0, np.minimum(ta, tb))
    u1 = np.minimum(1.0, np.maximum(ta, tb))
    flat = np.abs(d) < 1e-12  # parallel to the slab: all inside or all outside (as slab())
    if flat.any():
        inside = (lo < s) & (s < hi)
        u0 = np.where(flat, np.where(inside, 0.0, 1.0), u0)
        u1 = np.where(flat, np.where(inside, 1.0, 0.0), u1)
    return u0, u1


class HeightLog:
    """Column heights at every moment of a walk, without a copy per moment: ``h0`` (``int64
    (nx, ny)`` cells) before the first travel, and after travel ``t`` column ``changed[t]``
    (``intp (T, 2)``) changes by ``delta[t]`` (``int64 (T,)``)."""

    def __init__(self, h0: np.ndarray, changed: np.ndarray, delta: np.ndarray) -> None:
        self.h0 = h0
        self.ny = h0.shape[1]
        self.span = len(delta) + 1
        cell = changed[:, 0] * self.ny + changed[:, 1]
        key = cell * self.span + np.arange(len(delta))
        order = np.argsort(key, kind="stable")
        self.keys = key[order]
        self.cum = np.concatenate([[0], np.cumsum(delta[order])])

    def at(self, t: np.ndarray, ii: np.ndarray, jj: np.ndarray) -> np.ndarray:
        """Heights (cells) of columns ``(ii, jj)`` as travel ``t`` sees them (every change of an
        earlier travel applied), ``int64 (n,)``."""
        cell = ii * self.ny + jj
        first = np.searchsorted(self.keys, cell * self.span, side="left")
        upto = np.searchsorted(self.keys, cell * self.span + t, side="left")
        return np.asarray(self.h0[ii, jj] + self.cum[upto] - self.cum[first], dtype=np.int64)
