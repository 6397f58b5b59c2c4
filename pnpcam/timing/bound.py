"""A lower bound on the machine time of a plan on a machine (its moves in its order, any safe path;
``any_order_s``: in any order).

It holds for every program the dry-run verifier accepts that follows the profile's motion rules
(each descent ends with the vertical ``approach_mm`` at approach feed; the body rises
``approach_mm`` above the contact before it leaves the column it was picked from or set on:
a vertical lift, or with ``motion.lift = "path"`` the start of the path).  With overlapped
motion the verifier also proves that the program keeps the profile's margins
(:mod:`pnpcam.verify.batch`), and the bound counts them (below; ``margins_s`` is what they
add, so ``total_s - margins_s`` would hold for a program that kept no margins).  Per move:

* the two settle dwells;
* the two descents' last ``approach_mm`` at approach feed, each at most ``approach_feed`` fast
  and ending at rest on a vertical segment, whose acceleration is Z's in every planner model:
  ``d / v + v / (2 a_z)`` (:func:`_approach_s`);
* with a separate lift (``lift = "rapid"`` / ``"approach_feed"``), the two lifts of
  ``approach_mm``, each from rest (after the dwell), along Z: at least ``sqrt(2 d / a_z)``
  (or ``v/(2a) + d/v`` when the speed limit is reached), or at approach feed;
* the carried travel from the contact on the pick (after the lift, when it is separate) to the
  approach point above the seat: no axis faster than its velocity limit, so at least
  ``max(|dx|/vx, |dy|/vy, Z/vz)``, where ``Z`` is the vertical distance the tip must cover: up
  to the move's *pass height* and down again.  The pass height is the highest of the lift's
  top, the approach point and the bottleneck of :mod:`pnpcam.timing.passheight` (the lowest
  height any collision-free carried path between the two columns must reach, with the heights
  of that moment, the part's edge below the tip and less the verifier's tolerance).

Empty travel, from the contact on one move's seat to the approach point above the next move's
pick, has the same bound with the empty gripper's pass height (the same bottleneck with the
heights after the place, the tip at most ``tol`` below a column's top; counted when the
gripper's footprint is wider than ``2 tol``, so it cannot slip between two columns).

*Margins* (overlapped motion, :func:`_margins`): every verified program keeps every column
the body's footprint grown by ``side_margin_mm`` meets ``clearance_margin_mm`` below the body
(capped at ``clearance_mm``; the own start and end columns without margin; both short by at
most ``MARGIN_TOL_MM``, which the bound subtracts), except on vertical motion.  With the grown footprint wider than a part,
:func:`~pnpcam.timing.passheight.margin_levels` gives a higher pass height, and the body meets
all eight neighbours of its start column as soon as it moves off the centre, and of its end
column until it is back on it: the travel starts with a vertical climb above them and ends
with a vertical descent from above them.  The three phases do not overlap in time; the
vertical ones move at most at Z's speed and acceleration, the path speed is at most Z's where
they meet the middle one, and the middle one covers the axes' distances less the vertical
phases' (:func:`_travel_s`; moving Z distance from the middle into a vertical phase never
lowers the sum, so the least vertical phases give the bound).

In any order each pick has one predecessor seat (the first none), so the empty travel is at
least the cost of the best assignment of seats to picks (each seat followed by another move's
pick; its ``Z`` the lift plus the height difference, without pass heights), computed
exactly with scipy's ``linear_sum_assignment`` up to ``ASSIGN_MAX`` moves and as the sum of
each pick's cheapest predecessor beyond (a k-d tree in the Chebyshev metric on coordinates
scaled by ``1/v``; there the empty ``Z`` is the height difference only).  Of the
accelerations only the ramps a travel cannot avoid are counted (from rest after a vacuum
switch, down to approach feed at its end, the vertical phases' at Z's acceleration:
:func:`_chain_s`, :func:`_travel_s`); corners and the top of a climb are not (every planner
model turns at a junction without stopping).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from pnpcam.geometry import MARGIN_TOL_MM
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan
from pnpcam.timing.passheight import margin_levels, travel_levels

ASSIGN_MAX = 4000


@dataclass(frozen=True)
class TimeBound:
    """Parts of the lower bound (s): ``fixed_s`` (dwells, approaches, separate lifts),
    ``carried_s``, ``empty_s`` (empty travel in the plan's order); ``total_s`` their sum, the
    bound for the plan.  ``empty_any_order_s``: the empty travel of the best order of the same
    moves (an assignment; ``exact_assignment``: optimal, else the weaker cheapest-predecessor
    sum), so ``any_order_s`` bounds every order of the plan's moves.  ``margins_s``: how much of
    ``carried_s + empty_s`` the profile's margins add (overlapped motion keeps them on every path;
    ``total_s - margins_s`` bounds every verified program with the same lift and approach,
    margins or not).  The assignment is solved
    when one of these is first asked for (``build`` prints only ``total_s``): ``any_order``
    returns ``(empty_any_order_s, exact_assignment)``."""

    fixed_s: float
    carried_s: float
    empty_s: float
    margins_s: float
    any_order: Callable[[], tuple[float, bool]] = field(repr=False, compare=False)

    @functools.cached_property
    def _any_order(self) -> tuple[float, bool]:
        return self.any_order()

    @property
    def empty_any_order_s(self) -> float:
        return self._any_order[0]

    @property
    def exact_assignment(self) -> bool:
        return self._any_order[1]

    @property
    def total_s(self) -> float:
        return self.fixed_s + self.carried_s + self.empty_s

    @property
    def any_order_s(self) -> float:
        return self.fixed_s + self.carried_s + self.empty_any_order_s


def _axis_time(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], vmax: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """``max`` over axes of ``|b - a| / vmax`` for broadcast ``a``, ``b`` of shape ``(..., 3)``."""
    out = np.abs(b[..., 0] - a[..., 0]) / vmax[0]
    for ax in (1, 2):
        np.maximum(out, np.abs(b[..., ax] - a[..., ax]) / vmax[ax], out=out)
    return np.asarray(out, dtype=np.float64)


def _from_rest_s(d: float, v: float, a: float) -> float:
    return math.sqrt(2 * d / a) if d <= v * v / (2 * a) else v / (2 * a) + d / v


def _margins(prof: MachineProfile) -> bool:
    """Whether the bound may count the profile's margins (:func:`~pnpcam.timing.passheight.margin_levels`):
    overlapped motion keeps them on every path it makes, and both bodies grown by the side margin
    are wider than a part."""
    grow = prof.side_margin_mm - MARGIN_TOL_MM  # the verifier lets the margins fall short by the tolerance
    return prof.clearance_mode == "overlap" and grow > 0 and prof.tool_footprint_mm / 2 + grow > prof.part_mm / 2


def _margin_height(levels: npt.NDArray[np.int64], prof: MachineProfile, below: float) -> npt.NDArray[np.float64]:
    """Tip height (mm) over the margin levels: a column ``L`` cells high is kept
    ``clearance_margin_mm`` below the body hanging ``below`` mm under the tip, capped at
    ``clearance_mm`` as the toolpath caps it, less the tolerance the verifier allows
    (:mod:`pnpcam.verify.batch`); level 0 (no column met): no height."""
    z = np.minimum(prof.grid_origin_mm[2] + levels * prof.part_mm + below + prof.clearance_margin_mm, prof.clearance_mm) - MARGIN_TOL_MM
    return np.where(levels > 0, z, -np.inf)


def _approach_s(d: float, v: float, a: float) -> float:
    """Least time of the vertical approach: ``d`` mm at most ``v`` fast, ending at rest, its
    speed changing at most ``a`` (a vertical segment's acceleration is Z's in every planner
    model): cruise at ``v`` and brake, ``d / v + v / (2 a)``, or brake all the way when ``d`` is
    shorter than the braking distance."""
    return d / v + v / (2 * a) if d >= v * v / (2 * a) else math.sqrt(2 * d / a)


def _axis_s(d: npt.NDArray[np.float64], v: float, acc: float, v0: float | npt.NDArray[np.float64],
            v1: float | npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Least time for one axis to cover ``d`` (mm, total variation) at most ``v`` fast, when the
    path speed is ``v0`` at the start, at most ``v1`` at the end and changes at most ``acc``
    (mm/s²): the axis is at most ``min(v, v0 + acc t, v1 + acc (T - t))`` fast, so
    ``d <= v T - (v - v0)²/(2 acc) - (v - v1)²/(2 acc)`` once ``T`` covers both ramps; below
    that the plain ``d / v``.  ``v0 = v`` or ``v1 = v``: no ramp there."""
    r0, r1 = np.maximum(v - np.asarray(v0), 0.0), np.maximum(v - np.asarray(v1), 0.0)
    t1 = (d + (r0**2 + r1**2) / (2 * acc)) / v
    return np.where(t1 >= (r0 + r1) / acc, t1, d / v)


