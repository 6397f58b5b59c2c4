"""The memory a plan needs, estimated from the sizes of the planners' own data structures.

The guard of ``plan``/``build``/``compare`` (:func:`pnpcam.pipeline.check_plan_size`) refuses a
strategy only when this estimate exceeds the limit, so the estimate follows the code of
:mod:`pnpcam.plan.strategies`, :mod:`pnpcam.plan.flow` and :mod:`pnpcam.plan.transport`:

* every strategy returns a :class:`~pnpcam.plan.model.Sequence` (``int64`` picks and places
  ``(n, 3)``, stages and costs ``(n,)``: 64 bytes a move) assembled from per-stage blocks and
  costed by :func:`~pnpcam.plan.cost.pair_costs` (the blocks and temporaries: as much again
  and more): :data:`SEQ_BYTES_PER_MOVE`;
* a min-cost flow on the grid of columns (the lower bound; OPT; LOS stages of more than
  :data:`~pnpcam.plan.strategies.LOS_FLOW_PAIRS` pairs, on a Hanan grid of at most the same
  nodes) holds ≈ 4 arcs a column in ``int64`` arrays, their sorted ``int32`` copies, LEMON's
  network simplex (arc and node arrays) and the decomposition: :data:`FLOW_BYTES_PER_COLUMN`;
* GOS builds one ``n × n`` ``float64`` matrix, LOS's dense stages one ``R × C`` ``float64`` matrix of at
  most :data:`~pnpcam.plan.strategies.LOS_DENSE_MAX_CELLS` cells, GSS without numba
  ``rows × columns`` ``int64`` blocks of at most ``GSS_TRANSFORM_FACTOR × NX·NY`` entries;
* the compiled kernels (numba, imported only for large jobs) add the compiler and runtime:
  :data:`NUMBA_BYTES` (measured 90–100 MB to import them, 130–160 MB the first time they are
  compiled).

``R`` and ``C`` are the shrinking and growing columns at the start: the accessible cells of
any later stage are a subset.  The coefficients are upper bounds (tested: a job runs within
its estimate, measured as the peak resident memory it adds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnpcam.plan.cost import ROW_BLOCK
from pnpcam.plan.model import Columns
from pnpcam.plan.order import SCAN_MAX
from pnpcam.plan.registry import OPTIMAL
from pnpcam.plan.strategies import (
    GSS_JIT_MOVES,
    GSS_TRANSFORM_FACTOR,
    LOS_DENSE_MAX_CELLS,
    LOS_FLOW_PAIRS,
)
from pnpcam.plan.transport import JIT_ARCS

#: a move's share of the sequence: 64 bytes of result, the per-stage blocks it is concatenated
#: from (56) and the temporaries of its costs and heights (72)
SEQ_BYTES_PER_MOVE = 192

#: one grid flow per column of the grid: ≈ 4 arcs × (tails, heads, costs, capacities ``int64``,
#: the lexsort order and ``int32`` copies, LEMON's arc arrays, the flows, the decomposition's
#: copies: ≈ 200 bytes an arc) and LEMON's node arrays (≈ 200 bytes)
FLOW_BYTES_PER_COLUMN = 1024

#: numba and LLVM when a compiled kernel runs (import: 90–100 MB; first compile: 130–160 MB)
NUMBA_BYTES = 192 * 2**20

#: per accessible column (shrinking or growing): its cell, canonical sort keys, per-row state
COLUMN_STATE_BYTES = 256

#: Python objects of RSS: a key in a list (a 32-byte int and an 8-byte slot), two per move
#: (picked and placed) and one per accessible cell; the per-column final heights as a list
RSS_BYTES_PER_MOVE = 2 * 40 + 96  # the two lists and the arrays made of them
RSS_BYTES_PER_COLUMN = 40

#: the interpreter's own allocations while planning (arenas, small objects, scipy's and LEMON's
#: O(n) work arrays): a constant every estimate includes
BASE_BYTES = 16 * 2**20

#: ``--max-cells`` × this is the planner's memory limit: 1 GB at the default 40,000,000 cells
PLAN_BYTES_PER_CELL = 25


@dataclass(frozen=True)
class PlanSize:
    """The sizes the planners' memory depends on.

    Attributes:
        moves: movers (= voids), n.
        columns: columns of the grid, NX·NY.
        shrinking: columns that lose parts (the rows of LOS/GSS), R.
        growing: columns that gain parts (their columns), C.
    """

    moves: int
    columns: int
    shrinking: int
    growing: int

    @classmethod
    def of(cls, cols: Columns) -> PlanSize:
        return cls(cols.n_moves, int(cols.h0.size), int(np.count_nonzero(cols.h0 > cols.hf)),
                   int(np.count_nonzero(cols.h0 < cols.hf)))

    def scaled(self, k: float) -> PlanSize:
        """This size at a pitch ``k`` times finer: moves × k³, columns × k² (an estimate)."""
        return PlanSize(round(self.moves * k**3), round(self.columns * k**2), round(self.shrinking * k**2),
                        round(self.growing * k**2))


@dataclass(frozen=True)
class Estimate:
    """Bytes a plan needs, by part (``parts``: name -> bytes, summing to ``total``)."""

    strategy: str
    parts: tuple[tuple[str, int], ...]

    @property
    def total(self) -> int:
        return sum(b for _, b in self.parts)

    def describe(self) -> str:
        """``"1.2 GB: 0.9 GB for the n × n cost matrix, …"`` (the three largest parts)."""
        big = sorted((p for p in self.parts if p[1] > 0), key=lambda p: -p[1])[:3]
        return f"{gb(self.total)}: " + ", ".join(f"{gb(b)} for {what}" for what, b in big)


def gb(n: float) -> str:
    """Bytes as ``"1.23 GB"`` / ``"45 MB"`` (decimal units)."""
    return f"{n / 1e9:.2f} GB" if n >= 1e9 else f"{n / 1e6:.0f} MB"


def _numba(uses: bool) -> tuple[str, int]:
    return ("the compiled kernels (numba)", NUMBA_BYTES if uses else 0)


def estimate(strategy: str, s: PlanSize, with_bound: bool = True) -> Estimate:
    """Bytes strategy ``strategy`` needs on a job of size ``s``; ``with_bound``: plus the grid
    flow of the lower bound the commands compute after it (not for GOS and OPT, whose own cost
    is the bound)."""
    n, g, r, c = s.moves, s.columns, s.shrinking, s.growing
    seq = (f"the sequence of {n:,} moves", SEQ_BYTES_PER_MOVE * n)
    flow = (f"a flow on {g:,} grid columns", FLOW_BYTES_PER_COLUMN * g)
    state = (f"{r + c:,} accessible columns", COLUMN_STATE_BYTES * (r + c))
    parts: list[tuple[str, int]]
    if strategy == "gos":
        # cost_matrix_f64: one float64 n × n matrix and row blocks of ROW_BLOCK rows
        parts = [(f"the {n:,} × {n:,} cost matrix", 8 * n * n + 8 * 2 * ROW_BLOCK * n), seq,
                 ("its precedence graph", 256 * n)]
    elif strategy == "los":
        dense_cells = min(r * c, LOS_DENSE_MAX_CELLS)
        flow_stages = min(r, c) > LOS_FLOW_PAIRS or r * c > LOS_DENSE_MAX_CELLS
        stage = max(8 * dense_cells + 8 * 256 * max(r, c), FLOW_BYTES_PER_COLUMN * g if flow_stages else 0)
        parts = [seq, ("one stage (a dense matrix or a grid flow)", stage), state,
                 ("the nearest-neighbour order", 16 * g),
                 _numba(min(r, c) > SCAN_MAX or flow_stages)]
    elif strategy == "gss":
        if n > GSS_JIT_MOVES:
            parts = [seq, ("the compiled steps", 64 * n + 24 * g), state, _numba(True)]
        else:
            # best_cols: rows × columns int64 blocks (distances, values, their temporaries) up to
            # GSS_TRANSFORM_FACTOR × the grid; beyond, the L1 transform's grid temporaries
            parts = [seq, ("rows × columns blocks", 32 * min(r * c, GSS_TRANSFORM_FACTOR * g)),
                     ("the grid transform", 80 * g), state]
    elif strategy == "rss":
        parts = [seq, ("its key lists", RSS_BYTES_PER_MOVE * n + 40 * (r + c) + RSS_BYTES_PER_COLUMN * g)]
    elif strategy == "opt":
        parts = [seq, flow, ("its rounds", COLUMN_STATE_BYTES * r + 16 * g),
                 _numba(n > SCAN_MAX or 4 * g > JIT_ARCS)]
    else:
        raise ValueError(f"no memory model for strategy {strategy!r}")
    if with_bound and strategy not in OPTIMAL:
        parts.append(("the lower bound's grid flow", FLOW_BYTES_PER_COLUMN * g))
    parts.append(("the interpreter", BASE_BYTES))
    return Estimate(strategy, tuple(parts))


def limit_bytes(max_cells: int) -> int:
    """The planner's memory limit for ``--max-cells max_cells``."""
    return max_cells * PLAN_BYTES_PER_CELL
