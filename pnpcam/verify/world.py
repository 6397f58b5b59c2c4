"""The verifier's world model: occupancy plus the height of every column, kept up to date.

The structures are height maps for motion purposes (a part is only ever taken from the top of
its column and put on top of one), so what a motion can hit is described by ``top``: for each
column ``(i, j)`` one more than its highest occupied cell (0 when empty).  Taking or putting a
part changes one column; :class:`HeightWorld` updates that column and a histogram of column
heights, so the tallest column is known without rescanning the grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class GridGeometry:
    """Where cells sit in work coordinates.

    Attributes:
        part_mm: edge of one cell (one part).
        origin_mm: work coordinates of the min corner of cell ``(0, 0, 0)``.
        tol_mm: faces may touch or overlap by this much (the pick tolerance).
        gripper_half_mm: half the width of the empty gripper's square footprint (the profile's
            ``tool.footprint_mm`` / 2): the gripper is a body that tall, not a point.
    """

    part_mm: float
    origin_mm: tuple[float, float, float]
    tol_mm: float
    gripper_half_mm: float = 0.0


class HeightWorld:
    """Occupancy ``bool (nx, ny, nz)`` and column tops ``int64 (nx, ny)`` (cells)."""

    def __init__(self, occ: npt.NDArray[np.bool_], geom: GridGeometry) -> None:
        self.occ = np.array(occ, dtype=bool, copy=True)
        self.geom = geom
        self.nx, self.ny, self.nz = self.occ.shape
        any_ = self.occ.any(axis=2)
        top = self.nz - np.argmax(self.occ[:, :, ::-1], axis=2)
        self.top = np.where(any_, top, 0).astype(np.int64)
        self._count = np.bincount(self.top.ravel(), minlength=self.nz + 1).astype(np.int64)
        self.top_max = int(self.top.max(initial=0))

    def _set_top(self, i: int, j: int, h: int) -> None:
        old = int(self.top[i, j])
        if old == h:
            return
        self._count[old] -= 1
        self._count[h] += 1
        self.top[i, j] = h
        if h > self.top_max:
            self.top_max = h
        while self.top_max > 0 and self._count[self.top_max] == 0:
            self.top_max -= 1

    def take(self, cell: tuple[int, int, int]) -> None:
        """Empty ``cell`` (a part picked up)."""
        i, j, k = cell
        self.occ[i, j, k] = False
        if k + 1 == self.top[i, j]:
            col = self.occ[i, j, :k]
            self._set_top(i, j, (k - int(np.argmax(col[::-1]))) if col.any() else 0)

    def put(self, cell: tuple[int, int, int]) -> None:
        """Fill ``cell`` (a part set down)."""
        i, j, k = cell
        self.occ[i, j, k] = True
        if k + 1 > self.top[i, j]:
            self._set_top(i, j, k + 1)

    @property
    def top_max_mm(self) -> float:
        """Work Z of the tallest column's top face."""
        return self.geom.origin_mm[2] + self.top_max * self.geom.part_mm
