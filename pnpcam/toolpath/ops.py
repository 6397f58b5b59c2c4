"""The toolpath data type shared by timing, post-processing and tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

RAPID, FEED, VAC_ON, VAC_OFF, DWELL, MARK = 0, 1, 2, 3, 4, 5
KIND_NAMES = ("rapid", "feed", "vacuum_on", "vacuum_off", "dwell", "mark")


@dataclass(frozen=True)
class Toolpath:
    """Operations in program order.

    Attributes:
        kind: ``int8 (n,)``: RAPID, FEED, VAC_ON, VAC_OFF, DWELL or MARK (move boundary).
        xyz_mm: ``float64 (n, 3)`` commanded end point in work coordinates; NaN = axis not
            commanded (keeps its value); unused for non-motion ops.
        feed_mm_min: ``float64 (n,)`` path feed of FEED ops (0 elsewhere).
        dwell_s: ``float64 (n,)`` duration of DWELL ops (0 elsewhere).
        move: ``int32 (n,)`` 0-based index of the planned move the op belongs to, −1 outside.
        picks, places: ``int64 (m, 3)`` grid cells of each move (for comments and checks).
        costs: ``int64 (m,)`` Eq. 1 cost of each move.
    """

    kind: npt.NDArray[np.int8]
    xyz_mm: npt.NDArray[np.float64]
    feed_mm_min: npt.NDArray[np.float64]
    dwell_s: npt.NDArray[np.float64]
    move: npt.NDArray[np.int32]
    picks: npt.NDArray[np.int64]
    places: npt.NDArray[np.int64]
    costs: npt.NDArray[np.int64]

    @property
    def n_moves(self) -> int:
        return len(self.picks)

    def __len__(self) -> int:
        return len(self.kind)

    def resolved_positions(self, start_mm: tuple[float, float, float]) -> npt.NDArray[np.float64]:
        """End position after every op, NaNs filled forward from ``start_mm``; ``(n, 3)``."""
        pos = self.xyz_mm.copy()
        motion = (self.kind == RAPID) | (self.kind == FEED)
        pos[~motion] = np.nan
        out = np.empty_like(pos)
        for a in range(3):
            col = pos[:, a]
            idx = np.where(np.isnan(col), 0, np.arange(len(col)))
            np.maximum.accumulate(idx, out=idx)
            filled = col[idx]
            first_valid = ~np.isnan(col)
            before_any = np.cumsum(first_valid) == 0
            filled[before_any] = start_mm[a]
            out[:, a] = filled
        return out
