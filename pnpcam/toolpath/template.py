"""The parts of a toolpath every clearance mode shares: cell targets, the per-move template.

The per-move template of the ``fixed`` and ``adaptive`` clearance modes
(:mod:`pnpcam.toolpath.fixed`, :mod:`pnpcam.toolpath.adaptive`), heights tool-tip Z in work
coordinates, cell tops at ``origin_z + (k+1)·part``:

1. MARK (move boundary: vacuum off, head at its travel height — a safe resume point);
2. rapid at the travel height to above the pick (x then y, or x and y together: ``motion.travel``);
3. rapid down to ``approach_mm`` above the part's top face, feed down onto it;
4. vacuum on, settle dwell; feed up ``approach_mm``, rapid up to the travel height;
5. rapid at the travel height to above the place cell (x then y, or together);
6. rapid down to ``approach_mm`` above the seat, feed down until the part sits on its support;
7. vacuum off, settle dwell; feed up ``approach_mm``, rapid up to the travel height.

The program opens with a Z-only rapid to the clearance plane.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.toolpath.ops import DWELL, FEED, MARK, RAPID, VAC_OFF, VAC_ON, Toolpath
from pnpcam.voxel.grid import IntArray

NAN = float("nan")


def cell_top_mm(prof: MachineProfile, cells: IntArray) -> np.ndarray:
    """Tool-tip target above each cell's top face, ``float64 (n, 3)`` work mm (no tool offset)."""
    p = prof.part_mm
    o = np.asarray(prof.grid_origin_mm)
    xyz = np.empty((len(cells), 3))
    xyz[:, 0] = o[0] + (cells[:, 0] + 0.5) * p
    xyz[:, 1] = o[1] + (cells[:, 1] + 0.5) * p
    xyz[:, 2] = o[2] + (cells[:, 2] + 1.0) * p
    return xyz


def template_toolpath(plan: Plan, prof: MachineProfile, travel_z_mm: np.ndarray) -> Toolpath:
    """The operations of ``plan`` on ``prof`` by the per-move template, each move's horizontal
    travels at its commanded Z ``travel_z_mm`` (``float64 (n,)`` mm: tip height less the tool
    offset) (pure)."""
    seq = plan.sequence
    n = len(seq)
    off = np.asarray(prof.tool_offset_mm)
    pick = cell_top_mm(prof, seq.picks) - off
    place = cell_top_mm(prof, seq.places) - off
    zc = prof.clearance_mm - off[2]
    ap = prof.approach_mm
    fa = prof.approach_feed_mm_min
    split = prof.travel == "x_then_y"
    # previous head xy at clearance for each move (for x-then-y legs): the last place, or the pick
    prev = np.empty((n, 2))
    if n:
        prev[0] = (pick[0, 0], NAN)  # first x leg: y unchanged from wherever the head is
        prev[1:] = place[:-1, :2]
    zt = travel_z_mm
    # template rows: (kind, x, y, z, feed, dwell) with arrays per move; the move starts by
    # going vertically to its travel height (a no-op, dropped, when it is already there)
    rows: list[tuple[int, Any, Any, Any, float, float]] = [
        (MARK, NAN, NAN, NAN, 0.0, 0.0),
        (RAPID, NAN, NAN, zt, 0.0, 0.0),
    ]
    legs = ((pick, prev[:, 1], VAC_ON, prof.settle_on_s), (place, pick[:, 1], VAC_OFF, prof.settle_off_s))
    for at, y_before, vac, settle in legs:
        if split:  # x leg first, keeping the y the head came from
            rows.append((RAPID, at[:, 0], y_before, zt, 0.0, 0.0))
        rows += [
            (RAPID, at[:, 0], at[:, 1], zt, 0.0, 0.0),
            (RAPID, at[:, 0], at[:, 1], at[:, 2] + ap, 0.0, 0.0),
            (FEED, at[:, 0], at[:, 1], at[:, 2], fa, 0.0),
            (vac, NAN, NAN, NAN, 0.0, 0.0),
            (DWELL, NAN, NAN, NAN, 0.0, settle),
            (FEED, at[:, 0], at[:, 1], at[:, 2] + ap, fa, 0.0),
            (RAPID, at[:, 0], at[:, 1], zt, 0.0, 0.0),
        ]
    t = len(rows)
    kind = np.empty((n, t), dtype=np.int8)
    xyz = np.empty((n, t, 3))
    feed = np.empty((n, t))
    dwell = np.empty((n, t))
    for c, (k, x, y, z, f, d) in enumerate(rows):
        kind[:, c] = k
        xyz[:, c, 0] = x
        xyz[:, c, 1] = y
        xyz[:, c, 2] = z
        feed[:, c] = f
        dwell[:, c] = d
    move = np.repeat(np.arange(n, dtype=np.int32), t)
    head_kind = np.array([RAPID], dtype=np.int8)
    head_xyz = np.array([[NAN, NAN, zc]])
    tp = Toolpath(
        kind=np.concatenate([head_kind, kind.reshape(-1)]),
        xyz_mm=np.concatenate([head_xyz, xyz.reshape(-1, 3)]),
        feed_mm_min=np.concatenate([[0.0], feed.reshape(-1)]),
        dwell_s=np.concatenate([[0.0], dwell.reshape(-1)]),
        move=np.concatenate([np.array([-1], dtype=np.int32), move]),
        picks=seq.picks,
        places=seq.places,
        costs=seq.costs,
    )
    return without_null_moves(tp)


def without_null_moves(tp: Toolpath) -> Toolpath:
    """Drop motion ops that do not move (an x-then-y leg whose y is already right)."""
    pos = tp.resolved_positions((NAN, NAN, NAN))
    prev = np.vstack([np.full((1, 3), NAN), pos[:-1]])
    motion = (tp.kind == RAPID) | (tp.kind == FEED)
    same = (pos == prev) | (np.isnan(pos) & np.isnan(prev))  # an unknown axis stays unknown
    keep = ~(motion & np.all(same, axis=1))
    return Toolpath(tp.kind[keep], tp.xyz_mm[keep], tp.feed_mm_min[keep], tp.dwell_s[keep], tp.move[keep],
                    tp.picks, tp.places, tp.costs)