def _chain_s(dx: npt.NDArray[np.float64], dy: npt.NDArray[np.float64], dz: npt.NDArray[np.float64],
             prof: MachineProfile, from_rest: bool) -> npt.NDArray[np.float64]:
    """Least time of a travel whose axes cover ``dx, dy, dz`` mm (broadcast arrays), ending where
    the approach at approach feed begins (path speed at most that feed), starting at rest when
    ``from_rest``.  The path speed is continuous in every planner model and changes at most
    ``sqrt(ax² + ay² + az²)`` (a segment's acceleration is the largest no axis exceeds)."""
    v = prof.limits.max_velocity_mm_s
    acc = math.sqrt(sum(a * a for a in prof.limits.max_accel_mm_s2))
    v1 = prof.approach_feed_mm_min / 60.0
    out = None
    for d, vi in ((dx, v[0]), (dy, v[1]), (dz, v[2])):
        t = _axis_s(np.asarray(d, dtype=np.float64), vi, acc, 0.0 if from_rest else vi, min(v1, vi))
        out = t if out is None else np.maximum(out, t)
    assert out is not None
    return out


def _travel_s(dx: npt.NDArray[np.float64], dy: npt.NDArray[np.float64], dz: npt.NDArray[np.float64],
              up: npt.NDArray[np.float64], down: npt.NDArray[np.float64], prof: MachineProfile,
              from_rest: bool) -> npt.NDArray[np.float64]:
    """:func:`_chain_s` of a travel that first rises ``up`` mm and last descends ``down`` mm
    vertically (``float64`` arrays, 0: no vertical part): the three phases do not overlap, the
    vertical ones at most Z's speed and acceleration (a vertical segment's in every planner
    model), the path speed at most Z's where a vertical phase meets the middle one, and the middle
    covers the axes' distances less the vertical phases'.  With ``up = down = 0`` it is
    :func:`_chain_s`."""
    v = prof.limits.max_velocity_mm_s
    vz, az = v[2], prof.limits.max_accel_mm_s2[2]
    acc = math.sqrt(sum(a * a for a in prof.limits.max_accel_mm_s2))
    vf = min(prof.approach_feed_mm_min / 60.0, vz)
    rising, falling = up > 0, down > 0
    if from_rest:
        t_up = np.where(up <= vz * vz / (2 * az), np.sqrt(2 * np.maximum(up, 0.0) / az), vz / (2 * az) + up / vz)
    else:
        t_up = up / vz
    # down to the approach: brake from Z's speed to the approach feed at Z's acceleration
    w = np.sqrt(vf * vf + 2 * az * np.maximum(down, 0.0))
    t_down = np.where(w >= vz, down / vz + (vz - vf) ** 2 / (2 * az * vz), (w - vf) / az)
    out = np.where(rising, t_up, 0.0) + np.where(falling, t_down, 0.0)
    mid = None
    for d, vi in ((dx, v[0]), (dy, v[1]), (np.maximum(dz - up - down, 0.0), vz)):
        v0 = np.where(rising, min(vz, vi), 0.0 if from_rest else vi)
        v1 = np.where(falling, min(vz, vi), min(vf, vi))
        t = _axis_s(np.asarray(d, dtype=np.float64), vi, acc, v0, v1)
        mid = t if mid is None else np.maximum(mid, t)
    assert mid is not None
    return np.asarray(out + mid, dtype=np.float64)


