"""Re-pair and re-order the moves of each stage by estimated machine time (``--objective time``).

Within a LOS stage (an OPT round) the picks are the accessible parts and the places the
accessible voids of that moment, and any pairing of them is executable in any order (the
paper's stages; checked again here).  The strategy pairs them by Eq. 1 cost and orders them by
nearest neighbour; this pairs them by estimated carried-travel time — an optimal assignment
(scipy ``linear_sum_assignment``) — and orders them greedily by estimated empty-travel time
from the last seat.  A stage whose moves depend on each other (an OPT round that picks twice
from a column, or fills a column it picks from) keeps its pairs and is only re-ordered, each
next move one that is executable at that moment (else the strategy's order is kept).  Both estimates follow the overlapped toolpath's rules (:func:`travel_s`):
the body, grown by the side margin, clears the eight neighbours of either end before it moves
aside (a vertical climb and descent), and passes over the corners of the straight line between
(sampled) with the clearance margin.  Eq. 1 cost is recomputed for the new pairs (it may rise;
``build`` prints it).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.cost import pair_costs
from pnpcam.plan.model import Sequence
from pnpcam.plan.planner import Plan
from pnpcam.timing.passheight import corner_levels

SAMPLES = 11
_T = np.linspace(0.0, 1.0, SAMPLES)
MAX_STAGE = 3000  # larger stages keep the strategy's pairing (the matrix would be too big)

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


def _around(h: I64, cells: I64) -> I64:
    """The highest of the eight neighbours of each column ``cells[:, :2]`` (outside the grid: 0)."""
    pp = np.pad(h, 1)
    i, j = cells[:, 0] + 1, cells[:, 1] + 1
    out = np.zeros(len(cells), dtype=np.int64)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                np.maximum(out, pp[i + di, j + dj], out=out)
    return out


def _line_level(corners: I64, a: I64, b: I64) -> I64:
    """The highest corner level (``corner_levels``) nearest to the straight line between the
    centres of columns ``a`` and ``b`` (broadcast ``(..., 2)`` cells), sampled (``SAMPLES``
    points, the ends included; one sample at a time over all the lines)."""
    # between two centres, so every sample is inside the grid and its nearest corner exists
    a0, a1 = a[..., 0] + 0.5, a[..., 1] + 0.5
    d0, d1 = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    flat, ny = corners.ravel(), corners.shape[1]
    out: I64 | None = None
    for t in _T:
        lv = flat[np.rint(a0 + t * d0).astype(np.intp) * ny + np.rint(a1 + t * d1).astype(np.intp)]
        out = lv if out is None else np.maximum(out, lv, out=out)
    assert out is not None
    return np.asarray(out, dtype=np.int64)


def travel_s(prof: MachineProfile, level: I64, at_start: I64, at_end: I64, za: F64, zb: F64, dxy_mm: F64,
             below: float) -> F64:
    """Estimated time (s) of travels from tip height ``za`` to ``zb`` (mm above the grid origin),
    ``dxy_mm`` apart (the larger axis distance): a vertical climb above the start's neighbours
    (``at_start``, cells), a vertical descent from above the end's (``at_end``), and between, the
    slower of the horizontal distance and the rest of the climb over ``level`` (cells), each
    column kept ``clearance_margin_mm`` below the body hanging ``below`` mm under the tip.
    Broadcast arrays."""
    p, v = prof.part_mm, prof.limits.max_velocity_mm_s

    def req(cells: I64) -> F64:
        return np.where(cells > 0, cells * p + below + prof.clearance_margin_mm, -np.inf)

    peak = np.maximum(np.maximum(req(level), za), zb)
    up = np.maximum(req(at_start) - za, 0.0)
    down = np.maximum(req(at_end) - zb, 0.0)
    rest = np.maximum(2 * peak - za - zb - up - down, 0.0)
    return np.asarray((up + down) / v[2] + np.maximum(dxy_mm / max(v[0], v[1]), rest / v[2]), dtype=np.float64)


def _cheb_mm(a: I64, b: I64, p: float) -> F64:
    return np.asarray(np.maximum(np.abs(a[..., 0] - b[..., 0]), np.abs(a[..., 1] - b[..., 1])) * p, dtype=np.float64)


def carried_time_s(h: I64, prof: MachineProfile, picks: I64, places: I64) -> F64:
    """Estimated carried travel time of every pick × place pair, ``float64 (m, m)`` s.

    ``h``: column heights (cells) with the stage's picks already removed.
    """
    p, ap = prof.part_mm, prof.approach_mm
    a, b = picks[:, None, :], places[None, :, :]
    level = np.maximum(_line_level(corner_levels(h), a[..., :2], b[..., :2]),
                       np.maximum(_around(h, picks)[:, None], _around(h, places)[None, :]))
    za = np.asarray((a[..., 2] + 1.0) * p, dtype=np.float64)  # tip on the part's top
    zb = np.asarray((b[..., 2] + 1.0) * p + ap, dtype=np.float64)  # the approach point above the seat
    return travel_s(prof, level, _around(h, picks)[:, None], _around(h, places)[None, :], za, zb, _cheb_mm(a, b, p), p)


def empty_times_s(h: I64, prof: MachineProfile, seats: I64, picks: I64, corners: I64 | None = None) -> F64:
    """Estimated empty-travel time (:func:`travel_s`) from each seat to each pick,
    ``float64 (len(seats), len(picks))`` s: from the tip on the seated part's top (``seats``, cells) to the approach point above each pick (``picks``, cells), over
    the heights ``h`` (``corners``: their :func:`~pnpcam.timing.passheight.corner_levels`, if
    made already).  Made in blocks of rows (a stage of 3,000 moves would need 100 M samples at
    once)."""
    p, ap = prof.part_mm, prof.approach_mm
    if corners is None:
        corners = corner_levels(h)
    near_pick = _around(h, picks)
    near_seat = _around(h, seats)
    zt = np.asarray((picks[:, 2] + 1.0) * p + ap, dtype=np.float64)
    out = np.empty((len(seats), len(picks)), dtype=np.float64)
    rows = max(1, (1 << 20) // max(1, len(picks) * SAMPLES))
    for r0 in range(0, len(seats), rows):
        at = seats[r0 : r0 + rows]
        near = near_seat[r0 : r0 + rows, None]
        level = np.maximum(_line_level(corners, at[:, None, :2], picks[None, :, :2]), np.maximum(near_pick[None, :], near))
        za = np.asarray((at[:, 2] + 1.0) * p, dtype=np.float64)[:, None]  # the tip on the seated part's top
        out[r0 : r0 + rows] = travel_s(prof, level, np.broadcast_to(near, level.shape), near_pick[None, :], za, zt[None, :],
                                       _cheb_mm(at[:, None, :], picks[None, :, :], p), 0.0)
    return out


def time_order(h: I64, prof: MachineProfile, picks: I64, places: I64, last: I64 | None,
               live: I64 | None = None) -> I64 | None:
    """Greedy order of a stage's moves: next, the move whose pick the empty gripper reaches
    soonest (:func:`travel_s`) from the last seat (``last``, or the first move first), lowest
    index on ties; ``h``: the heights with the stage's seats filled and its picks still there
    (the most the gripper meets).  ``live``: the heights at the stage's start when its moves
    depend on each other (an OPT round may pick twice from a column or fill a column it picks
    from): then only a move whose pick is on top and whose seat is supported at that moment is
    a candidate, and None is returned if none is left before the end.  ``int64 (m,)``.

    The heights ``h`` stay the same through the stage, so every seat-to-pick estimate is made
    once (:func:`empty_times_s`, row ``m`` from ``last``) and the greedy walk only looks them up:
    the same numbers, element for element, as estimating each step's candidates as it comes."""
    m = len(picks)
    hl = None if live is None else live.copy()
    seats = places if last is None else np.concatenate([places, last[None, :]])
    cost = empty_times_s(h, prof, seats, picks)
    rem = np.arange(m)  # the moves left, in index order (argmin keeps the lowest on ties)
    order = np.empty(m, dtype=np.int64)
    at = None if last is None else m  # the row of the seat the gripper is at
    for k in range(m):
        ok = None
        if hl is not None:  # on top, and supported once the part is off its column
            pk, qk = picks[rem], places[rem]
            same = (pk[:, 0] == qk[:, 0]) & (pk[:, 1] == qk[:, 1])
            ok = (hl[pk[:, 0], pk[:, 1]] == pk[:, 2] + 1) & (hl[qk[:, 0], qk[:, 1]] - same == qk[:, 2])
            if not ok.any():
                return None
        if at is None:
            r = 0 if ok is None else int(np.argmax(ok))
        else:
            c = cost[at, rem]
            if ok is not None:
                c = np.where(ok, c, np.inf)
            r = int(np.argmin(c))
        j = int(rem[r])
        if hl is not None:
            hl[picks[j, 0], picks[j, 1]] -= 1
            hl[places[j, 0], places[j, 1]] += 1
        order[k] = j
        rem = np.delete(rem, r)
        at = j
    return order


