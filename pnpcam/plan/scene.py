"""The scene: source, destination and stock in one common grid, after alignment.

:func:`make_scene` is the pure stage ``(VoxelGrid, VoxelGrid, SceneOptions) -> Scene``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pnpcam.errors import FeasibilityError, InputError
from pnpcam.plan.align import Alignment, align
from pnpcam.plan.stock import StockSpec, stock_cells
from pnpcam.voxel.grid import BoolGrid, IntArray, VoxelGrid, column_heights, format_cells

#: the largest Eq. 1 cost sum a scene admits (costs are int64)
INT64_MAX = 2**63 - 1


@dataclass(frozen=True)
class SceneOptions:
    """Options of the alignment/classification stage.

    Attributes:
        align: search the best horizontal shift (paper §3.1); False keeps given positions.
        stock: stock layout.
        z_max: clearance layer of Eq. 1; None = first free layer above everything.
        pitch_mm: part size recorded in the scene; None = the destination grid's pitch.
        given: with ``align``, this alignment instead of the search (one of
            :func:`~pnpcam.plan.align.best_shifts`, chosen by :mod:`pnpcam.order.jobchoice`).
    """

    align: bool = True
    stock: StockSpec = field(default_factory=StockSpec)
    z_max: int | None = None
    pitch_mm: float | None = None
    given: Alignment | None = None


@dataclass(frozen=True)
class Scene:
    """Everything planning needs, in one common integer grid (origin = min corner of all).

    Attributes:
        source: ``bool (NX, NY, NZ)`` source cells (without stock).
        destination: ``bool (NX, NY, NZ)`` destination cells (without stock).
        stock_initial: ``int64 (a, 3)`` stock cells holding parts at the start.
        stock_final: ``int64 (b, 3)`` stock cells holding parts at the end.
        pitch_mm: part size, mm.
        z_max: clearance layer of Eq. 1 (cells).
        alignment: the alignment found, or None with ``align=False``.
        source_offset: ``(i, j)`` of source cell ``[0, 0, *]`` in the common grid.
        dest_offset: ``(i, j)`` of destination cell ``[0, 0, *]`` in the common grid.
        names: ``(source name, destination name)``.
    """

    source: BoolGrid
    destination: BoolGrid
    stock_initial: IntArray
    stock_final: IntArray
    pitch_mm: float
    z_max: int
    alignment: Alignment | None
    source_offset: tuple[int, int]
    dest_offset: tuple[int, int]
    names: tuple[str, str] = ("source", "destination")

    @property
    def shape(self) -> tuple[int, int, int]:
        s = self.source.shape
        return (int(s[0]), int(s[1]), int(s[2]))

    def world_initial(self) -> BoolGrid:
        """Source plus initial stock, ``bool (NX, NY, NZ)``."""
        return _with_cells(self.source, self.stock_initial)

    def world_final(self) -> BoolGrid:
        """Destination plus final stock, ``bool (NX, NY, NZ)``."""
        return _with_cells(self.destination, self.stock_final)

    @property
    def n_movers(self) -> int:
        return int(np.count_nonzero(self.source & ~self.destination))

    @property
    def n_voids(self) -> int:
        return int(np.count_nonzero(self.destination & ~self.source))

    @property
    def n_overlap(self) -> int:
        return int(np.count_nonzero(self.source & self.destination))


def _with_cells(occ: BoolGrid, cells: IntArray) -> BoolGrid:
    w = occ.copy()
    if len(cells):
        w[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    return w


def check_stable(g: VoxelGrid, role: str) -> None:
    """Raise FeasibilityError if any part of ``g`` has nothing under it (an overhang)."""
    floating = g.floating_cells()
    if len(floating):
        _, added = g.with_overhangs_filled()
        raise FeasibilityError(
            f"{role} {g.name}: {len(floating)} cells overhang (empty cell below): "
            f"{format_cells(floating)} (cells of {g.name}'s own grid). Parts held from the top "
            f"cannot be placed on air; run with --fill-overhangs to fill under them "
            f"(adds {added} parts)"
        )


def make_scene(source: VoxelGrid, dest: VoxelGrid, opts: SceneOptions) -> Scene:
    """Align ``source`` onto ``dest``, embed both and the stock in one grid, classify.

    Raises FeasibilityError when either structure has overhangs (see :func:`check_stable`);
    with both stable, every mover lies above the cells that stay and no void is buried, so
    every transformation is feasible (see ``docs/algorithms.md``).
    """
    check_stable(source, "source")
    check_stable(dest, "destination")
    if opts.align:
        al: Alignment | None = opts.given if opts.given is not None else align(source.occ, dest.occ)
        shift = al.shift if al else (0, 0)
    else:
        al = None
        shift = (
            source.origin_cells[0] - dest.origin_cells[0],
            source.origin_cells[1] - dest.origin_cells[1],
        )
    sx, sy, sz = source.shape
    dx, dy, dz = dest.shape
    # build area (source ∪ destination footprints) in destination cells
    lo = (min(0, shift[0]), min(0, shift[1]))
    hi = (max(dx, shift[0] + sx), max(dy, shift[1] + sy))
    footprint = (hi[0] - lo[0], hi[1] - lo[1])
    n_src, n_dst = source.count, dest.count
    n_stock = abs(n_src - n_dst)
    cells = stock_cells(opts.stock, footprint, n_stock)  # relative to build-area origin
    g_lo = (min(0, int(cells[:, 0].min(initial=0))), min(0, int(cells[:, 1].min(initial=0))))
    g_hi = (
        max(footprint[0], int(cells[:, 0].max(initial=-1)) + 1),
        max(footprint[1], int(cells[:, 1].max(initial=-1)) + 1),
    )
    stock_h = int(cells[:, 2].max(initial=-1)) + 1
    nz = max(sz, dz, stock_h)
    shape = (g_hi[0] - g_lo[0], g_hi[1] - g_lo[1], nz)
    dest_off = (-lo[0] - g_lo[0], -lo[1] - g_lo[1])
    src_off = (dest_off[0] + shift[0], dest_off[1] + shift[1])
    src = np.zeros(shape, dtype=bool)
    dst = np.zeros(shape, dtype=bool)
    src[src_off[0] : src_off[0] + sx, src_off[1] : src_off[1] + sy, :sz] = source.occ
    dst[dest_off[0] : dest_off[0] + dx, dest_off[1] : dest_off[1] + dy, :dz] = dest.occ
    stock = cells - np.array([g_lo[0], g_lo[1], 0], dtype=np.int64)
    empty = np.zeros((0, 3), dtype=np.int64)
    if len(stock) and (src[stock[:, 0], stock[:, 1], stock[:, 2]].any() or dst[stock[:, 0], stock[:, 1], stock[:, 2]].any()):
        raise FeasibilityError("the stock layout overlaps the build area; change its side or gap")
    z_top = nz
    z_max = opts.z_max if opts.z_max is not None else z_top
    if z_max < z_top:
        raise FeasibilityError(
            f"z_max {z_max} is below the tallest stack ({z_top} layers); it must be ≥ {z_top}"
        )
    # Eq. 1's costs are int64: every move costs at most nx + ny + 2·z_max, and there are at
    # most max(n_src, n_dst) moves; refuse a z_max whose sum could wrap around
    n_moves = max(n_src, n_dst, 1)
    if n_moves * (shape[0] + shape[1] + 2 * int(z_max)) > INT64_MAX:
        z_ok = (INT64_MAX // n_moves - shape[0] - shape[1]) // 2
        raise InputError(
            f"z_max {z_max}: the costs of up to {n_moves:,} moves (each up to {shape[0]} + {shape[1]} + 2·z_max) "
            f"would overflow 64-bit integers; give a z_max from {z_top} to {z_ok:,} (--z-max)"
        )
    pitch = opts.pitch_mm if opts.pitch_mm is not None else dest.pitch_mm
    return Scene(
        source=_ro(src),
        destination=_ro(dst),
        stock_initial=_ro(stock if n_dst > n_src else empty),
        stock_final=_ro(stock if n_src > n_dst else empty),
        pitch_mm=float(pitch),
        z_max=int(z_max),
        alignment=al,
        source_offset=src_off,
        dest_offset=dest_off,
        names=(source.name, dest.name),
    )


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def turned(g: VoxelGrid, quarter_turns: int) -> VoxelGrid:
    """``g`` turned by ``quarter_turns`` × 90° counter-clockwise about Z (seen from above): cell
    ``[i, j, k]`` of the turned grid is ``np.rot90``'s; the same grid for 0 (mod 4)."""
    k = quarter_turns % 4
    if k == 0:
        return g
    return VoxelGrid(np.rot90(g.occ, k, axes=(0, 1)), g.pitch_mm, g.name, g.origin_cells)


def scene_heights(scene: Scene) -> tuple[IntArray, IntArray]:
    """Column heights at start and end, ``int64 (NX, NY)`` each."""
    return column_heights(scene.world_initial()), column_heights(scene.world_final())
