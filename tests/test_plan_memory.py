"""Planning memory grows with the surface, not surface² (tracemalloc, a few seconds).

Flat slabs make the point sharply: one layer of W × W parts moved beside itself, so every
column is a row and a column of every matrix (surface = moves).  Quadrupling the slab
quadruples a linear structure and multiplies a rows × columns one by 16.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from pnpcam.plan.planner import lower_bound, sequence
from pnpcam.plan.scene import SceneOptions, make_scene
from pnpcam.plan.stock import StockSpec
from pnpcam.voxel.grid import VoxelGrid


def slab_scene(w: int):
    occ = np.ones((w, w, 1), dtype=bool)
    src = VoxelGrid(occ, 10.0, "a", origin_cells=(0, 0))
    dst = VoxelGrid(occ, 10.0, "b", origin_cells=(w + 2, 0))
    return make_scene(src, dst, SceneOptions(align=False, stock=StockSpec(side="+y")))


def peak_bytes(run) -> int:
    tracemalloc.start()
    try:
        run()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def peaks_by_size(name: str) -> dict[int, int]:
    peaks = {}
    for w in (16, 32):  # 256 and 1,024 moves on 18·16 and 34·32 columns: 4× the surface
        scene = slab_scene(w)
        run = (lambda s=scene: lower_bound(s)) if name == "bound" else (lambda s=scene: sequence(s, name, 0))
        peaks[w] = peak_bytes(run)
    return peaks


#: the larger slab: 1,024 moves, 66 × 32 grid columns
MOVES, COLUMNS = 32 * 32, 66 * 32


@pytest.mark.parametrize("name", ["bound", "gss", "rss", "opt", "los-flow"])
def test_peak_memory_grows_linearly_with_the_surface(name, monkeypatch):
    import pnpcam.plan.strategies as strat

    if name == "los-flow":  # LOS with every stage above 100 pairs by the grid flow
        monkeypatch.setattr(strat, "LOS_FLOW_PAIRS", 100)
    peaks = peaks_by_size(name.split("-")[0])
    # linear budget: ≤ 1 KiB per move and grid column; one int64 rows × columns matrix
    # would be 8 MiB here, and 4× the surface would multiply it by 16
    assert peaks[32] <= 1024 * (MOVES + COLUMNS), (name, peaks)
    assert peaks[32] <= 8 * max(peaks[16], 64 * 1024), (name, peaks)


def test_los_dense_stages_hold_one_float64_matrix():
    """At the default threshold the 1,024 × 1,024 stage is dense: one float64 matrix and
    row-block temporaries (0.2.0 held the int64 matrix, its float64 copy and two int64
    temporaries: ≥ 4 matrices)."""
    peaks = peaks_by_size("los")
    matrix = 8 * MOVES * MOVES
    assert peaks[32] <= 1.6 * matrix, peaks
