"""A small reader for MagicaVoxel ``.vox`` files (the SIZE and XYZI chunks).

Format (https://github.com/ephtracy/voxel-model/blob/master/MagicaVoxel-file-format-vox.txt):
``"VOX "`` magic, int32 version, then a ``MAIN`` chunk whose children include, per model, a
``SIZE`` chunk (int32 x, y, z) followed by an ``XYZI`` chunk (int32 n, then n × 4 bytes
``x, y, z, colour index``).  Every chunk is ``id[4], int32 content bytes, int32 children
bytes``; integers are little-endian.  MagicaVoxel's z axis is up, as in pnpcam.  Other chunks
(palette, materials, scene graph) are skipped.  No well-kept Python reader library exists,
hence this one.
"""

from __future__ import annotations

import struct

import numpy as np

from pnpcam.errors import InputError, VoxelizeError
from pnpcam.voxel.grid import BoolGrid


def parse_vox(data: bytes, name: str = "file.vox", max_cells: int | None = None) -> BoolGrid:
    """Occupancy ``bool (x, y, z)`` of the single model in a ``.vox`` file's bytes.

    Raises InputError on a bad magic, truncated chunks, out-of-range voxels, or a file with
    several models (pnpcam cannot tell how their scene transforms combine them); raises
    VoxelizeError, before allocating, when a SIZE exceeds ``max_cells`` cells.
    """
    if len(data) < 8 or data[:4] != b"VOX ":
        raise InputError(f"{name}: not a MagicaVoxel file (missing 'VOX ' magic)")
    pos = 8
    sizes: list[tuple[int, int, int]] = []
    models: list[BoolGrid] = []
    # Walk the flat chunk sequence: MAIN's children directly follow its 12-byte header.
    while pos < len(data):
        if pos + 12 > len(data):
            raise InputError(f"{name}: truncated chunk header at byte {pos}")
        cid = data[pos : pos + 4]
        n_content, _n_children = struct.unpack_from("<ii", data, pos + 4)
        body = pos + 12
        if n_content < 0 or body + n_content > len(data):
            raise InputError(f"{name}: chunk {cid!r} at byte {pos} runs past the end of the file")
        if cid == b"MAIN":
            pos = body + n_content  # descend into children
            continue
        if cid == b"SIZE":
            if n_content < 12:
                raise InputError(f"{name}: SIZE chunk at byte {pos} is too short")
            sx, sy, sz = struct.unpack_from("<iii", data, body)
            if min(sx, sy, sz) <= 0 or max(sx, sy, sz) > 2048:
                raise InputError(f"{name}: SIZE {sx}×{sy}×{sz} at byte {pos} is out of range")
            if max_cells is not None and sx * sy * sz > max_cells:
                raise VoxelizeError(
                    f"{name}: SIZE {sx}×{sy}×{sz} = {sx * sy * sz:,} cells is over the limit of "
                    f"{max_cells:,}; raise --max-cells if the memory is there"
                )
            sizes.append((sx, sy, sz))
        elif cid == b"XYZI":
            if not sizes or len(sizes) != len(models) + 1:
                raise InputError(f"{name}: XYZI chunk at byte {pos} without a preceding SIZE chunk")
            (n,) = struct.unpack_from("<i", data, body)
            if n < 0 or 4 + 4 * n > n_content:
                raise InputError(f"{name}: XYZI chunk at byte {pos} declares {n} voxels but holds fewer")
            xyz = np.frombuffer(data, dtype=np.uint8, count=4 * n, offset=body + 4).reshape(n, 4)
            occ = np.zeros(sizes[-1], dtype=bool)
            xyz3 = xyz[:, :3].astype(np.int64)
            if n and (xyz3 >= np.array(sizes[-1])).any():
                raise InputError(f"{name}: XYZI chunk at byte {pos} has voxels outside its SIZE")
            occ[xyz3[:, 0], xyz3[:, 1], xyz3[:, 2]] = True
            models.append(occ)
        pos = body + n_content
    if not models:
        raise InputError(f"{name}: no voxel model (SIZE + XYZI chunks) found")
    if len(models) > 1:
        raise InputError(
            f"{name}: holds {len(models)} models; export a single merged model from MagicaVoxel"
        )
    return models[0]


def encode_vox(occ: BoolGrid) -> bytes:
    """Bytes of a minimal single-model ``.vox`` file for ``occ`` (each axis ≤ 256 cells)."""
    if max(occ.shape) > 256:
        raise InputError(f"cannot write .vox: shape {occ.shape} exceeds 256 cells per axis")
    cells = np.argwhere(occ).astype(np.uint8)
    xyzi = np.concatenate([cells, np.ones((len(cells), 1), np.uint8)], axis=1).tobytes()
    size = struct.pack("<iii", *occ.shape)
    size_chunk = b"SIZE" + struct.pack("<ii", 12, 0) + size
    xyzi_body = struct.pack("<i", len(cells)) + xyzi
    xyzi_chunk = b"XYZI" + struct.pack("<ii", len(xyzi_body), 0) + xyzi_body
    children = size_chunk + xyzi_chunk
    return b"VOX " + struct.pack("<i", 150) + b"MAIN" + struct.pack("<ii", 0, len(children)) + children
