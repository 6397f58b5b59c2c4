"""The voxel structure: a boolean occupancy grid standing on the floor.

Conventions used everywhere in pnpcam:

* ``occ`` is a ``numpy.ndarray`` of ``dtype=bool`` and shape ``(nx, ny, nz)``; index
  ``[i, j, k]`` is the cell whose centre is at ``((i+0.5)·p, (j+0.5)·p, (k+0.5)·p)`` mm from the
  grid origin, with ``p = pitch_mm``.  Layer ``k = 0`` rests on the floor.
* A *column* is the set of cells with the same ``(i, j)``.  Its *height* is the number of
  cells from the floor up to and including its highest occupied cell (0 for an empty column).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from pnpcam.errors import VoxelizeError

BoolGrid = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


def _frozen(a: npt.NDArray[np.generic]) -> npt.NDArray[np.generic]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class VoxelGrid:
    """A structure made of equal cubic parts.

    Attributes:
        occ: ``bool`` array, shape ``(nx, ny, nz)``; read-only.
        pitch_mm: edge length of one cell (one part) in mm, > 0.
        name: human-readable origin (file name or sample name), used in messages.
        origin_cells: integer ``(x, y)`` position of cell ``[0, 0, *]`` in units of cells,
            from the file's own coordinates (used by ``--no-align`` to keep given positions).
    """

    occ: BoolGrid
    pitch_mm: float
    name: str = field(default="structure")
    origin_cells: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        occ = np.asarray(self.occ)
        if occ.ndim != 3:
            raise VoxelizeError(f"{self.name}: occupancy must be 3-D (nx, ny, nz), got shape {occ.shape}")
        if not (np.isfinite(self.pitch_mm) and self.pitch_mm > 0):
            raise VoxelizeError(f"{self.name}: pitch must be a positive number of mm, got {self.pitch_mm}")
        object.__setattr__(self, "occ", _frozen(occ.astype(bool, copy=False)))

    @property
    def shape(self) -> tuple[int, int, int]:
        s = self.occ.shape
        return (int(s[0]), int(s[1]), int(s[2]))

    @property
    def count(self) -> int:
        """Number of occupied cells (parts)."""
        return int(np.count_nonzero(self.occ))

    def heights(self) -> IntArray:
        """Column heights, ``int64`` shape ``(nx, ny)``: 1 + index of the highest occupied cell."""
        return column_heights(self.occ)

    def floating_cells(self) -> IntArray:
        """Cells with an empty cell directly below them, ``int64`` shape ``(n, 3)``."""
        return floating_cells(self.occ)

    def top_accessible(self) -> IntArray:
        """Occupied cells with nothing above them (pickable), ``int64`` shape ``(n, 3)``."""
        h = self.heights()
        i, j = np.nonzero(h > 0)
        return np.stack([i, j, h[i, j] - 1], axis=1).astype(np.int64)

    def cropped(self) -> VoxelGrid:
        """The same structure in its tight bounding box, dropped so its lowest cell is on layer 0.

        Raises VoxelizeError if the grid is empty.
        """
        if not self.occ.any():
            raise VoxelizeError(f"{self.name}: the structure has no occupied cell")
        nz = np.nonzero(self.occ)
        lo = [int(a.min()) for a in nz]
        hi = [int(a.max()) + 1 for a in nz]
        sub = self.occ[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        origin = (self.origin_cells[0] + lo[0], self.origin_cells[1] + lo[1])
        return VoxelGrid(sub, self.pitch_mm, self.name, origin)

    def with_overhangs_filled(self) -> tuple[VoxelGrid, int]:
        """Fill every empty cell under an occupied one, so each column is a solid stack.

        Returns the new grid and the number of parts added.
        """
        filled = fill_under(self.occ)
        return VoxelGrid(filled, self.pitch_mm, self.name, self.origin_cells), int(filled.sum() - self.occ.sum())


def column_heights(occ: BoolGrid) -> IntArray:
    """Heights of all columns: ``int64`` shape ``(nx, ny)`` (0 where a column is empty)."""
    nz = occ.shape[2]
    if nz == 0:
        return np.zeros(occ.shape[:2], dtype=np.int64)
    any_ = occ.any(axis=2)
    top = nz - 1 - np.argmax(occ[:, :, ::-1], axis=2)
    return np.where(any_, top + 1, 0).astype(np.int64)


def fill_under(occ: BoolGrid) -> BoolGrid:
    """``occ`` with every cell below a column's highest occupied cell set (same shape)."""
    h = column_heights(occ)
    k = np.arange(occ.shape[2])
    return k[None, None, :] < h[:, :, None]


def floating_cells(occ: BoolGrid) -> IntArray:
    """Occupied cells ``[i, j, k]`` with ``k > 0`` and an empty cell below, ``int64`` ``(n, 3)``."""
    below_empty = np.zeros_like(occ)
    below_empty[:, :, 1:] = occ[:, :, 1:] & ~occ[:, :, :-1]
    return np.argwhere(below_empty).astype(np.int64)


def format_cells(cells: IntArray, limit: int = 5) -> str:
    """``[[i,j,k], ...]`` for messages, at most ``limit`` shown, with a count of the rest."""
    shown = ", ".join(f"[{a},{b},{c}]" for a, b, c in cells[:limit].tolist())
    rest = len(cells) - limit
    return shown + (f" and {rest} more" if rest > 0 else "")
