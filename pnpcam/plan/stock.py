"""The stock (the paper's palette, "a linear stack"): cells outside the build footprint that
receive extra movers or supply missing parts.

Layout: rows of ``row_cells`` cells laid along one side of the build footprint, ``gap_cells``
away from it, filled row by row and then layer by layer (``layers`` high).  The first ``n``
cells of that order are the ones used, so the stock is always a set of solid stacks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnpcam.errors import PlanError
from pnpcam.voxel.grid import IntArray

SIDES = ("+x", "-x", "+y", "-y")


@dataclass(frozen=True)
class StockSpec:
    """Where the stock sits and how it is laid out.

    Attributes:
        side: which side of the build footprint: ``"+x"``, ``"-x"``, ``"+y"`` or ``"-y"``.
        gap_cells: empty cells between the footprint and the first stock row, ≥ 0.
        offset_cells: shift of the rows along the side, from the footprint's low corner.
        row_cells: cells per row; ``None`` = the footprint's length along that side.
        layers: how many layers the stock may stack, ≥ 1.
    """

    side: str = "+y"
    gap_cells: int = 1
    offset_cells: int = 0
    row_cells: int | None = None
    layers: int = 1

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise PlanError(f"stock side must be one of {', '.join(SIDES)}, got {self.side!r}")
        if self.gap_cells < 0:
            raise PlanError(f"stock gap_cells must be ≥ 0, got {self.gap_cells}")
        if self.row_cells is not None and self.row_cells < 1:
            raise PlanError(f"stock row_cells must be ≥ 1, got {self.row_cells}")
        if self.layers < 1:
            raise PlanError(f"stock layers must be ≥ 1, got {self.layers}")


def stock_cells(spec: StockSpec, footprint: tuple[int, int], n: int) -> IntArray:
    """The first ``n`` stock cells in fill order, ``int64`` ``(n, 3)``, in build-area cells.

    ``footprint`` is ``(nx, ny)`` of the build area whose cell ``(0, 0)`` is the origin; the
    result may have negative ``i``/``j`` for sides ``-x``/``-y``.
    """
    if n <= 0:
        return np.zeros((0, 3), dtype=np.int64)
    along_x = spec.side in ("+y", "-y")
    length = spec.row_cells or (footprint[0] if along_x else footprint[1])
    per_layer_rows = -(-n // (length * spec.layers))  # rows needed so every layer fits
    idx = np.arange(n)
    layer = idx // (length * per_layer_rows)
    in_layer = idx % (length * per_layer_rows)
    row = in_layer // length
    col = in_layer % length
    a = spec.offset_cells + col  # along the side
    if spec.side == "+y":
        b = footprint[1] + spec.gap_cells + row
    elif spec.side == "-y":
        b = -1 - spec.gap_cells - row
    elif spec.side == "+x":
        b = footprint[0] + spec.gap_cells + row
    else:
        b = -1 - spec.gap_cells - row
    i, j = (a, b) if along_x else (b, a)
    return np.stack([i, j, layer], axis=1).astype(np.int64)
