"""Reading structures from files: meshes (via trimesh) and voxel files (.npy, .binvox, .vox).

This is resource loading, the one place of the voxel stage that does I/O.  The result of
:func:`read_structure` is either a :class:`MeshData` (to be rasterized) or a voxel grid.
"""

from __future__ import annotations

import math
import os
import struct
import tokenize
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pnpcam.errors import EmptyGridError, InputError, VoxelizeError
from pnpcam.voxel.grid import VoxelGrid
from pnpcam.voxel.rasterize import MAX_CELLS_DEFAULT, grid_shape, rasterize
from pnpcam.voxel.vox_format import parse_vox

#: mesh coordinates beyond this (mm, after --units/--scale) are refused: trimesh merges
#: vertices on an integer grid of 1e-8, which overflows int64 beyond ~9e10
MAX_COORD_MM = 1e10

#: a hole patch may change the enclosed volume by at most this share before the mesh is
#: refused (a flat hole has one patch; a bent one is a guess: see :func:`_patch_uncertainty`)
HOLE_VOLUME_TOLERANCE = 0.01

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".3mf")
VOXEL_SUFFIXES = (".npy", ".binvox", ".vox")


@dataclass(frozen=True)
class MeshData:
    """A closed triangle mesh ready for rasterization.

    Attributes:
        vertices: ``float64`` ``(nv, 3)``, mesh units (mm), +z up.
        faces: ``int64`` ``(nf, 3)``, outward orientation.
        volume: enclosed volume in mesh units³.
        name: file name for messages.
        repairs: human-readable notes on repairs applied while loading.
    """

    vertices: npt.NDArray[np.float64]
    faces: npt.NDArray[np.int64]
    volume: float
    name: str
    repairs: tuple[str, ...] = ()


@dataclass(frozen=True)
class RasterSpec:
    """How to rasterize a mesh: exactly one of ``pitch_mm`` or ``voxels``.

    Attributes:
        pitch_mm: rasterization pitch in mesh units (mm).
        voxels: target number of cells; the pitch is searched (within 2 % when possible).
        max_cells: memory guard on the grid size.
    """

    pitch_mm: float | None = None
    voxels: int | None = None
    max_cells: int = MAX_CELLS_DEFAULT

    def __post_init__(self) -> None:
        if (self.pitch_mm is None) == (self.voxels is None):
            raise VoxelizeError("give exactly one of --pitch MM or --voxels N")
        if self.pitch_mm is not None and not (math.isfinite(self.pitch_mm) and self.pitch_mm > 0):
            raise VoxelizeError(f"--pitch must be a positive number of mm, got {self.pitch_mm}")
        if self.voxels is not None and self.voxels < 1:
            raise VoxelizeError(f"--voxels must be at least 1, got {self.voxels}")


