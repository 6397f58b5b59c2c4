"""Loading two structures into a scene, with the size guards: used by :mod:`pnpcam.app` (the
jobs the CLI runs) and the benchmarks.

:func:`load_pair` reads files (resource loading) and says what it did; :func:`load_scene`
adds the size guards and the pure alignment stage.  Every job that reads two structures and
plans one alignment goes through :func:`load_scene`, so they all scale, repair, guard and
report alike, except ``--fit`` (:func:`load_fitted`): it reads the pair once (:func:`read_pair`)
and tries pitches with :func:`fit_scene`, which makes each scene itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pnpcam.errors import EmptyGridError, InputError, PlanError, PnpcamError, VoxelizeError
from pnpcam.plan.memory import PLAN_BYTES_PER_CELL, PlanSize, estimate, gb, limit_bytes
from pnpcam.plan.model import Columns
from pnpcam.plan.registry import STRATEGIES
from pnpcam.plan.scene import Scene, SceneOptions, make_scene, scene_heights
from pnpcam.resources import resolve_structure
from pnpcam.voxel.grid import VoxelGrid
from pnpcam.voxel.io import (
    MeshData,
    RasterSpec,
    check_pitch,
    mesh_size_mm,
    read_structure,
    voxelize,
)
from pnpcam.voxel.rasterize import MAX_CELLS_DEFAULT

Progress = Callable[[str], None]

#: ``--units``: millimetres per mesh unit
UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}

def _quiet(_: str) -> None:
    return None


@dataclass(frozen=True)
class LoadOptions:
    """How to turn two structure arguments into grids.

    Attributes:
        pitch_mm: mesh millimetres per cell (after ``scale``); None = ``part_mm``, or the
            pitch ``voxels`` finds.
        voxels: target number of parts: by default one pitch for the pair, so that the larger
            structure (by volume) gets about this many parts and both keep their sizes.
        voxels_each: with ``voxels``, give each mesh its own pitch (the 0.1 behaviour).
        scale: factor from mesh units to mm (``--units`` times ``--scale``), applied first.
        fill_overhangs: fill the cells under overhangs of both structures.
        max_cells: guard on every grid, the alignment search and the scene (cells); times
            :data:`pnpcam.plan.memory.PLAN_BYTES_PER_CELL` it bounds the planner's memory (bytes).
        part_mm: edge of one built part (the machine's ``grid.part_mm``), mm.
    """

    pitch_mm: float | None = None
    voxels: int | None = None
    voxels_each: bool = False
    scale: float = 1.0
    fill_overhangs: bool = False
    max_cells: int = MAX_CELLS_DEFAULT
    part_mm: float = 10.0

    def __post_init__(self) -> None:
        if self.pitch_mm is not None and self.voxels is not None:
            raise InputError("give either --pitch or --voxels, not both")
        if self.pitch_mm is not None and not (math.isfinite(self.pitch_mm) and self.pitch_mm > 0):
            raise InputError(f"--pitch must be a positive number of mm, got {self.pitch_mm}")
        if self.voxels is not None and self.voxels < 1:
            raise InputError(f"--voxels must be at least 1, got {self.voxels}")
        if self.voxels_each and self.voxels is None:
            raise InputError("--voxels-each needs --voxels N")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"--scale must be a positive number, got {self.scale}")
        if self.max_cells < 1:
            raise InputError(f"--max-cells must be at least 1, got {self.max_cells}")
        if not (math.isfinite(self.part_mm) and self.part_mm > 0):
            raise InputError(f"the part size must be a positive number of mm, got {self.part_mm}")


@dataclass(frozen=True)
class InputRecord:
    """What loading did to one structure (printed, and recorded in the plan JSON).

    Attributes:
        role: ``"source"`` or ``"destination"``.
        file: the structure argument as given (a path, or a bundled sample's name).
        kind: ``"mesh"`` or ``"voxels"``.
        size_mm: bounding box of the mesh in mm after ``--units``/``--scale``; None for voxels.
        pitch_mm: mesh mm per cell (for a voxel file: the part size).
        scale: built size / size in the file (``--units`` × ``--scale`` × part / pitch).
        parts: occupied cells.
        repairs: repairs made while loading (merged seams, closed holes, ...).
    """

    role: str
    file: str
    kind: str
    size_mm: tuple[float, float, float] | None
    pitch_mm: float
    scale: float
    parts: int
    repairs: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"role": self.role, "file": self.file, "kind": self.kind,
                "size_mm": None if self.size_mm is None else [round(v, 6) for v in self.size_mm],
                "pitch_mm": self.pitch_mm, "scale": self.scale, "parts": self.parts,
                "repairs": list(self.repairs)}


@dataclass(frozen=True)
class Loaded:
    """Two grids and what loading did to them (notes for the user, records for the plan)."""

    source: VoxelGrid
    destination: VoxelGrid
    notes: tuple[str, ...]
    inputs: tuple[InputRecord, InputRecord]


def _fmt3(v: Any) -> str:
    return " × ".join(f"{float(x):.4g}" for x in v)


def _mesh_grids(meshes: dict[str, MeshData], opts: LoadOptions, notes: list[str]) -> dict[str, VoxelGrid]:
    """Rasterize the meshes by role at the pitch ``opts`` asks for (one pitch for the pair)."""
    fix = ("use a larger --pitch, --voxels N, or shrink the mesh with --scale/--units")
    out: dict[str, VoxelGrid] = {}
    if opts.voxels is not None and len(meshes) == 2 and not opts.voxels_each:
        # N parts for the structure with more parts at the common pitch: start from the larger
        # volume; if the other one comes out with more parts, let it set the pitch instead
        ref = max(meshes, key=lambda r: (meshes[r].volume, r == "source"))
        for _ in range(2):
            other = "destination" if ref == "source" else "source"
            g = voxelize(meshes[ref], RasterSpec(voxels=opts.voxels, max_cells=opts.max_cells))
            try:
                check_pitch(meshes[other], g.pitch_mm, opts.max_cells, "use --voxels-each")
                h = voxelize(meshes[other], RasterSpec(pitch_mm=g.pitch_mm, max_cells=opts.max_cells))
            except VoxelizeError as exc:
                raise VoxelizeError(
                    f"--voxels {opts.voxels} sets one pitch for the pair ({g.pitch_mm:.4g} mm, from "
                    f"{ref} {meshes[ref].name}), and at it: {exc}. Use --voxels-each to scale each mesh "
                    "on its own (their sizes then no longer match)"
                ) from exc
            out[ref], out[other] = g, h
            if h.count <= g.count:
                break
            ref = other
        most = max(out.values(), key=lambda x: x.count)
        off = abs(most.count - opts.voxels) / opts.voxels
        notes.append(f"--voxels {opts.voxels}: one pitch {g.pitch_mm:.4g} mm for the pair; the larger, "
                     f"{most.name}, has {most.count} parts ({100 * off:.2f} % from {opts.voxels})"
                     + ("" if off <= 0.02 else "; the part count is a step function of the pitch and no "
                        "pitch comes closer for these shapes (--voxels-each scales each on its own)"))
        return out
    for role, m in meshes.items():
        if opts.voxels is not None:
            g = voxelize(m, RasterSpec(voxels=opts.voxels, max_cells=opts.max_cells))
            off = abs(g.count - opts.voxels) / opts.voxels
            notes.append(f"--voxels {opts.voxels}: {role} {m.name} at its own pitch {g.pitch_mm:.4g} mm "
                         f"({g.count} parts, {100 * off:.2f} % from {opts.voxels})")
        else:
            pitch = opts.pitch_mm if opts.pitch_mm is not None else opts.part_mm
            check_pitch(m, pitch, opts.max_cells, fix)
            g = voxelize(m, RasterSpec(pitch_mm=pitch, max_cells=opts.max_cells))
        out[role] = g
    return out


@dataclass(frozen=True)
class ReadPair:
    """Both structures as read (meshes repaired and in mm, or voxel grids), before rasterizing."""

    items: tuple[MeshData | VoxelGrid, MeshData | VoxelGrid]
    args: tuple[str, str]
    #: the factor each mesh's coordinates were multiplied by (``LoadOptions.scale`` for a file
    #: given by path; 1 for a bundled sample, which is in mm)
    scales: tuple[float, float] = (1.0, 1.0)
    #: which arguments are bundled samples
    samples: tuple[bool, bool] = (False, False)


def read_pair(source: str, dest: str, opts: LoadOptions, progress: Progress = _quiet) -> ReadPair:
    """Read and repair both structures (file names or sample names); no rasterization.

    ``opts.scale`` (``--units`` × ``--scale``) applies to the files given by path: the bundled
    samples are in mm.  InputError when it is not 1 and both arguments are samples.
    """
    args = (source, dest)
    samples = tuple(resolve_structure(a) != Path(a) for a in args)
    if opts.scale != 1.0 and all(samples):
        raise InputError(
            f"--units/--scale (×{opts.scale:g}) apply to mesh files given by path; {source} and {dest} are "
            "bundled samples, in mm: leave the option out, or change the size with --pitch or --voxels N"
        )
    items: list[MeshData | VoxelGrid] = []
    scales: list[float] = []
    for role, arg, sample in zip(("source", "destination"), args, samples, strict=True):
        path = resolve_structure(arg)
        progress(f"reading {role} {arg}")
        scales.append(1.0 if sample else opts.scale)
        items.append(read_structure(path, scales[-1], float(opts.pitch_mm or opts.part_mm), opts.max_cells))
    return ReadPair((items[0], items[1]), args, (scales[0], scales[1]), (samples[0], samples[1]))


def load_pair(source: str, dest: str, opts: LoadOptions, progress: Progress = _quiet) -> Loaded:
    """Read, repair, scale and rasterize both structures (file names or sample names).

    Raises InputError / VoxelizeError naming the file; every step that changed something is
    in ``Loaded.notes``.
    """
    return rasterize_pair(read_pair(source, dest, opts, progress), opts, progress)


def rasterize_pair(rp: ReadPair, opts: LoadOptions, progress: Progress = _quiet) -> Loaded:
    """Rasterize the meshes of ``rp`` per ``opts`` (pure) and say what was done."""
    roles = (("source", rp.args[0]), ("destination", rp.args[1]))
    read = {"source": rp.items[0], "destination": rp.items[1]}
    meshes = {r: m for r, m in read.items() if isinstance(m, MeshData)}
    if opts.voxels is not None and not meshes:
        raise InputError("--voxels applies to meshes; voxel files have their own cells (use --pitch for "
                         "the part size)")
    notes: list[str] = []
    progress("rasterizing")
    grids = _mesh_grids(meshes, opts, notes)
    out: list[VoxelGrid] = []
    records: list[InputRecord] = []
    for i, (role, arg) in enumerate(roles):
        item = read[role]
        if isinstance(item, MeshData):
            g = grids[role]
            size = mesh_size_mm(item)
            units = rp.scales[i]
            built = opts.part_mm / g.pitch_mm  # relative to the size printed (in mm)
            scale = units * built
            zmin = float(item.vertices[:, 2].min())
            line = (f"{role} {item.name}: mesh {_fmt3(size)} mm"
                    + (f" (×{units:g} from the file's units)" if units != 1.0 else "")
                    + (" (a bundled sample, in mm: --units/--scale apply to files given by path)"
                       if rp.samples[i] and opts.scale != 1.0 else "")
                    + f", pitch {g.pitch_mm:.4g} mm -> {g.count} parts {list(g.shape)}")
            if abs(built - 1.0) > 1e-9:
                line += (f"; built with {opts.part_mm:g} mm parts it is scaled by {built:.4g} "
                         f"({_fmt3(np.asarray(g.shape) * opts.part_mm)} mm)")
            notes.append(line)
            notes += [f"{role} {item.name}: repaired: {r}" for r in item.repairs]
            if abs(zmin) > 1e-9 * max(1.0, float(size.max())):
                notes.append(f"{role} {item.name}: dropped to the floor (its lowest point was at z {zmin:.4g} mm)")
            rec = InputRecord(role, arg, "mesh", (float(size[0]), float(size[1]), float(size[2])),
                              g.pitch_mm, scale, g.count, item.repairs)
        else:
            g = item
            scale = opts.part_mm / g.pitch_mm
            notes.append(f"{role} {g.name}: voxel file, {g.count} parts {list(g.shape)}, cells of {g.pitch_mm:g} mm"
                         + (f"; built with {opts.part_mm:g} mm parts it is scaled by {scale:.4g}"
                            if abs(scale - 1.0) > 1e-9 else "")
                         + ("; --units/--scale apply to meshes only" if rp.scales[i] != 1.0 else ""))
            rec = InputRecord(role, arg, "voxels", None, g.pitch_mm, scale, g.count, ())
        if opts.fill_overhangs:
            before = g.count
            g, added = g.with_overhangs_filled()
            if added:
                ratio = g.count / max(before, 1)
                notes.append(("warning: " if ratio >= 1.5 else "")
                             + f"--fill-overhangs added {added} parts under overhangs of {role} {g.name} "
                             f"({before} -> {g.count} parts, {ratio:.2f}×)")
                rec = InputRecord(rec.role, rec.file, rec.kind, rec.size_mm, rec.pitch_mm, rec.scale,
                                  g.count, (*rec.repairs, f"--fill-overhangs added {added} parts"))
        out.append(g)
        records.append(rec)
    return Loaded(out[0], out[1], tuple(notes), (records[0], records[1]))


def check_scene_size(source: VoxelGrid, dest: VoxelGrid, sopts: SceneOptions, max_cells: int) -> None:
    """Refuse, before any array exists, an alignment search or a common grid over ``max_cells``.

    The alignment's FFT works on ``(sx + dx − 1) × (sy + dy − 1) × min(sz, dz)`` cells; the
    scene is at most the two footprints side by side plus the stock rows.
    """
    check_scene_dims(f"{source.name} -> {dest.name}", source.shape, dest.shape, source.count, dest.count,
                     sopts, max_cells, "")


def check_scene_dims(what: str, s_shape: tuple[float, float, float], d_shape: tuple[float, float, float],
                     n_src: float, n_dst: float, sopts: SceneOptions, limit: int, about: str,
                     slack: float = 1.0) -> None:
    """:func:`check_scene_size` on (possibly estimated, float) shapes and counts.

    ``about`` is ``""`` for exact figures or ``"about "`` for estimates made before
    rasterizing; those are refused only beyond ``slack × limit`` (the exact check follows).
    """
    sx, sy, sz = (float(v) for v in s_shape)
    dx, dy, dz = (float(v) for v in d_shape)
    lim = f"{limit:,}"

    def dims(*v: float) -> str:
        return "×".join(f"{x:.0f}" for x in v)

    if sopts.align:
        fft = (sx + dx - 1) * (sy + dy - 1) * min(sz, dz)
        if fft > slack * limit:
            raise VoxelizeError(
                f"{what}: aligning grids of {about}{dims(sx, sy, sz)} and {dims(dx, dy, dz)} cells searches "
                f"{about}{fft:,.0f} cells, over the limit of {lim}; use fewer parts (a larger --pitch, "
                "a smaller --voxels), --no-align, or raise --max-cells"
            )
    st = sopts.stock
    fx, fy = sx + dx, sy + dy
    n_stock = abs(n_src - n_dst)
    along_x = st.side in ("+y", "-y")
    length = float(st.row_cells or (fx if along_x else fy))
    rows = math.ceil(n_stock / (length * st.layers)) if n_stock >= 1 else 0
    extra = st.gap_cells + rows if rows else 0
    if along_x:
        nx, ny = max(fx, st.offset_cells + length), fy + extra
    else:
        nx, ny = fx + extra, max(fy, st.offset_cells + length)
    nz = max(sz, dz, float(st.layers))
    cells = nx * ny * nz
    if cells > slack * limit:
        raise VoxelizeError(
            f"{what}: the common grid (both structures and {about}{n_stock:,.0f} stock parts) would need up to "
            f"{about}{dims(nx, ny, nz)} = {cells:,.0f} cells, over the limit of {lim}; "
            "use fewer parts (a larger --pitch, a smaller --voxels) or raise --max-cells"
        )


#: slack of the estimates made before rasterizing (the exact check follows it)
_ESTIMATE_SLACK = 1.25


def precheck_pair(rp: ReadPair, opts: LoadOptions, sopts: SceneOptions) -> None:
    """Estimate every grid, the alignment search and the scene from the meshes' sizes and
    volumes, and refuse (with ``_ESTIMATE_SLACK``) before rasterizing anything.

    The pitch of ``--voxels N`` is estimated as ``(volume / N)^(1/3)``; a grid as
    ``extent / pitch`` cells per axis and ``volume / pitch³`` parts.
    """
    pitch = _estimated_pitches(rp, opts)
    shapes: list[tuple[float, float, float]] = []
    counts: list[float] = []
    for i, item in enumerate(rp.items):
        if isinstance(item, MeshData):
            p = np.float64(pitch[i])
            if not (np.isfinite(p) and p > 0):
                return  # the per-mesh guard names a bad pitch exactly
            with np.errstate(over="ignore", divide="ignore"):
                e = np.maximum(mesh_size_mm(item) / p, 1.0)
                shapes.append((float(e[0]), float(e[1]), float(e[2])))
                counts.append(float(np.float64(item.volume) / p / p / p))
            if shapes[-1][0] * shapes[-1][1] * shapes[-1][2] > _ESTIMATE_SLACK * opts.max_cells:
                return  # the per-mesh guard names this one exactly (check_pitch / voxelize)
        else:
            shapes.append(tuple(float(v) for v in item.shape))  # type: ignore[arg-type]
            counts.append(float(item.count))
    names = [getattr(x, "name", "") for x in rp.items]
    check_scene_dims(f"{names[0]} -> {names[1]}", shapes[0], shapes[1], counts[0], counts[1], sopts,
                     opts.max_cells, "about ", _ESTIMATE_SLACK)


def plan_refusal(what: str, strategy: str, size: PlanSize, limit: int, trial: str = "",
                 slack: float = 1.0) -> PlanError | None:
    """The refusal of ``strategy`` on a job of ``size`` when its memory estimate exceeds
    ``slack × limit`` bytes (or GOS's own pair limit), saying what would fit within ``limit``;
    None when it fits.  ``trial``: how an estimated ``size`` was found (the figures are then
    "about")."""
    about = "about " if trial else ""
    from pnpcam.plan.strategies import GOS_MAX_PAIRS

    est = estimate(strategy, size)
    if strategy == "gos" and size.moves > GOS_MAX_PAIRS:
        return PlanError(
            f"{what}: GOS would assign {about}{size.moves:,} pairs{trial}; it refuses more than {GOS_MAX_PAIRS:,} "
            f"(one dense assignment, O(n³) time, {est.describe()}) — use opt (the same cost, by a "
            "column flow), los, gss or rss")
    if est.total <= slack * limit:
        return None
    fits = [s for s in STRATEGIES if s != strategy and estimate(s, size).total <= limit
            and not (s == "gos" and size.moves > GOS_MAX_PAIRS)]
    need = -(-est.total // PLAN_BYTES_PER_CELL)
    return PlanError(
        f"{what}: strategy {strategy} would need {about}{est.describe()} ({size.moves:,} moves on "
        f"{size.columns:,} grid columns{trial}), over the planner's memory limit of {gb(limit)} "
        f"(--max-cells × {PLAN_BYTES_PER_CELL} bytes); use "
        + (f"--strategy {' or '.join(fits)} (within the limit), " if fits else "")
        + f"fewer parts (a larger --pitch, a smaller --voxels), or --max-cells {need:,} if this computer "
        "has the memory")


def check_plan_size(scene: Scene, strategy: str, limit: int) -> None:
    """Refuse, before planning, a strategy whose memory (:func:`pnpcam.plan.memory.estimate`,
    from the sizes of its own data structures on this scene) would exceed ``limit`` bytes."""
    h0, hf = scene_heights(scene)
    err = plan_refusal(f"{scene.names[0]} -> {scene.names[1]}", strategy,
                        PlanSize.of(Columns(h0, hf, scene.z_max)), limit)
    if err is not None:
        raise err


#: cells of the coarse trial grid :func:`precheck_plan` rasterizes
_COARSE_CELLS = 200_000


def _estimated_pitches(rp: ReadPair, opts: LoadOptions) -> dict[int, float]:
    """The pitch of each mesh of ``rp`` (by index) ``opts`` asks for, mm: ``pitch_mm`` (or
    ``part_mm``), or for ``voxels N`` ``(volume / N)^(1/3)`` of the larger mesh (one pitch for
    the pair) or of each (``voxels_each``)."""
    meshes = {i: m for i, m in enumerate(rp.items) if isinstance(m, MeshData)}
    if opts.voxels is None:
        return dict.fromkeys(meshes, opts.pitch_mm if opts.pitch_mm is not None else opts.part_mm)
    if len(meshes) == 2 and not opts.voxels_each:
        big = max(meshes.values(), key=lambda m: m.volume)
        return dict.fromkeys(meshes, (big.volume / opts.voxels) ** (1 / 3))
    return {i: (m.volume / opts.voxels) ** (1 / 3) for i, m in meshes.items()}


def precheck_plan(rp: ReadPair, opts: LoadOptions, sopts: SceneOptions, strategy: str, limit: int) -> None:
    """Refuse ``strategy`` early, before rasterizing, when a coarse trial shows its memory far
    over ``limit`` bytes (or GOS far over its pair limit).

    First an upper bound with no trial: at most both structures' parts as moves and both
    footprints as columns; when that fits, nothing more is done.  Otherwise both meshes are
    rasterized at a pitch ``k`` times coarser (about ``_COARSE_CELLS`` cells in all) and
    aligned; columns scale as ``k²`` and moves as ``k³`` (:meth:`PlanSize.scaled`).  Refused
    only beyond twice the limit (the exact :func:`check_plan_size` follows the real scene); a
    trial that cannot be built (overhangs, voxel files) is skipped.
    """
    from pnpcam.plan.strategies import GOS_MAX_PAIRS

    if not all(isinstance(m, MeshData) for m in rp.items):
        return
    pitch = _estimated_pitches(rp, opts)
    cells = 0.0
    parts = 0.0
    footprint = [0.0, 0.0]
    for i, m in enumerate(rp.items):
        assert isinstance(m, MeshData)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            ext = np.maximum(mesh_size_mm(m) / np.float64(pitch[i]), 1.0)
            one = float(np.prod(ext))
            parts += float(np.float64(m.volume) / np.float64(pitch[i]) ** 3)
        if not (math.isfinite(one) and one <= _ESTIMATE_SLACK * opts.max_cells):
            return  # the grid guard names this mesh exactly
        cells += one
        footprint = [footprint[0] + float(ext[0]), footprint[1] + float(ext[1])]
    cols = _ESTIMATE_SLACK * footprint[0] * footprint[1]
    upper = PlanSize(math.ceil(_ESTIMATE_SLACK * parts), math.ceil(cols), math.ceil(cols), math.ceil(cols))
    if estimate(strategy, upper).total <= limit and not (strategy == "gos" and upper.moves > GOS_MAX_PAIRS):
        return
    if cells <= 4 * _COARSE_CELLS:
        return  # small: the exact check costs nothing
    k = (cells / _COARSE_CELLS) ** (1 / 3)
    try:
        grids = []
        for i, m in enumerate(rp.items):
            assert isinstance(m, MeshData)
            g = voxelize(m, RasterSpec(pitch_mm=pitch[i] * k, max_cells=opts.max_cells))
            grids.append(g.with_overhangs_filled()[0] if opts.fill_overhangs else g)
        trial = make_scene(grids[0], grids[1], SceneOptions(align=sopts.align, stock=sopts.stock))
    except PnpcamError:
        return
    h0, hf = scene_heights(trial)
    size = PlanSize.of(Columns(h0, hf, trial.z_max)).scaled(k)
    err = plan_refusal(f"{trial.names[0]} -> {trial.names[1]}", strategy, size, limit,
                       f", estimated from a trial {k:.3g} times coarser", slack=2.0)
    if strategy == "gos" and size.moves <= 2 * GOS_MAX_PAIRS:
        return  # near GOS's own limit: the exact count decides
    if err is not None:
        raise err


def load_scene(source: str, dest: str, opts: LoadOptions, sopts: SceneOptions,
               progress: Progress = _quiet, strategy: str | None = None,
               max_plan_bytes: int | None = None) -> tuple[Loaded, Scene]:
    """Load both structures and build the scene, with every size guard before allocation.

    With ``strategy``, it is also refused early when its memory would be far over
    ``max_plan_bytes`` (default :func:`pnpcam.plan.memory.limit_bytes` of ``opts.max_cells``).
    """
    rp = read_pair(source, dest, opts, progress)
    precheck_pair(rp, opts, sopts)
    if strategy is not None:
        precheck_plan(rp, opts, sopts, strategy,
                      max_plan_bytes if max_plan_bytes is not None else limit_bytes(opts.max_cells))
    loaded = rasterize_pair(rp, opts, progress)
    check_scene_size(loaded.source, loaded.destination, sopts, opts.max_cells)
    progress("aligning and classifying")
    return loaded, make_scene(loaded.source, loaded.destination, sopts)


def load_fitted(source: str, dest: str, opts: LoadOptions, sopts: SceneOptions,
                capacity_cells: tuple[int, int, int], fits: Callable[[Scene], str | None], machine: str,
                progress: Progress = _quiet) -> tuple[Loaded, Scene]:
    """``--fit``: refuse a given pitch (``opts.pitch_mm``, ``opts.voxels``: the fit chooses it),
    read both structures once (:func:`read_pair`) and find the finest pitch at which the job
    fits ``machine`` (:func:`fit_scene`)."""
    if opts.pitch_mm is not None or opts.voxels is not None:
        raise InputError(f"--fit {machine} chooses the pitch: leave out --pitch and --voxels")
    rp = read_pair(source, dest, opts, progress)
    return fit_scene(rp, opts, sopts, capacity_cells, fits, machine, progress)


def fit_scene(rp: ReadPair, opts: LoadOptions, sopts: SceneOptions, capacity_cells: tuple[int, int, int],
              fits: Callable[[Scene], str | None], machine: str,
              progress: Progress = _quiet) -> tuple[Loaded, Scene]:
    """The finest pitch (largest build, within 5 %) at which the job fits a machine.

    ``capacity_cells`` is the machine's room in parts ``(x, y, z)``; ``fits(scene)`` returns
    None when the scene fits and else the reason.  One pitch for the pair, from
    ``max(extent / capacity)`` over axes and meshes, raised by 5 % until ``fits`` agrees;
    ``opts.pitch_mm`` and ``opts.voxels`` are not used (:func:`load_fitted` refuses them).
    """
    meshes = [m for m in rp.items if isinstance(m, MeshData)]
    if not meshes:
        raise InputError(f"--fit {machine} scales meshes; voxel files have their own cells")
    cap = np.maximum(np.asarray(capacity_cells, dtype=np.float64), 1.0)
    if (np.asarray(capacity_cells) < 1).any():
        raise InputError(f"--fit {machine}: the machine has no room for one part ({list(capacity_cells)} parts)")
    ext = np.max([mesh_size_mm(m) for m in meshes], axis=0)
    pitch = float(max((ext / cap).max(), 1e-12))
    why = ""
    first = ""
    pitch0 = pitch
    for tries in range(1, 61):
        o = LoadOptions(pitch_mm=pitch, scale=opts.scale, fill_overhangs=opts.fill_overhangs,
                        max_cells=opts.max_cells, part_mm=opts.part_mm)
        try:
            precheck_pair(rp, o, sopts)
            loaded = rasterize_pair(rp, o)
            check_scene_size(loaded.source, loaded.destination, sopts, opts.max_cells)
            scene = make_scene(loaded.source, loaded.destination, sopts)
        except EmptyGridError as exc:
            why = f"{exc.name} ({exc.size()} mm) gets no part: no cell centre falls inside it"
            scene = None
        except VoxelizeError as exc:
            why = str(exc)
            scene = None
        if scene is not None:
            reason = fits(scene)
            if reason is None:
                note = (f"--fit {machine}: pitch {pitch:.4g} mm for the pair, the finest (within 5 %) at which "
                        f"the job ({list(scene.shape)} parts) fits; tried {tries} pitches")
                progress(f"fitted to {machine}")
                return Loaded(loaded.source, loaded.destination, (*loaded.notes, note), loaded.inputs), scene
            why = reason
        first = first or why
        pitch *= 1.05
    raise VoxelizeError(f"--fit {machine}: no pitch from {pitch0:.4g} to {pitch / 1.05:.4g} mm fits the machine. "
                        f"At {pitch0:.4g} mm: {first}. At {pitch / 1.05:.4g} mm: {why}. --fit chooses one pitch "
                        "for the pair: bring the meshes nearer in size (--units/--scale, which apply to files "
                        "given by path), or leave out --fit and give --pitch MM or --voxels N")