def time_pairing(plan: Plan, prof: MachineProfile) -> Plan:
    """``plan`` with each stage re-paired and ordered by estimated time on ``prof`` (pure)."""
    seq = plan.sequence
    n = len(seq)
    if n < 2 or not seq.feasible:
        return plan
    h = plan.heights_initial.copy()
    out_p, out_q, out_s = [], [], []
    last: I64 | None = None
    cuts = np.nonzero(np.diff(seq.stages))[0] + 1
    for stage in np.split(np.arange(n), cuts):
        p, q = seq.picks[stage], seq.places[stage]
        independent = (len(np.unique(p[:, :2], axis=0)) == len(p) and len(np.unique(q[:, :2], axis=0)) == len(q)
                       and not (set(map(tuple, p[:, :2].tolist())) & set(map(tuple, q[:, :2].tolist()))))
        if 1 < len(stage) <= MAX_STAGE and independent:
            h_after_picks = h.copy()
            np.subtract.at(h_after_picks, (p[:, 0], p[:, 1]), 1)
            r, col = linear_sum_assignment(carried_time_s(h_after_picks, prof, p, q))
            p, q = p[r], q[col]
            h_most = h.copy()
            np.add.at(h_most, (q[:, 0], q[:, 1]), 1)
            order = time_order(h_most, prof, p, q, last)
            assert order is not None
            p, q = p[order], q[order]
        elif 1 < len(stage) <= MAX_STAGE:  # dependent moves: the strategy's pairs, ordered where they may be
            h_most = h.copy()
            np.add.at(h_most, (q[:, 0], q[:, 1]), 1)
            dep = time_order(h_most, prof, p, q, last, live=h)
            if dep is not None:
                p, q = p[dep], q[dep]
        np.subtract.at(h, (p[:, 0], p[:, 1]), 1)
        np.add.at(h, (q[:, 0], q[:, 1]), 1)
        out_p.append(p)
        out_q.append(q)
        out_s.append(seq.stages[stage])
        last = q[-1]
    picks, places = np.concatenate(out_p), np.concatenate(out_q)
    new = Sequence(picks, places, np.concatenate(out_s), pair_costs(picks, places, plan.z_max), seq.feasible)
    return dataclasses.replace(plan, sequence=new)