def read_mesh(path: str | os.PathLike[str], scale: float = 1.0) -> MeshData:
    """Load, repair and check a mesh file; coordinates are multiplied by ``scale`` (to mm).

    Repairs, each reported in ``MeshData.repairs``: vertices merged by position alone (seams
    of UV maps and normals split a closed surface), degenerate triangles dropped, small holes
    closed (``trimesh.repair.fill_holes``), winding made consistent, inside-out normals
    flipped.  Raises InputError naming the file and the problem: unreadable file, NaN or
    infinite coordinates, edges shared by more than two triangles (non-manifold), loose
    triangles (a soup), holes too big to close, and holes whose patch changes the volume by
    more than :data:`HOLE_VOLUME_TOLERANCE` (bent holes: the patch is a guess).
    """
    import trimesh  # imported lazily: it is slow to import and unused for voxel files

    path = Path(path)
    name = path.name
    kind = path.suffix.lower().lstrip(".").upper()
    try:
        # infinite coordinates make the loaders' normals NaN; numpy's warnings about it would
        # come before the one error that names the vertex (below)
        with np.errstate(all="ignore"):
            loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many unrelated types for bad files
        raise InputError(
            f"{path}: not a valid {kind} file ({type(exc).__name__}: {exc}); "
            "export it again from the modelling program"
        ) from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError(f"{path}: not a valid {kind} file, or an empty one: no triangles could be read; "
                         "export it again from the modelling program")
    mesh = loaded
    bad = ~np.isfinite(np.asarray(mesh.vertices, dtype=np.float64)).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{path}: {int(bad.sum())} vertices have NaN or infinite coordinates (first: vertex "
            f"{first}); repair the mesh in a mesh editor"
        )
    if not (math.isfinite(scale) and scale > 0):
        raise InputError(f"--scale must be a positive number, got {scale}")
    repairs: list[str] = []
    if scale != 1.0:
        mesh.apply_scale(scale)
    reach = float(np.abs(np.asarray(mesh.vertices, dtype=np.float64)).max())
    if reach > MAX_COORD_MM:
        raise InputError(
            f"{path}: coordinates reach {reach:.3g} mm, beyond ±{MAX_COORD_MM:.0e} mm (10,000 km); "
            "check the file's units (--units, --scale) or re-export it"
        )
    mesh.merge_vertices()  # by position where no UVs/normals differ (every STL), silently
    nv = len(mesh.vertices)
    counts = _edge_counts(mesh)
    open_before = counts[0]
    if open_before:
        mesh.merge_vertices(merge_tex=True, merge_norm=True)  # and across UV/normal seams
    nf = len(mesh.faces)
    keep = mesh.nondegenerate_faces()
    if not keep.all():
        mesh.update_faces(keep)
        mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise InputError(f"{path}: every triangle is degenerate (zero area)")
    if len(mesh.vertices) < nv and open_before:
        repairs.append(f"merged {nv - len(mesh.vertices)} vertices split along UV/normal seams "
                       f"({open_before} open edges before)")
    if len(mesh.faces) < nf:
        repairs.append(f"dropped {nf - len(mesh.faces)} degenerate (zero-area) triangles")
    if open_before or len(mesh.faces) < nf:
        counts = _edge_counts(mesh)
    open_edges, shared = counts
    if shared:
        raise InputError(
            f"{path}: {shared} edges are shared by more than two triangles (non-manifold: bodies "
            "touching along an edge, or duplicated faces); separate the bodies or remove the "
            "duplicates in a mesh editor"
        )
    if open_edges:
        lonely = _loose_faces(mesh)
        if lonely > 0.5 * len(mesh.faces):
            raise InputError(
                f"{path}: {lonely} of {len(mesh.faces)} triangles share no edge with another (loose "
                "triangles, a 'triangle soup'); it has no inside: export a closed, connected surface"
            )
        old_faces = np.asarray(mesh.faces, dtype=np.int64).copy()
        trimesh.repair.fill_holes(mesh)
        left, shared = _edge_counts(mesh)
        if left or shared:
            raise InputError(
                f"{path}: the mesh is not closed: {left} open edges remain after closing small "
                "holes; close the holes in a mesh editor so inside and outside are defined"
            )
        vol_closed = abs(float(mesh.volume))
        guess = _patch_uncertainty(np.asarray(mesh.vertices, dtype=np.float64), old_faces,
                                   np.asarray(mesh.faces, dtype=np.int64))
        share = guess / max(vol_closed, 1e-300)
        if share > HOLE_VOLUME_TOLERANCE:
            raise InputError(
                f"{path}: a hole of {open_edges} open edges is not flat, so closing it is a guess that "
                f"changes the enclosed volume by up to {guess:,.6g} mm³ ({100 * share:.3g} % of the "
                f"{vol_closed:,.6g} mm³ it would enclose; the limit is {100 * HOLE_VOLUME_TOLERANCE:g} %); "
                "close the hole in a mesh editor"
            )
        repairs.append(f"closed holes ({open_edges} open edges"
                       + (f"; the patches change the volume by up to {100 * share:.2g} %)" if share > 1e-9 else ")"))
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
        repairs.append("made triangle winding consistent")
    if mesh.volume < 0:
        mesh.invert()
        repairs.append("flipped inside-out normals")
    vol = float(mesh.volume)
    if not (vol > 0):
        raise InputError(f"{path}: the mesh encloses no volume")
    return MeshData(
        np.asarray(mesh.vertices, dtype=np.float64).copy(),
        np.asarray(mesh.faces, dtype=np.int64).copy(),
        vol,
        name,
        tuple(repairs),
    )


