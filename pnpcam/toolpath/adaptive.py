"""Clearance mode ``adaptive``: each move's travels at the lowest height its path allows.

The per-move template of :mod:`pnpcam.toolpath.template`, each move's horizontal travels at
:func:`travel_heights` (the columns its footprint passes over, plus the margins).
"""

from __future__ import annotations

import math

import numpy as np

from pnpcam.geometry import MARGIN_TOL_MM
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.toolpath.detours import WalkRunner
from pnpcam.toolpath.ops import Toolpath
from pnpcam.toolpath.template import template_toolpath


def toolpath(plan: Plan, prof: MachineProfile, detours: bool = True, walk: WalkRunner | None = None) -> Toolpath:
    """The operations of ``plan`` with adaptive travel heights (pure; ``detours`` and ``walk``
    are the overlap mode's and unused here)."""
    off = np.asarray(prof.tool_offset_mm)
    return template_toolpath(plan, prof, travel_heights(plan, prof) - off[2])


def travel_heights(plan: Plan, prof: MachineProfile) -> np.ndarray:
    """Adaptive clearance: tool-tip Z of each move's horizontal travel, ``float64 (n,)`` mm.

    Each move travels at the lowest height that keeps the empty gripper (to the pick) and the
    carried part (to the place) ``clearance_margin_mm`` above every column its footprint,
    grown by ``side_margin_mm``, passes over (the verifier's margins, :mod:`pnpcam.verify.batch`:
    a gap wider than the faces' tolerance reaches the neighbouring rows and columns, so no part
    slides face to face past a taller neighbour), with the heights as they are at that moment;
    never above ``clearance_mm``.  The first move uses ``clearance_mm`` (where the head starts
    is not known).
    """
    seq = plan.sequence
    n = len(seq)
    p = prof.part_mm
    oz = prof.grid_origin_mm[2]
    m = prof.clearance_margin_mm
    h = plan.heights_initial.copy()
    nx, ny = h.shape
    split = prof.travel == "x_then_y"
    out = np.full(n, prof.clearance_mm)
    picks = seq.picks.tolist()
    places = seq.places.tolist()
    reach_full = side_reach_cells(p / 2, prof)
    reach_empty = side_reach_cells(prof.tool_footprint_mm / 2, prof)

    def top(a: tuple[int, int], b: tuple[int, int], r: int) -> int:
        """Highest column (cells) the path from column a to column b passes over, its footprint
        ``r`` columns wider on every side."""
        i0, j0 = a
        i1, j1 = b

        def box(ia: int, ib: int, ja: int, jb: int) -> int:
            return int(h[max(0, min(ia, ib) - r) : min(nx, max(ia, ib) + r + 1),
                         max(0, min(ja, jb) - r) : min(ny, max(ja, jb) + r + 1)].max())

        if split:  # along x in row j0, then along y in column i1
            return max(box(i0, i1, j0, j0), box(i1, i1, j0, j1))
        return box(i0, i1, j0, j1)

    for k in range(n):
        pi, pj, _ = picks[k]
        qi, qj, _ = places[k]
        need = 0.0
        if k > 0:
            ai, aj, _ = places[k - 1]
            need = oz + top((ai, aj), (pi, pj), reach_empty) * p + m
        h[pi, pj] -= 1
        need = max(need, oz + top((pi, pj), (qi, qj), reach_full) * p + p + m)
        h[qi, qj] += 1
        if k > 0:
            out[k] = min(prof.clearance_mm, need)
    return out


def side_reach_cells(half_mm: float, prof: MachineProfile) -> int:
    """How many columns beyond its own a body of half-width ``half_mm`` (centred on its column),
    grown by ``motion.side_margin_mm``, reaches on each side: its grown square meets a
    neighbour's by more than :data:`~pnpcam.geometry.MARGIN_TOL_MM` (the verifier's rule)."""
    over = half_mm + prof.side_margin_mm - MARGIN_TOL_MM - prof.part_mm / 2
    return 0 if over <= 0 else math.ceil(over / prof.part_mm - 1e-12)
