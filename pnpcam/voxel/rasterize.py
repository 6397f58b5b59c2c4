"""Mesh to voxels: scanline rasterization of the surface plus winding-number interior fill.

A cell is solid when its centre lies inside the closed surface.  For every column of cell
centres we cast one vertical ray: each triangle whose footprint covers the column centre is
*rasterized* into one crossing ``(column, z)`` with weight +1 when the triangle faces down
(the ray enters the solid) and −1 when it faces up (the ray leaves).  A prefix sum of the
weights along the column (the winding number) is the interior *fill*: a cell is solid where it
is > 0.  This is exact for closed meshes (count ≈ volume / pitch³, unbiased), tolerates
overlapping shells, and is fully vectorized with numpy.

Why not ``trimesh.voxel``: its ``voxelize`` marks every cell the *surface touches*, which
overstates solids by about half a cell on every face (+30–60 % parts at ~2,400 voxels).  The
benchmark in ``docs/benchmarks.md`` compares both.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from pnpcam.errors import VoxelizeError
from pnpcam.voxel.grid import BoolGrid

#: Default guard: refuse grids with more cells than this (1 byte each, plus work arrays).
MAX_CELLS_DEFAULT = 40_000_000

# A deterministic sub-micro offset of the ray positions keeps rays off shared triangle edges
# and vertices (where a crossing would be counted twice or not at all).
_JITTER = (1.2345678e-6, 2.7182818e-6)
_PAIR_CHUNK = 4_000_000


def grid_shape(extent: npt.NDArray[np.float64], pitch: float) -> tuple[int, int, int]:
    """Cells per axis needed to cover a bounding box of ``extent`` (mesh units) at ``pitch``."""
    n = np.maximum(1, np.ceil(extent / pitch - 1e-9)).astype(np.int64)
    return (int(n[0]), int(n[1]), int(n[2]))


def rasterize(
    vertices: npt.NDArray[np.float64],
    faces: npt.NDArray[np.int64],
    pitch: float,
    *,
    name: str = "mesh",
    max_cells: int = MAX_CELLS_DEFAULT,
    phase: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> BoolGrid:
    """Rasterize a closed, outward-oriented triangle mesh.

    Args:
        vertices: ``float64`` ``(nv, 3)`` in mesh units (mm for real parts); +z is up.
        faces: ``int64`` ``(nf, 3)`` vertex indices, counter-clockwise seen from outside.
        pitch: cell edge in mesh units, > 0.
        name: used in error messages.
        max_cells: memory guard on ``nx·ny·nz``.
        phase: shift of the grid origin, in cells (each in [0, 1)), below the mesh minimum.

    Returns:
        ``bool`` occupancy ``(nx, ny, nz)``; the grid origin is the mesh's bounding-box
        minimum (less ``phase`` cells), so layer 0 starts at the lowest point of the mesh.

    Raises:
        VoxelizeError: empty mesh, non-positive pitch, or a grid above ``max_cells``.
    """
    if not (math.isfinite(pitch) and pitch > 0):
        raise VoxelizeError(f"{name}: pitch must be > 0, got {pitch}")
    if len(faces) == 0 or len(vertices) == 0:
        raise VoxelizeError(f"{name}: the mesh has no triangles")
    v = np.asarray(vertices, dtype=np.float64)
    lo = v.min(axis=0) - np.asarray(phase, dtype=np.float64) * pitch
    nx, ny, nz = grid_shape(v.max(axis=0) - lo, pitch)
    cells = nx * ny * nz
    if cells > max_cells:
        raise VoxelizeError(
            f"{name}: pitch {pitch:g} would need a {nx}×{ny}×{nz} grid ({cells:,} cells, limit "
            f"{max_cells:,}); use a larger --pitch or a smaller --voxels target"
        )
    # Work in cell units: column centre (i, j) sits at (i + 0.5 + jitter, j + 0.5 + jitter).
    u = (v - lo) / pitch
    tri = u[np.asarray(faces, dtype=np.int64)]  # (nf, 3, 3)
    ax, ay = tri[:, 0, 0], tri[:, 0, 1]
    e1 = tri[:, 1, :2] - tri[:, 0, :2]
    e2 = tri[:, 2, :2] - tri[:, 0, :2]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    keep = np.abs(det) > 1e-12
    tri, ax, ay, e1, e2, det = tri[keep], ax[keep], ay[keep], e1[keep], e2[keep], det[keep]
    # Column-index bounding box of each triangle's footprint.
    jx, jy = _JITTER
    xmin = np.ceil(tri[:, :, 0].min(axis=1) - 0.5 - jx).astype(np.int64).clip(0, nx)
    xmax = np.floor(tri[:, :, 0].max(axis=1) - 0.5 - jx).astype(np.int64).clip(-1, nx - 1)
    ymin = np.ceil(tri[:, :, 1].min(axis=1) - 0.5 - jy).astype(np.int64).clip(0, ny)
    ymax = np.floor(tri[:, :, 1].max(axis=1) - 0.5 - jy).astype(np.int64).clip(-1, ny - 1)
    wx = np.maximum(xmax - xmin + 1, 0)
    wy = np.maximum(ymax - ymin + 1, 0)
    npairs = wx * wy
    # Difference array along z: +w at the first cell whose centre is above each crossing.
    diff = np.zeros((nx * ny, nz + 1), dtype=np.int32)
    order = np.arange(len(tri))
    start = 0
    cum = np.cumsum(npairs)
    while start < len(order):
        # take as many triangles as fit in one chunk of (triangle, column) pairs
        base = cum[start - 1] if start > 0 else 0
        stop = int(np.searchsorted(cum, base + _PAIR_CHUNK, side="right"))
        stop = max(stop, start + 1)
        sl = slice(start, stop)
        _scan_chunk(
            diff, nx, ny, nz, tri[sl], ax[sl], ay[sl], e1[sl], e2[sl], det[sl],
            xmin[sl], ymin[sl], wx[sl], npairs[sl],
        )
        start = stop
    winding = np.cumsum(diff[:, :nz], axis=1)
    return (winding > 0).reshape(nx, ny, nz)


def _scan_chunk(
    diff: npt.NDArray[np.int32],
    nx: int,
    ny: int,
    nz: int,
    tri: npt.NDArray[np.float64],
    ax: npt.NDArray[np.float64],
    ay: npt.NDArray[np.float64],
    e1: npt.NDArray[np.float64],
    e2: npt.NDArray[np.float64],
    det: npt.NDArray[np.float64],
    xmin: npt.NDArray[np.int64],
    ymin: npt.NDArray[np.int64],
    wx: npt.NDArray[np.int64],
    npairs: npt.NDArray[np.int64],
) -> None:
    total = int(npairs.sum())
    if total == 0:
        return
    t = np.repeat(np.arange(len(tri)), npairs)
    first = np.cumsum(npairs) - npairs
    local = np.arange(total) - np.repeat(first, npairs)
    ci = xmin[t] + local % wx[t]
    cj = ymin[t] + local // wx[t]
    px = ci + 0.5 + _JITTER[0] - ax[t]
    py = cj + 0.5 + _JITTER[1] - ay[t]
    d = det[t]
    # barycentric coordinates of the column centre in the projected triangle
    b1 = (px * e2[t, 1] - py * e2[t, 0]) / d
    b2 = (e1[t, 0] * py - e1[t, 1] * px) / d
    inside = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1)
    t, ci, cj, b1, b2 = t[inside], ci[inside], cj[inside], b1[inside], b2[inside]
    z0 = tri[t, 0, 2]
    z = z0 + b1 * (tri[t, 1, 2] - z0) + b2 * (tri[t, 2, 2] - z0)
    # det > 0: counter-clockwise seen from above = normal up = the ray leaves the solid.
    w = np.where(det[t] > 0, -1, 1).astype(np.int32)
    k = np.clip(np.ceil(z - 0.5), 0, nz).astype(np.int64)
    flat = (ci * ny + cj) * (nz + 1) + k
    counts = np.bincount(flat, weights=w, minlength=diff.size)
    diff += np.rint(counts).astype(np.int32).reshape(diff.shape)
