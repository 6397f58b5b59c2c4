"""The cost of Eq. 1 (paper §3.2), in voxel units::

    c_ij = |x_j − x_i| + |y_j − y_i| + 2·z_max − z_i − z_j

for moving mover ``M_i`` (pick cell) to void ``V_j`` (place cell) on a three-axis Cartesian
machine that travels in x and y only at the clearance layer ``z_max``.
"""

from __future__ import annotations

import numpy as np

from pnpcam.voxel.grid import IntArray


def cost_matrix(picks: IntArray, places: IntArray, z_max: int) -> IntArray:
    """All-pairs costs, ``int64 (len(picks), len(places))``; cells are ``int64 (n, 3)``."""
    dx = np.abs(picks[:, None, 0] - places[None, :, 0])
    dy = np.abs(picks[:, None, 1] - places[None, :, 1])
    c: IntArray = dx + dy + (2 * z_max - picks[:, None, 2] - places[None, :, 2])
    return c


def cost_matrix_f64(picks: IntArray, places: IntArray, z_max: int) -> np.ndarray:
    """:func:`cost_matrix` as ``float64``, built in place: one ``n × m`` matrix and temporaries
    of :data:`ROW_BLOCK` rows (scipy's ``linear_sum_assignment`` would copy an ``int64``
    matrix to ``float64``; :func:`cost_matrix` holds four ``int64`` ones at its peak).  The
    values are exact (integers far below 2⁵³)."""
    d = np.subtract.outer(picks[:, 0].astype(np.float64), places[:, 0].astype(np.float64))
    np.abs(d, out=d)
    qy = places[:, 1].astype(np.float64)
    for lo in range(0, len(picks), ROW_BLOCK):
        d[lo : lo + ROW_BLOCK] += np.abs(np.subtract.outer(picks[lo : lo + ROW_BLOCK, 1].astype(np.float64), qy))
    d += (z_max - picks[:, 2]).astype(np.float64)[:, None]
    d += (z_max - places[:, 2]).astype(np.float64)[None, :]
    return d


#: rows of the temporaries of :func:`cost_matrix_f64`
ROW_BLOCK = 256


def pair_costs(picks: IntArray, places: IntArray, z_max: int) -> IntArray:
    """Costs of matched pairs row by row, ``int64 (n,)``."""
    d = np.abs(picks[:, :2] - places[:, :2]).sum(axis=1)
    c: IntArray = d + 2 * z_max - picks[:, 2] - places[:, 2]
    return c
