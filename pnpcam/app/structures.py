"""The structure options of a job and the one way every job turns two structure arguments into a
scene (:func:`load_structures`): read, repair, scale (``units``, ``scale``, ``voxels``, ``fit``),
guard sizes, rasterize, align.  Reads files through pnpcam's resource loading; prints nothing."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pnpcam.errors import InputError, PlanError, ToolpathError
from pnpcam.machine.profile import MachineProfile
from pnpcam.pipeline import (
    UNITS_MM,
    Loaded,
    LoadOptions,
    Progress,
    check_plan_size,
    load_fitted,
    load_scene,
)
from pnpcam.plan.memory import limit_bytes
from pnpcam.plan.model import Budget
from pnpcam.plan.scene import Scene, SceneOptions
from pnpcam.plan.stock import StockSpec
from pnpcam.voxel.rasterize import MAX_CELLS_DEFAULT

#: profile used when neither a machine option nor a program header names one
DEFAULT_MACHINE = "grbl-gantry"


def _quiet(_: str) -> None:
    return None


@dataclass(frozen=True)
class StructureOptions:
    """How a job reads, scales and places its two structures (the command line's structure
    options; None: the default).

    Attributes:
        pitch_mm: rasterization pitch, mesh mm per cell (after ``units``/``scale``).
        voxels: scale the meshes so the larger has about this many parts (one pitch for the pair).
        voxels_each: with ``voxels``, each mesh to that many parts on its own.
        scale: factor on the mesh coordinates (files given by path).
        units: the mesh files' units, ``"mm"``, ``"cm"``, ``"m"`` or ``"in"`` (default mm).
        fit: a machine (name or .toml path) whose envelope and Z travel the meshes are scaled to.
        fill_overhangs: fill the cells under overhangs.
        no_align: keep the given positions (no alignment search).
        z_max: clearance layer of the Eq. 1 cost, cells.
        stock_side, stock_gap, stock_row, stock_layers: the stock's side (``"+y"``…), gap
            (cells), cells per row and layers, over the machine's.
        max_cells: memory guard on grids, alignment and scene, cells (default
            :data:`pnpcam.voxel.rasterize.MAX_CELLS_DEFAULT`).
    """

    pitch_mm: float | None = None
    voxels: int | None = None
    voxels_each: bool = False
    scale: float | None = None
    units: str | None = None
    fit: str | None = None
    fill_overhangs: bool = False
    no_align: bool = False
    z_max: int | None = None
    stock_side: str | None = None
    stock_gap: int | None = None
    stock_row: int | None = None
    stock_layers: int | None = None
    max_cells: int | None = None


def load_options(structure: StructureOptions, part_mm: float) -> LoadOptions:
    """The loading options of ``structure``; ``part_mm`` is the size of one built part."""
    scale = UNITS_MM[structure.units or "mm"] * (1.0 if structure.scale is None else structure.scale)
    return LoadOptions(
        pitch_mm=structure.pitch_mm,
        voxels=structure.voxels,
        voxels_each=structure.voxels_each,
        scale=scale,
        fill_overhangs=structure.fill_overhangs,
        max_cells=MAX_CELLS_DEFAULT if structure.max_cells is None else structure.max_cells,
        part_mm=part_mm,
    )


def build_stock(base: StockSpec, side: str | None, gap: int | None, row: int | None,
                layers: int | None) -> StockSpec:
    """``base`` with the given stock options over it."""
    return StockSpec(
        side=side or base.side,
        gap_cells=base.gap_cells if gap is None else gap,
        offset_cells=base.offset_cells,
        row_cells=base.row_cells if row is None else row,
        layers=base.layers if layers is None else layers,
    )


def scene_options(structure: StructureOptions, base_stock: StockSpec, part_mm: float) -> SceneOptions:
    """The alignment/stock options of ``structure``."""
    return SceneOptions(align=not structure.no_align,
                        stock=build_stock(base_stock, structure.stock_side, structure.stock_gap,
                                          structure.stock_row, structure.stock_layers),
                        z_max=structure.z_max, pitch_mm=part_mm)


def max_plan_bytes(structure: StructureOptions) -> int:
    """The planner's memory limit, bytes: ``max_cells`` × ``PLAN_BYTES_PER_CELL`` (1 GB by default)."""
    return limit_bytes(MAX_CELLS_DEFAULT if structure.max_cells is None else structure.max_cells)


