"""The planning types: :class:`Columns` (the column model every strategy works on),
:class:`Sequence` (moves), :class:`Plan` (a sequenced scene); the canonical cell order, cells <-> occupancy grids, and the planning
:class:`Budget` (progress reports and a time limit).

Cells are ``int64 (n, 3)`` rows ``[i, j, k]`` (x, y, layer) in the scene's common grid.  The
canonical order is ``(k, j, i)`` — layer, then y, then x, the numbering of the paper's worked
example — which fixes the rows and columns of every cost matrix.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pnpcam.errors import PlanError
from pnpcam.plan.cost import pair_costs
from pnpcam.plan.physics import Violation, validate
from pnpcam.voxel.grid import BoolGrid, IntArray, column_heights


@dataclass(frozen=True)
class Columns:
    """The column model of a scene.

    Attributes:
        h0: ``int64 (NX, NY)`` heights at the start (source + initial stock).
        hf: ``int64 (NX, NY)`` heights at the end (destination + final stock).
        z_max: clearance layer of Eq. 1.
    """

    h0: IntArray
    hf: IntArray
    z_max: int

    def __post_init__(self) -> None:
        if self.h0.shape != self.hf.shape:
            raise PlanError(f"height maps differ in shape: {self.h0.shape} vs {self.hf.shape}")
        n_m = int(np.maximum(self.h0 - self.hf, 0).sum())
        n_v = int(np.maximum(self.hf - self.h0, 0).sum())
        if n_m != n_v:
            raise PlanError(f"{n_m} movers but {n_v} voids: the stock must balance them")

    @property
    def n_moves(self) -> int:
        """Movers (= voids): the number of moves of every complete sequence."""
        return int(np.maximum(self.h0 - self.hf, 0).sum())


@dataclass(frozen=True)
class Sequence:
    """An ordered list of moves.

    Attributes:
        picks: ``int64 (n, 3)`` cells picked, in order.
        places: ``int64 (n, 3)`` cells placed into.
        stages: ``int64 (n,)`` stage number from 1 (LOS stages; one per step for GSS/RSS;
            rounds for OPT; dependency level for an ordered GOS).
        costs: ``int64 (n,)`` Eq. 1 cost of each move.
        feasible: whether the moves can be executed in this order (False only for a GOS
            assignment without feasible order).
    """

    picks: IntArray
    places: IntArray
    stages: IntArray
    costs: IntArray
    feasible: bool = True

    @property
    def cost(self) -> int:
        return int(self.costs.sum())

    def __len__(self) -> int:
        return len(self.picks)


@dataclass(frozen=True)
class Plan:
    """A sequenced transformation.

    Attributes:
        strategy: ``gos``, ``los``, ``gss``, ``rss`` or ``opt``.
        seed: RNG seed (RSS only; recorded for all).
        pitch_mm: part size in mm.
        z_max: clearance layer of Eq. 1.
        source, destination: ``int64 (n, 3)`` cells in the common grid, canonical order.
        stock_initial, stock_final: ``int64 (n, 3)`` stock cells filled before / after.
        grid_shape: ``(NX, NY, NZ)`` of the common grid.
        sequence: the moves.
        lower_bound: GOS cost (the minimum over all assignments, feasible or not); None only
            in plans built by hand without it.
    """

    strategy: str
    seed: int
    pitch_mm: float
    z_max: int
    source: IntArray
    destination: IntArray
    stock_initial: IntArray
    stock_final: IntArray
    grid_shape: tuple[int, int, int]
    sequence: Sequence
    lower_bound: int | None

    @property
    def cost(self) -> int:
        return self.sequence.cost

    @property
    def n_moves(self) -> int:
        return len(self.sequence)

    @property
    def n_stages(self) -> int:
        return int(self.sequence.stages.max(initial=0))

    def world_initial(self) -> BoolGrid:
        return cells_to_grid(self.grid_shape, self.source, self.stock_initial)

    @functools.cached_property
    def heights_initial(self) -> IntArray:
        """Column heights of :meth:`world_initial`, ``int64 (NX, NY)``, read-only: derived once per
        plan and shared by the objective, the toolpath and the timing bound (copy to change)."""
        h = np.ascontiguousarray(column_heights(self.world_initial()), dtype=np.int64)
        h.setflags(write=False)
        return h

    def world_final(self) -> BoolGrid:
        return cells_to_grid(self.grid_shape, self.destination, self.stock_final)

    def replay_violation(self) -> Violation | None:
        """First physical violation replaying the moves, or None (see :func:`validate`)."""
        s = self.sequence
        return validate(self.world_initial(), s.picks, s.places, self.world_final())


def canonical_order(cells: IntArray) -> IntArray:
    """Indices sorting ``cells`` ``int64 (n, 3)`` by (k, j, i), stable; ``int64 (n,)``."""
    if len(cells) == 0:
        return np.zeros(0, dtype=np.int64)
    order: IntArray = np.lexsort((cells[:, 0], cells[:, 1], cells[:, 2])).astype(np.int64)
    return order


def canonical(cells: IntArray) -> IntArray:
    """``cells`` sorted by (k, j, i)."""
    return cells[canonical_order(cells)] if len(cells) else cells


def cell_key(i: IntArray, j: IntArray, k: IntArray, nx: int, ny: int) -> IntArray:
    """The canonical rank key ``(k·NY + j)·NX + i`` of cells (same order as (k, j, i))."""
    key: IntArray = (k * ny + j) * nx + i
    return key


def cells_to_grid(shape: tuple[int, int, int], *cell_sets: IntArray) -> BoolGrid:
    """``bool shape`` grid with the cells of every ``int64 (n, 3)`` set filled."""
    w = np.zeros(shape, dtype=bool)
    for cells in cell_sets:
        if len(cells):
            w[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    return w


def grid_cells(occ: BoolGrid) -> IntArray:
    """The filled cells of ``occ``, ``int64 (n, 3)``, canonical order."""
    return canonical(np.argwhere(occ).astype(np.int64))


def pack_sequence(picks: list[IntArray], places: list[IntArray], stages: list[IntArray], z_max: int) -> Sequence:
    """One :class:`Sequence` from per-stage blocks (costs recomputed by Eq. 1)."""
    if picks:
        p, q, s = np.concatenate(picks), np.concatenate(places), np.concatenate(stages)
    else:
        p = q = np.zeros((0, 3), dtype=np.int64)
        s = np.zeros(0, dtype=np.int64)
    return Sequence(p, q, s.astype(np.int64), pair_costs(p, q, z_max))


#: progress callback: ``(what, done, total)``, e.g. ``("los stages", 40, 120)``
Progress = Callable[[str, int, int], None]


class Budget:
    """Progress reports and an optional wall-clock limit for one planning run.

    Strategies call :meth:`tick` at every stage (or every few thousand steps); it forwards
    to ``progress`` at most every ``every_s`` seconds and raises :class:`PlanError` once
    ``max_s`` seconds have passed since the budget was made.  ``Budget()`` does nothing.
    """

    def __init__(self, max_s: float | None = None, progress: Progress | None = None, every_s: float = 2.0) -> None:
        if max_s is not None and max_s <= 0:
            raise PlanError(f"the planning time limit must be > 0 s, got {max_s}")
        self.max_s = max_s
        self.progress = progress
        self.every_s = every_s
        self.t0 = time.perf_counter()
        self._last = self.t0

    def tick(self, what: str, done: int, total: int) -> None:
        """Report ``done`` of ``total`` units of ``what``; raise PlanError past the limit."""
        if self.max_s is None and self.progress is None:
            return
        now = time.perf_counter()
        if self.max_s is not None and now - self.t0 > self.max_s:
            raise PlanError(
                f"planning stopped after {now - self.t0:.1f} s (limit --max-seconds {self.max_s:g}) at "
                f"{what} {done:,} of {total:,}; raise --max-seconds, use a faster strategy "
                f"(opt or rss), or plan at a coarser --pitch"
            )
        if self.progress is not None and now - self._last >= self.every_s:
            self._last = now
            self.progress(what, done, total)


#: the budget that neither reports nor limits
NO_BUDGET = Budget()