def _lift_s(prof: MachineProfile) -> float:
    """Least time of a separate lift (0 when the lift is part of the travel: its Z is counted there)."""
    vz, az = float(prof.limits.max_velocity_mm_s[2]), float(prof.limits.max_accel_mm_s2[2])
    if prof.clearance_mode == "overlap" and prof.lift == "path":
        return 0.0
    if prof.lift == "rapid" and prof.clearance_mode == "overlap":
        return _from_rest_s(prof.approach_mm, vz, az)
    return prof.approach_mm / (prof.approach_feed_mm_min / 60.0)


def _approach_points(plan: Plan, prof: MachineProfile) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The tip's approach points above each pick and each seat, ``float64 (n, 3)`` mm."""
    seq = plan.sequence
    o, p, ap = np.asarray(prof.grid_origin_mm), prof.part_mm, prof.approach_mm
    half = np.array([0.5, 0.5, 1.0])
    return o + (seq.picks + half) * p + np.array([0.0, 0.0, ap]), o + (seq.places + half) * p + np.array([0.0, 0.0, ap])


def travel_bounds_s(plan: Plan, prof: MachineProfile, margins: bool = True
                    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Per travel, the least time of the module docstring (without its approach at the end):
    ``float64 (n,)`` carried travels, ``float64 (n - 1,)`` empty travels in the plan's order
    (pure).  ``margins``: count the profile's margins where overlapped motion keeps them
    (:func:`_margins`)."""
    return _travel_bounds(plan, prof, margins)[0]


Bounds = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]


def _travel_bounds(plan: Plan, prof: MachineProfile, margins: bool) -> tuple[Bounds, Bounds]:
    """:func:`travel_bounds_s` with the margins as asked, and without them (the same arrays
    when no margins are counted): the pass heights over the live columns found once."""
    seq = plan.sequence
    n = len(seq)
    p = prof.part_mm
    oz = prof.grid_origin_mm[2]
    separate = not (prof.clearance_mode == "overlap" and prof.lift == "path")
    rise = 0.0 if separate else prof.approach_mm  # Z from the contact up to the approach point, when it is in the travel
    tol = prof.pick_tolerance_mm
    pick_at, place_at = _approach_points(plan, prof)
    h0 = plan.heights_initial
    levels, empty_levels = travel_levels(h0, seq.picks, seq.places)
    margins = margins and _margins(prof)
    ml = margin_levels(h0, seq.picks, seq.places) if margins else None

    def bound(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], peak: npt.NDArray[np.floating[Any]],
              lv: npt.NDArray[np.int64] | None, ends: npt.NDArray[np.int64] | None, below: float) -> npt.NDArray[np.float64]:
        # from the contact below a (or a, after a separate lift) up to the peak and down to b
        start = a[:, 2] - rise
        up = down = np.zeros(len(a))
        if lv is not None and ends is not None:  # with margins it leaves and reaches the centres vertically
            peak = np.maximum(peak, _margin_height(lv, prof, below))
            up = np.maximum(_margin_height(ends[:, 0], prof, below) - start, 0.0)
            down = np.maximum(_margin_height(ends[:, 1], prof, below) - b[:, 2], 0.0)
        peak = np.maximum(np.maximum(peak, a[:, 2]), b[:, 2])
        d = np.abs(b - a)
        return _travel_s(d[:, 0], d[:, 1], 2 * peak - start - b[:, 2], up, down, prof, not separate)

    peak_c = oz + levels * p + p - tol
    s, t = place_at[:-1], pick_at[1:]  # each seat to the next move's pick, in the plan's order
    # the empty gripper cannot slip between two columns when it is wider than the gaps
    peak_e = oz + empty_levels * p - tol if prof.tool_footprint_mm / 2 > tol else np.full(max(n - 1, 0), -np.inf)
    plain = bound(pick_at, place_at, peak_c, None, None, p), bound(s, t, peak_e, None, None, 0.0)
    if ml is None:
        return plain, plain
    return (bound(pick_at, place_at, peak_c, ml.carried, ml.carried_ends, p),
            bound(s, t, peak_e, ml.empty, ml.empty_ends, 0.0)), plain


def machine_time_lower_bound(plan: Plan, prof: MachineProfile) -> TimeBound:
    """The lower bound of the module docstring for ``plan`` on ``prof`` (pure)."""
    n = len(plan.sequence)
    vz, az = float(prof.limits.max_velocity_mm_s[2]), float(prof.limits.max_accel_mm_s2[2])
    ap, fa_s = prof.approach_mm, prof.approach_feed_mm_min / 60.0
    fixed = n * (prof.settle_on_s + prof.settle_off_s + 2 * _approach_s(ap, min(fa_s, vz), az) + 2 * _lift_s(prof))
    (carried, empty), (c0, e0) = _travel_bounds(plan, prof, True)
    total = float(carried.sum() + empty.sum())
    plain = float(c0.sum() + e0.sum())
    separate = not (prof.clearance_mode == "overlap" and prof.lift == "path")
    pick_at, place_at = _approach_points(plan, prof)
    return TimeBound(fixed, float(carried.sum()), float(empty.sum()), max(total - plain, 0.0),
                     functools.partial(_any_order_s, pick_at, place_at, 0.0 if separate else ap, separate, prof,
                                       n <= ASSIGN_MAX))


def _any_order_s(pick_at: npt.NDArray[np.float64], place_at: npt.NDArray[np.float64], rise: float, separate: bool,
                 prof: MachineProfile, exact: bool) -> tuple[float, bool]:
    """Empty travel of the best order of the moves (module docstring): the optimal assignment
    when ``exact``, else the cheapest-predecessor sum; and ``exact``."""
    n = len(pick_at)
    vmax = np.asarray(prof.limits.max_velocity_mm_s)
    if exact:
        c = _chain_s(np.abs(place_at[:, None, 0] - pick_at[None, :, 0]), np.abs(place_at[:, None, 1] - pick_at[None, :, 1]),
                     rise + np.abs(place_at[:, None, 2] - pick_at[None, :, 2]), prof, not separate)  # seat i -> pick j
        np.fill_diagonal(c, 1e9)  # a move's own seat comes after its pick
        big = np.zeros((n + 1, n + 1))  # row n: the start (no predecessor); column n: the end
        big[:n, :n] = c
        rows, cols = linear_sum_assignment(big)
        return float(big[rows, cols].sum()), True
    # each pick's cheapest predecessor seat at velocity limits alone (below the chain time used
    # above): the L∞ distance after scaling each axis by 1/v, so a k-d tree (Chebyshev metric)
    # finds it; k = 2 skips the move's own seat
    tree = cKDTree(place_at / vmax)
    dist, idx = tree.query(pick_at / vmax, k=2, p=np.inf)
    own = idx[:, 0] == np.arange(n)
    best = np.where(own, dist[:, 1], dist[:, 0])
    any_order = float(np.sort(best)[1:].sum())  # the cheapest one may be the first move (none before it)
    return any_order, False
