from __future__ import annotations

from pnpcam.console import blas_one_thread

# as the `pnpcam` command does: numpy's BLAS with one thread, so this process stays
# single-threaded and pnpcam.parallel runs its halves on two cores here too
blas_one_thread()

from functools import cache

import numpy as np
import pytest

from pnpcam.plan.scene import Scene, SceneOptions, make_scene
from pnpcam.resources import sample_path
from pnpcam.voxel.grid import VoxelGrid
from pnpcam.voxel.io import RasterSpec, load_structure

# The paper's worked example (Figs. 2-7): (x, z) of source 1..8 and destination 1'..8'.
WORKED_SOURCE = [(-1, 0), (0, 0), (1, 0), (2, 0), (3, 0), (0, 1), (1, 1), (2, 1)]
WORKED_DEST = [(0, 0), (1, 0), (0, 1), (1, 1), (0, 2), (1, 2), (0, 3), (1, 3)]


def grid_from_xz(cells: list[tuple[int, int]], name: str, pitch: float = 10.0) -> VoxelGrid:
    x0 = min(c[0] for c in cells)
    occ = np.zeros((max(c[0] for c in cells) - x0 + 1, 1, max(c[1] for c in cells) + 1), bool)
    for x, z in cells:
        occ[x - x0, 0, z] = True
    return VoxelGrid(occ, pitch, name, (x0, 0))


@pytest.fixture
def worked_scene() -> Scene:
    return make_scene(grid_from_xz(WORKED_SOURCE, "s"), grid_from_xz(WORKED_DEST, "d"), SceneOptions(align=False))


@cache
def sample_grid(name: str) -> VoxelGrid:
    p = sample_path(name)
    assert p is not None
    return load_structure(p, RasterSpec(pitch_mm=10.0))


def tiny_pair() -> tuple[VoxelGrid, VoxelGrid]:
    """A 12-part job: an L-shaped pile becomes a tower and a step (with stock)."""
    src = np.zeros((3, 2, 2), bool)
    src[:, :, 0] = True
    src[0, 0, 1] = True
    dst = np.zeros((2, 2, 3), bool)
    dst[0, 0, :] = True
    dst[1, 0, :2] = True
    dst[:, 1, 0] = True
    return VoxelGrid(src, 10.0, "tiny-src"), VoxelGrid(dst, 10.0, "tiny-dst")
