from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pnpcam.plan.align import align, overlap_table


def brute(src: np.ndarray, dst: np.ndarray) -> dict[tuple[int, int], int]:
    sx, sy, sz = src.shape
    dx, dy, dz = dst.shape
    nz = min(sz, dz)
    out = {}
    for tx in range(-(sx - 1), dx):
        for ty in range(-(sy - 1), dy):
            s = 0
            for i in range(sx):
                for j in range(sy):
                    a, b = i + tx, j + ty
                    if 0 <= a < dx and 0 <= b < dy:
                        s += int((src[i, j, :nz] & dst[a, b, :nz]).sum())
            out[(tx, ty)] = s
    return out


grids = arrays(np.bool_, st.tuples(st.integers(1, 5), st.integers(1, 5), st.integers(1, 4)))


@settings(max_examples=60, deadline=None)
@given(grids, grids)
def test_fft_matches_brute_force(src, dst):
    b = brute(src, dst)
    table = overlap_table(src, dst)
    sx, sy, _ = src.shape
    for (tx, ty), v in b.items():
        assert table[tx + sx - 1, ty + sy - 1] == v
    al = align(src, dst)
    assert al.overlap == max(b.values())
    assert b[al.shift] == al.overlap


def test_identical_structures_align_on_themselves():
    g = np.zeros((5, 4, 3), bool)
    g[1:4, 1:3, :2] = True
    al = align(g, g)
    assert al.shift == (0, 0) and al.overlap == g.sum()
