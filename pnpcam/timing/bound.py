"""A lower bound on the machine time of a plan on a machine (any order of its moves, any path).

Per move, whatever the path:

* the two settle dwells;
* the two descents' last ``approach_mm`` at approach feed, each at most ``approach_feed`` fast;
* the two lifts of ``approach_mm``, each from rest (after the dwell): at least
  ``sqrt(2 d / a_z)`` (or ``v/(2a) + d/v`` when the speed limit is reached) — or at
  approach feed when the profile lifts at that feed;
* the carried travel from the approach point above the pick to the one above the seat: no axis
  faster than its velocity limit, so at least ``max(|dx|/vx, |dy|/vy, |dz|/vz)``.

Empty travel, from the approach point above one move's seat to the one above another move's
pick, has the same per-axis bound; in any order each pick has one predecessor seat (the first
none), so the sum is at least the cost of the best assignment of seats to picks (each seat
followed by another move's pick), computed exactly with scipy's ``linear_sum_assignment`` up to
``ASSIGN_MAX`` moves and as the sum of each pick's cheapest predecessor beyond (a k-d tree in
the Chebyshev metric on coordinates scaled by ``1/v``).  Acceleration
on the travels, corners and climbs over the structure are not counted, so the bound is below
any real program's time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.planner import Plan

ASSIGN_MAX = 4000


@dataclass(frozen=True)
class TimeBound:
    """Parts of the lower bound (s): ``fixed_s`` (dwells, approaches, lifts), ``carried_s``,
    ``empty_s``; ``total_s`` their sum; ``exact_assignment``: the empty-travel part is the
    optimal assignment (else the weaker cheapest-predecessor sum)."""

    fixed_s: float
    carried_s: float
    empty_s: float
    exact_assignment: bool

    @property
    def total_s(self) -> float:
        return self.fixed_s + self.carried_s + self.empty_s


def _axis_time(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], vmax: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """``max`` over axes of ``|b - a| / vmax`` for broadcast ``a``, ``b`` of shape ``(..., 3)``."""
    out = np.abs(b[..., 0] - a[..., 0]) / vmax[0]
    for ax in (1, 2):
        np.maximum(out, np.abs(b[..., ax] - a[..., ax]) / vmax[ax], out=out)
    return np.asarray(out, dtype=np.float64)


def _from_rest_s(d: float, v: float, a: float) -> float:
    return math.sqrt(2 * d / a) if d <= v * v / (2 * a) else v / (2 * a) + d / v


def machine_time_lower_bound(plan: Plan, prof: MachineProfile) -> TimeBound:
    """The lower bound of the module docstring for ``plan`` on ``prof`` (pure)."""
    seq = plan.sequence
    n = len(seq)
    p = prof.part_mm
    o = np.asarray(prof.grid_origin_mm)
    ap = prof.approach_mm
    fa_s = prof.approach_feed_mm_min / 60.0
    vmax = np.asarray(prof.limits.max_velocity_mm_s)
    vz, az = float(vmax[2]), float(prof.limits.max_accel_mm_s2[2])
    lift_s = _from_rest_s(ap, vz, az) if prof.lift == "rapid" and prof.clearance_mode == "overlap" else ap / fa_s
    fixed = n * (prof.settle_on_s + prof.settle_off_s + 2 * ap / fa_s + 2 * lift_s)
    pick_at = o + (seq.picks + np.array([0.5, 0.5, 1.0])) * p + np.array([0.0, 0.0, ap])
    place_at = o + (seq.places + np.array([0.5, 0.5, 1.0])) * p + np.array([0.0, 0.0, ap])
    carried = float(_axis_time(pick_at, place_at, vmax).sum())
    if n < 2:
        return TimeBound(fixed, carried, 0.0, True)
    if n <= ASSIGN_MAX:
        c = _axis_time(place_at[:, None, :], pick_at[None, :, :], vmax)  # seat i -> pick j
        np.fill_diagonal(c, 1e9)  # a move's own seat comes after its pick
        big = np.zeros((n + 1, n + 1))  # row n: the start (no predecessor); column n: the end
        big[:n, :n] = c
        rows, cols = linear_sum_assignment(big)
        return TimeBound(fixed, carried, float(big[rows, cols].sum()), True)
    # each pick's cheapest predecessor seat: the time is the L∞ distance after scaling each axis
    # by 1/v, so a k-d tree (Chebyshev metric) finds it; k = 2 skips the move's own seat
    tree = cKDTree(place_at / vmax)
    dist, idx = tree.query(pick_at / vmax, k=2, p=np.inf)
    own = idx[:, 0] == np.arange(n)
    best = np.where(own, dist[:, 1], dist[:, 0])
    empty = float(np.sort(best)[1:].sum())  # the cheapest one may be the first move (none before it)
    return TimeBound(fixed, carried, empty, False)