def _patch_uncertainty(vertices: npt.NDArray[np.float64], old_faces: npt.NDArray[np.int64],
                       new_faces: npt.NDArray[np.int64]) -> float:
    """How much the triangles a hole filler added (``new_faces`` less ``old_faces``) could
    change the enclosed volume, in mesh units³: for each patch (added triangles connected by
    vertices), the volume between it and the fan from its vertices' centroid, another patch
    on the same boundary.  0 for a flat hole (both patches lie in its plane); a bent hole's
    two diagonals differ by twice this."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(new_faces) >= len(old_faces) and np.array_equal(new_faces[: len(old_faces)], old_faces):
        added = new_faces[len(old_faces):]  # trimesh appends its patches
    else:
        seen = {tuple(sorted(f)) for f in old_faces.tolist()}
        added = np.asarray([f for f in new_faces.tolist() if tuple(sorted(f)) not in seen],
                           dtype=np.int64).reshape(-1, 3)
    if len(added) == 0:
        return 0.0
    used, local = np.unique(added, return_inverse=True)
    local = local.reshape(-1, 3)
    rows = np.concatenate([local[:, 0], local[:, 1]])
    cols = np.concatenate([local[:, 1], local[:, 2]])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(used), len(used)))
    _, label = connected_components(graph, directed=False)
    pts = vertices[used]
    total = 0.0
    for comp in np.unique(label):
        centre = pts[label == comp].mean(axis=0)
        tri = pts[local[label[local[:, 0]] == comp]] - centre  # (k, 3, 3)
        total += abs(float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()) / 6.0)
    return total


def _edge_keys(mesh: object) -> npt.NDArray[np.int64]:
    """One ``int64`` key per face edge (``3 · faces``, face-major), equal for shared edges."""
    import trimesh

    assert isinstance(mesh, trimesh.Trimesh)
    e = np.asarray(mesh.edges_sorted, dtype=np.int64)
    keys: npt.NDArray[np.int64] = e[:, 0] * np.int64(len(mesh.vertices)) + e[:, 1]
    return keys


def _edge_counts(mesh: object) -> tuple[int, int]:
    """``(open edges, edges shared by more than two faces)`` of a trimesh mesh."""
    _, counts = np.unique(_edge_keys(mesh), return_counts=True)
    return int((counts == 1).sum()), int((counts > 2).sum())


def _loose_faces(mesh: object) -> int:
    """Triangles that share no edge with any other triangle."""
    _, inv, counts = np.unique(_edge_keys(mesh), return_inverse=True, return_counts=True)
    per_face = counts[np.asarray(inv).reshape(-1)].reshape(-1, 3)
    return int((per_face == 1).all(axis=1).sum())


def mesh_size_mm(mesh: MeshData) -> npt.NDArray[np.float64]:
    """Bounding-box extent of ``mesh``, ``float64 (3,)`` mm."""
    ext: npt.NDArray[np.float64] = mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)
    return ext


def check_pitch(mesh: MeshData, pitch: float, max_cells: int, fix: str) -> None:
    """Refuse, before any array exists, a pitch whose grid would exceed ``max_cells``.

    The estimate is done in floating point, so absurd pitches (1e-300) give a sentence, not
    an overflow.  ``fix`` names the option(s) that help, for the message.
    """
    if not (math.isfinite(pitch) and pitch > 0):
        raise VoxelizeError(f"{mesh.name}: the pitch must be a positive number of mm, got {pitch}")
    ext = mesh_size_mm(mesh)
    with np.errstate(over="ignore"):
        n = np.maximum(1.0, np.asarray(ext, dtype=np.float64) / pitch + 1.0)
        cells = float(n[0] * n[1] * n[2])  # inf for absurd pitches: still refused below
    if cells > max_cells:
        size = " × ".join(f"{float(e):.4g}" for e in ext)
        raise VoxelizeError(
            f"{mesh.name}: the mesh is {size} mm; at pitch {pitch:.4g} mm its grid would need about "
            f"{cells:.3g} cells (limit {max_cells:,}); {fix}"
        )


def voxelize(mesh: MeshData, spec: RasterSpec) -> VoxelGrid:
    """Rasterize ``mesh`` per ``spec`` into a grid cropped to its parts (pure).

    With ``spec.voxels`` = N the pitch is searched: fixed-point steps
    ``pitch ← pitch · (count / N)^(1/3)`` from ``(volume / N)^(1/3)``, then bisection between
    the closest pitches above and below N (the count is a step function of the pitch, for a
    box a product of three integers), keeping the grid whose count is closest to N.
    """
    if spec.pitch_mm is not None:
        check_pitch(mesh, spec.pitch_mm, spec.max_cells,
                    "use a larger --pitch, --voxels N, or shrink the mesh with --scale/--units")
        return _grid(mesh, spec.pitch_mm, spec.max_cells)
    target = int(spec.voxels or 0)
    extent = mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)
    fill = mesh.volume / max(float(np.prod(extent)), 1e-300)  # share of the bounding box inside
    if target / max(fill, 1e-12) > spec.max_cells:  # refuse before the search allocates anything
        raise VoxelizeError(
            f"{mesh.name}: --voxels {target:,} needs a grid of about {target / max(fill, 1e-12):,.0f} cells "
            f"(the mesh fills {100 * fill:.3g} % of its bounding box), over the limit of "
            f"{spec.max_cells:,}; ask for fewer voxels or raise --max-cells"
        )
    tried: dict[tuple[float, tuple[float, float, float]], VoxelGrid] = {}

    def at(pitch: float, phase: tuple[float, float, float]) -> VoxelGrid:
        key = (pitch, phase)
        if key not in tried:
            nx, ny, nz = grid_shape(extent + 1.0 * pitch, pitch)
            if nx * ny * nz > spec.max_cells:  # the memory guard applies to the search too
                raise VoxelizeError(
                    f"{mesh.name}: --voxels {target} needs a grid over the {spec.max_cells:,}-cell "
                    "limit; ask for fewer voxels"
                )
            tried[key] = _grid(mesh, pitch, spec.max_cells, allow_empty=True, phase=phase)
        return tried[key]

    def close_enough(g: VoxelGrid) -> bool:
        return abs(g.count - target) <= 0.005 * target

    zero = (0.0, 0.0, 0.0)
    pitch = (mesh.volume / target) ** (1.0 / 3.0)
    for _ in range(8):
        g = at(pitch, zero)
        if g.count and close_enough(g):
            return g
        pitch *= (g.count / target) ** (1.0 / 3.0) if g.count else 0.5
    # the count is a step function of the pitch (for a box, a product of three integers):
    # bisect to the step that crosses N, for the plain grid and, if that misses, for grids
    # shifted by half a cell (which reach the counts in between for blocky models)
    for phase in (zero, (0.5, 0.0, 0.0), (0.0, 0.5, 0.0), (0.5, 0.5, 0.0), (0.0, 0.0, 0.5),
                  (0.5, 0.0, 0.5), (0.0, 0.5, 0.5), (0.5, 0.5, 0.5)):
        found = _bisect(at, phase, target, [p for (p, _), _g in tried.items()], close_enough)
        if found is not None:
            return found
    hits = [g for g in tried.values() if g.count]
    if not hits:
        raise VoxelizeError(f"{mesh.name}: no pitch gives a non-empty grid for --voxels {target}")
    return min(hits, key=lambda g: (abs(g.count - target), g.pitch_mm))


def _bisect(at: Callable[[float, tuple[float, float, float]], VoxelGrid], phase: tuple[float, float, float],
            target: int, pitches: list[float], ok: Callable[[VoxelGrid], bool]) -> VoxelGrid | None:
    """Bisect the pitch at ``phase`` between counts above and below ``target``."""
    above = [p for p in pitches if at(p, phase).count >= target]
    below = [p for p in pitches if 0 < at(p, phase).count <= target]
    for _ in range(10):  # widen the bracket if the tried pitches all fall on one side
        if above and below:
            break
        if not above:
            p = min(pitches) * 0.97
            pitches = [*pitches, p]
            if at(p, phase).count >= target:
                above.append(p)
        else:
            p = max(pitches) * 1.03
            pitches = [*pitches, p]
            if 0 < at(p, phase).count <= target:
                below.append(p)
    if not above or not below:
        return None
    lo, hi = max(above), min(below)
    for _ in range(40):
        if hi - lo <= 1e-9 * hi:
            break
        mid = 0.5 * (lo + hi)
        g = at(mid, phase)
        if g.count and ok(g):
            return g
        if g.count >= target:
            lo = mid
        else:
            hi = mid
    return None


def _grid(mesh: MeshData, pitch: float, max_cells: int, allow_empty: bool = False,
          phase: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> VoxelGrid:
    occ = rasterize(mesh.vertices, mesh.faces, pitch, name=mesh.name, max_cells=max_cells, phase=phase)
    lo = mesh.vertices.min(axis=0) - np.asarray(phase) * pitch
    origin = (round(float(lo[0]) / pitch), round(float(lo[1]) / pitch))
    g = VoxelGrid(occ, pitch, mesh.name, origin)
    if not occ.any():
        if allow_empty:
            return g
        e = mesh_size_mm(mesh)
        raise EmptyGridError(mesh.name, (float(e[0]), float(e[1]), float(e[2])), pitch)
    return g.cropped()


def read_voxels(path: str | os.PathLike[str], pitch_mm: float, max_cells: int = MAX_CELLS_DEFAULT) -> VoxelGrid:
    """Load a voxel file (``.npy``, ``.binvox`` or ``.vox``) as a grid of ``pitch_mm`` parts.

    ``.npy`` must hold a 3-D array of bools or integers (non-zero = occupied), axes
    ``(x, y, z)`` with z up.  The structure is cropped and dropped onto the floor.  The grid
    size is read from the file's header and checked against ``max_cells`` before the cells
    are read.
    """
    path = Path(path)
    suffix = path.suffix.lower()

    def guard(shape: tuple[int, ...]) -> None:
        cells = math.prod(int(n) for n in shape)
        if cells > max_cells:
            raise VoxelizeError(
                f"{path}: the voxel grid is {' × '.join(str(int(n)) for n in shape)} = {cells:,} cells, "
                f"over the limit of {max_cells:,}; raise --max-cells if the memory is there "
                "(about 6 bytes per cell), or downsample the file"
            )

    try:
        if suffix == ".npy":
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
            if arr.ndim != 3 or not (np.issubdtype(arr.dtype, np.integer) or arr.dtype == bool):
                raise InputError(
                    f"{path}: .npy must hold a 3-D bool or integer array (x, y, z), "
                    f"got {arr.dtype} {arr.shape}"
                )
            guard(arr.shape)
            occ = np.asarray(arr) != 0
            del arr
        elif suffix == ".binvox":
            from trimesh.exchange.binvox import load_binvox

            guard(_binvox_dims(path))
            with path.open("rb") as fh:
                vg = load_binvox(fh)
            occ = np.asarray(vg.matrix, dtype=bool)
        elif suffix == ".vox":
            occ = parse_vox(path.read_bytes(), str(path), max_cells)
        else:
            raise InputError(f"{path}: unknown voxel file type {suffix!r}")
    except (InputError, VoxelizeError):
        raise
    except (OSError, ValueError, EOFError, IndexError, TypeError, KeyError, SyntaxError,
            tokenize.TokenError, struct.error) as exc:  # what numpy's header parser and trimesh raise
        raise InputError(f"{path}: cannot be read ({type(exc).__name__}: {exc})") from exc
    if occ.ndim != 3:
        raise InputError(f"{path}: the voxel grid must be 3-D, got shape {occ.shape}")
    if not occ.any():
        raise InputError(f"{path}: the voxel file has no occupied cell")
    return VoxelGrid(occ, pitch_mm, path.name).cropped()


def _binvox_dims(path: Path) -> tuple[int, int, int]:
    """The ``dim`` line of a ``.binvox`` header (read without the data)."""
    with path.open("rb") as fh:
        head = fh.read(1024)
    if not head.startswith(b"#binvox"):
        raise InputError(f"{path}: not a binvox file (missing '#binvox' header)")
    for line in head.split(b"\n")[1:]:
        parts = line.split()
        if parts[:1] == [b"dim"] and len(parts) == 4:
            try:
                d = tuple(int(x) for x in parts[1:])
            except ValueError:
                break
            if min(d) <= 0:
                break
            return (d[0], d[1], d[2])
        if parts[:1] == [b"data"]:
            break
    raise InputError(f"{path}: the binvox header has no valid 'dim D H W' line")


def is_voxel_file(path: Path) -> bool:
    return path.suffix.lower() in VOXEL_SUFFIXES


def read_structure(path: str | os.PathLike[str], scale: float = 1.0, voxel_pitch_mm: float = 10.0,
                   max_cells: int = MAX_CELLS_DEFAULT) -> MeshData | VoxelGrid:
    """Read ``path``: a mesh (coordinates × ``scale``, to mm) or a voxel file (cells of
    ``voxel_pitch_mm``).  Raises InputError / VoxelizeError naming the file."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file (and not a sample name)")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a mesh or voxel file")
    if is_voxel_file(path):
        return read_voxels(path, voxel_pitch_mm, max_cells)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(
            f"{path}: unsupported file type {path.suffix!r}; use one of "
            + ", ".join(MESH_SUFFIXES + VOXEL_SUFFIXES)
        )
    return read_mesh(path, scale)


def load_structure(path: str | os.PathLike[str], spec: RasterSpec) -> VoxelGrid:
    """Read ``path`` (mesh or voxel file) into a grid.  Raises InputError / VoxelizeError."""
    path = Path(path)
    if is_voxel_file(path) and spec.voxels is not None:
        raise InputError(f"{path}: --voxels applies to meshes; a voxel file has its own cells")
    item = read_structure(path, 1.0, float(spec.pitch_mm or 0), spec.max_cells)
    if isinstance(item, VoxelGrid):
        return item
    return voxelize(item, spec)
