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


def pair_costs(picks: IntArray, places: IntArray, z_max: int) -> IntArray:
    """Costs of matched pairs row by row, ``int64 (n,)``."""
    d = np.abs(picks[:, :2] - places[:, :2]).sum(axis=1)
    c: IntArray = d + 2 * z_max - picks[:, 2] - places[:, 2]
    return c