def fits_size(scene: Scene, strategy: str, structure: StructureOptions) -> bool:
    """Whether ``strategy``'s memory on ``scene`` is within :func:`max_plan_bytes`."""
    try:
        check_plan_size(scene, strategy, max_plan_bytes(structure))
    except PlanError:
        return False
    return True


def fit_capacity(target: MachineProfile) -> tuple[int, int, int]:
    """The room of machine ``target`` in parts ``(x, y, z)``: its envelope from the grid origin,
    and its Z travel under the clearance height less one layer."""
    (x0, x1), (y0, y1), (_z0, z1) = target.envelope_mm
    o = target.grid_origin_mm
    p = target.part_mm
    z_room = min(target.clearance_mm - target.tool_offset_mm[2], z1) - o[2]
    return (int((x1 - max(o[0], x0)) // p), int((y1 - max(o[1], y0)) // p), int(z_room // p) - 1)


def load_structures(structure: StructureOptions, source: str, dest: str, base_stock: StockSpec, part_mm: float,
                    progress: Progress = _quiet, machines_dirs: tuple[Path, ...] = (),
                    dialects_dirs: tuple[Path, ...] = (), strategy: str | None = None) -> tuple[Loaded, Scene]:
    """SOURCE and DEST (files or sample names) as a scene, per ``structure``: with
    ``structure.fit`` at the finest pitch that fits that machine (:func:`pnpcam.pipeline.load_fitted`),
    else by :func:`pnpcam.pipeline.load_scene` (with ``strategy``, refused early when it would be
    far over the planner's memory).  Raises PnpcamError subclasses; ``Loaded.notes`` say what was done."""
    lo = load_options(structure, part_mm)
    sopts = scene_options(structure, base_stock, part_mm)
    if structure.fit is None:
        return load_scene(source, dest, lo, sopts, progress, strategy, max_plan_bytes(structure))
    from pnpcam.machine.profile import load_profile
    from pnpcam.toolpath.generate import check_grid_fits

    target = load_profile(structure.fit, machines_dirs, dialects_dirs)
    if abs(target.part_mm - part_mm) > 1e-9:
        raise InputError(f"--fit {structure.fit}: that machine handles {target.part_mm:g} mm parts, this job "
                         f"{part_mm:g} mm (give --part-mm {target.part_mm:g}, or build for that machine)")

    def fits(scene: Scene) -> str | None:
        try:
            check_grid_fits(target, scene.shape, scene.pitch_mm)
        except ToolpathError as exc:
            return str(exc)
        return None

    return load_fitted(source, dest, lo, sopts, fit_capacity(target), fits, target.name, progress)


def structure_inputs(source: str, dest: str) -> list[tuple[str, Path]]:
    """The files a job reads for SOURCE and DEST (meshes, voxel files, bundled samples), which
    no output of it may overwrite."""
    from pnpcam.resources import resolve_structure

    return [("the source", resolve_structure(source)), ("the destination", resolve_structure(dest))]


def profile_inputs(prof: MachineProfile) -> list[tuple[str, Path]]:
    """The machine profile's and its dialect's files (also inputs no output may overwrite)."""
    return [("the machine profile", Path(prof.source)), ("the dialect", Path(prof.dialect.path))]


def plan_budget(progress: Progress, max_seconds: float | None) -> Budget:
    """Planning progress through ``progress`` every few seconds, and the ``max_seconds`` limit."""
    return Budget(max_seconds, lambda what, done, total: progress(f"{what}: {done:,} of {total:,}"))
