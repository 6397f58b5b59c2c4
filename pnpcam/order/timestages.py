"""LOS's stages chosen by estimated machine time (``--objective time``, plans made with LOS).

LOS pairs, stage after stage, the accessible movers with the accessible voids of that moment by
an optimal assignment; when one side is longer, the assignment also chooses which of its members
wait for a later stage.  :func:`time_pairing <pnpcam.order.timepair.time_pairing>` can only
re-pair the members the strategy chose.  :func:`time_stages` runs LOS itself with the
assignment on the estimated carried-travel time (:func:`~pnpcam.order.timepair.carried_time_s`,
the overlapped toolpath's rules) instead of Eq. 1, so it also chooses *which* parts move in each
stage, and orders each stage greedily by the estimated empty travel
(:func:`~pnpcam.order.timepair.time_order`).  The stages are LOS's (each pairs the accessible
sets of its moment, rectangular, as many pairs as the shorter side), so the sequence is
executable by construction (replayed again before it is kept); it may take more stages, and its
Eq. 1 cost is higher (``build`` prints it).  A stage whose matrix would exceed
:data:`MAX_CELLS` is paired by Eq. 1 (:func:`~pnpcam.plan.strategies.stage_pairs`), one of more
than ``MAX_STAGE`` pairs keeps the nearest-neighbour order, and ``fastest`` does not try it on
plans of more than :data:`MAX_MOVES` moves.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import linear_sum_assignment

from pnpcam.machine.profile import MachineProfile
from pnpcam.order.timepair import MAX_STAGE, carried_time_s, time_order
from pnpcam.plan.model import Plan, pack_sequence
from pnpcam.plan.order import nearest_neighbour_order
from pnpcam.plan.strategies import accessible, stage_pairs
from pnpcam.voxel.grid import IntArray, column_heights

#: the largest stage (movers × voids) paired by time: the estimate holds ~11 float64 per cell
#: while it is built (2**18 cells: ~25 MB); larger stages are paired by Eq. 1
MAX_CELLS = 2**18

#: plans with more moves are not re-sequenced (LOS again would take as long as the plan did:
#: up to ~20 s at 250,000 parts); the re-pairing still runs on them
MAX_MOVES = 25_000


def time_stages(plan: Plan, prof: MachineProfile) -> Plan:
    """``plan``'s scene sequenced by LOS with each stage's assignment on estimated time (pure)."""
    h = plan.heights_initial.copy()
    hf = column_heights(plan.world_final()).astype(np.int64)
    picks: list[IntArray] = []
    places: list[IntArray] = []
    stages: list[IntArray] = []
    last: IntArray | None = None
    while True:
        am, av = accessible(h, hf)
        if len(am) == 0:
            break
        if len(am) * len(av) <= MAX_CELLS:
            without = h.copy()  # the heights the carried part meets: every mover's top taken
            without[am[:, 0], am[:, 1]] -= 1
            r, c = linear_sum_assignment(carried_time_s(without, prof, am, av))
        else:
            r, c = stage_pairs(am, av, plan.z_max)
        p, q = am[r], av[c]
        most = h.copy()  # the most the empty gripper meets: the seats filled, the picks still there
        np.add.at(most, (q[:, 0], q[:, 1]), 1)
        if len(p) <= MAX_STAGE:  # larger stages keep the nearest-neighbour order (as the re-pairing)
            order = time_order(most, prof, p, q, last)
            assert order is not None  # independent moves: every order is executable
        else:
            order = nearest_neighbour_order(p, q, last)
        p, q = p[order], q[order]
        picks.append(p)
        places.append(q)
        stages.append(np.full(len(p), len(stages) + 1, dtype=np.int64))
        h[p[:, 0], p[:, 1]] -= 1
        h[q[:, 0], q[:, 1]] += 1
        last = q[-1]
    return dataclasses.replace(plan, sequence=pack_sequence(picks, places, stages, plan.z_max))
