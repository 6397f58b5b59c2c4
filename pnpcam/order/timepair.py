"""Re-pair the moves of each stage by estimated machine time (``--objective time``).

Within a LOS stage (an OPT round) the picks are the accessible parts and the places the
accessible voids of that moment, and any pairing of them is executable in any order (the
paper's stages; checked again here).  The strategy pairs them by Eq. 1 cost; this pairs them by
estimated carried-travel time instead — an optimal assignment (scipy ``linear_sum_assignment``)
on ``max(xy distance / v_xy, climb / v_z)``, the climb going over the tallest column under the
straight line (sampled) plus the part and the clearance margin — and orders each stage by
nearest neighbour as the strategies do.  Eq. 1 cost is recomputed for the new pairs (it may
rise; ``build`` prints it).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.cost import pair_costs
from pnpcam.plan.planner import Plan
from pnpcam.plan.strategies import Sequence, nearest_neighbour_order
from pnpcam.voxel.grid import column_heights

SAMPLES = 9
MAX_STAGE = 3000  # larger stages keep the strategy's pairing (the matrix would be too big)


def carried_time_s(h: npt.NDArray[np.int64], prof: MachineProfile, picks: npt.NDArray[np.int64],
                   places: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
    """Estimated carried travel time of every pick × place pair, ``float64 (m, m)`` s.

    ``h``: column heights (cells) with the stage's picks already removed.
    """
    p = prof.part_mm
    v = prof.limits.max_velocity_mm_s
    a = picks[:, None, :].astype(np.float64)
    b = places[None, :, :].astype(np.float64)
    t = np.linspace(0.0, 1.0, SAMPLES)
    ii = np.rint(a[..., 0, None] + t * (b[..., 0, None] - a[..., 0, None])).astype(np.int64)
    jj = np.rint(a[..., 1, None] + t * (b[..., 1, None] - a[..., 1, None])).astype(np.int64)
    top = h[ii, jj].max(axis=-1).astype(np.float64)  # cells, under the straight line
    za = a[..., 2] + 1.0  # tip above the pick (cells)
    zb = b[..., 2] + 1.0
    peak = np.maximum(np.maximum(top + 1.0 + prof.clearance_margin_mm / p, za), zb)
    climb_mm = (2 * peak - za - zb) * p
    dxy_mm = np.hypot(b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]) * p
    return np.asarray(np.maximum(climb_mm / v[2], dxy_mm / min(v[0], v[1])), dtype=np.float64)


def time_pairing(plan: Plan, prof: MachineProfile) -> Plan:
    """``plan`` with each stage re-paired and ordered by estimated time on ``prof`` (pure)."""
    seq = plan.sequence
    n = len(seq)
    if n < 2 or not seq.feasible:
        return plan
    h = column_heights(plan.world_initial()).astype(np.int64)
    out_p, out_q, out_s = [], [], []
    last: npt.NDArray[np.int64] | None = None
    cuts = np.nonzero(np.diff(seq.stages))[0] + 1
    for stage in np.split(np.arange(n), cuts):
        p, q = seq.picks[stage], seq.places[stage]
        independent = (len(np.unique(p[:, :2], axis=0)) == len(p) and len(np.unique(q[:, :2], axis=0)) == len(q)
                       and not (set(map(tuple, p[:, :2].tolist())) & set(map(tuple, q[:, :2].tolist()))))
        if 1 < len(stage) <= MAX_STAGE and independent:
            h_after_picks = h.copy()
            np.subtract.at(h_after_picks, (p[:, 0], p[:, 1]), 1)
            c = carried_time_s(h_after_picks, prof, p, q)
            r, col = linear_sum_assignment(c)
            p, q = p[r], q[col]
            order = nearest_neighbour_order(p, q, last)
            p, q = p[order], q[order]
        np.subtract.at(h, (p[:, 0], p[:, 1]), 1)
        np.add.at(h, (q[:, 0], q[:, 1]), 1)
        out_p.append(p)
        out_q.append(q)
        out_s.append(seq.stages[stage])
        last = q[-1]
    picks, places = np.concatenate(out_p), np.concatenate(out_q)
    new = Sequence(picks, places, np.concatenate(out_s), pair_costs(picks, places, plan.z_max), seq.feasible)
    return dataclasses.replace(plan, sequence=new)
