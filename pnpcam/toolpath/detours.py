"""Detours round what a travel's straight taut path climbs over, and the walk that finds them.

A travel whose straight taut path (:mod:`pnpcam.toolpath.taut`) climbs more than
``clearance_margin_mm`` above both its ends may be faster going round: the two L-shaped paths
(turning at ``(b.x, a.y)`` or ``(a.x, b.y)``), the two through a point beside the midpoint (half
the distance to the left or right, inside the envelope) and the grid route
(:mod:`pnpcam.toolpath.routes`).  Each is the taut path over the columns its own footprint
meets, so each is as safe as the straight one; the overlap clearance mode
(:mod:`pnpcam.toolpath.overlap`) keeps the fastest.  A detour is not built when even its
horizontal legs at full speed, the least climb any path needs, or the climb over the column
under its waypoint take longer than the straight path with every axis at full speed
(:meth:`Detours.passes`).

:class:`DetourWalk` finds the detours of all of a plan's travels over the live heights, for any
range of travels (ranges are independent: the caller may run two on two cores).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pnpcam.geometry import HeightLog
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.model import Budget
from pnpcam.toolpath.routes import CornerMap, CornerRoute, pull_taut, route_corners
from pnpcam.toolpath.taut import Point, TautJob, column_of, taut_paths

#: ``(travel, path, its horizontal waypoints)`` of the detours of a range of travels
#: (:meth:`DetourWalk.detours`)
DetourPaths = list[tuple[int, list[Point], tuple[tuple[float, float], ...]]]


@dataclass(frozen=True)
class Detours:
    """A travel's detours before its grid route is pulled taut (:func:`plan_detours`): the
    straight-path figures they are judged by, the L-shaped and midpoint detours that passed, and
    the grid route, if any, still in corner units."""

    a: Point
    b: Point
    below_mm: float
    low_mm: float
    t_climb_s: float
    t_straight_s: float
    kept: tuple[tuple[tuple[float, float], ...], ...]
    route: CornerRoute | None

    def passes(self, prof: MachineProfile, via: tuple[tuple[float, float], ...], over_cells: int | None) -> bool:
        """Whether the detour through ``via`` can be faster than the straight path: its legs at
        full speed, the least climb, and the climb over the column under its first waypoint
        (``over_cells`` high; None off the grid) all take less than the straight path at full
        speed."""
        a, b, v = self.a, self.b, prof.limits.max_velocity_mm_s
        if len(via) == 1:  # an L-shaped or midpoint detour: the same sum, term by term
            (wx, wy), = via
            t_xy = (0 + max(abs(wx - a[0]) / v[0], abs(wy - a[1]) / v[1])) + max(abs(b[0] - wx) / v[0], abs(b[1] - wy) / v[1])
        else:
            xy = [(a[0], a[1]), *via, (b[0], b[1])]
            t_xy = sum(max(abs(q[0] - u[0]) / v[0], abs(q[1] - u[1]) / v[1]) for u, q in itertools.pairwise(xy))
        # the detour passes over the column under its waypoint: at least that high
        over = prof.grid_origin_mm[2] + float(over_cells) * prof.part_mm + self.below_mm if over_cells is not None else 0.0
        t_via = (2 * max(self.low_mm, over) - a[2] - b[2]) / v[2]
        return max(t_xy, self.t_climb_s, t_via) < self.t_straight_s


def _height_under(h: npt.NDArray[np.int64], prof: MachineProfile, xy: tuple[float, float]) -> int | None:
    """Height (cells) of the column under the point ``xy`` (mm), None off the grid."""
    i, j = column_of((xy[0], xy[1], 0.0), prof.grid_origin_mm, prof.part_mm)
    nx, ny = h.shape
    return int(h[i, j]) if 0 <= i < nx and 0 <= j < ny else None


def climbs_over(prof: MachineProfile, a: Point, b: Point, straight: list[Point], lift_mm: float = 0.0) -> bool:
    """Whether the straight path from ``a`` to ``b`` (its points after ``a``) climbs more than
    ``clearance_margin_mm`` above both ends (the start lifted ``lift_mm``): only then can a
    detour be lower (:func:`plan_detours`)."""
    return max(q[2] for q in straight) > max(a[2] + lift_mm, b[2]) + prof.clearance_margin_mm + 1e-9


def plan_detours(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                 straight: list[Point], lift_mm: float = 0.0, corners: CornerMap | None = None) -> Detours | None:
    """A travel's detours up to the grid route's pull: the L-shaped and midpoint detours that
    pass, and the grid route in corner units (its pull and its test are done for many travels
    at once by the caller, :func:`pull_taut`).  None when the straight path climbs over nothing."""
    if not climbs_over(prof, a, b, straight, lift_mm):
        return None  # it climbs over nothing higher than its ends: no detour is lower
    low = max(a[2] + lift_mm, b[2])
    peak = max(q[2] for q in straight)
    v = prof.limits.max_velocity_mm_s
    p, o = prof.part_mm, prof.grid_origin_mm
    below = p if carrying else 0.0
    d = Detours(a, b, below, low, (2 * low - a[2] - b[2]) / v[2], _velocity_time_s([a, *straight], v), (), None)
    vias: list[tuple[tuple[float, float], ...]] = []
    dx, dy = b[0] - a[0], b[1] - a[1]
    if dx and dy:
        vias += [((b[0], a[1]),), ((a[0], b[1]),)]
    if dx or dy:
        mx, my = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2
        (ex0, ex1), (ey0, ey1), _ = prof.envelope_mm  # the tip stays inside the machine
        for sx, sy in ((mx - dy / 2, my + dx / 2), (mx + dy / 2, my - dx / 2)):
            vias.append(((min(max(sx, ex0), ex1), min(max(sy, ey0), ey1)),))
    kept = tuple(via for via in vias if d.passes(prof, via, _height_under(h, prof, via[0])))
    level = math.floor((peak - o[2] - below - prof.clearance_margin_mm) / p + 1e-9)
    return dataclasses.replace(d, kept=kept, route=route_corners(h, prof, a, b, level, corners))


def _velocity_time_s(pts: list[Point], v: tuple[float, float, float]) -> float:
    """Time of the polyline ``pts`` with every axis at its velocity limit and no acceleration."""
    return sum(max(abs(q[0] - u[0]) / v[0], abs(q[1] - u[1]) / v[1], abs(q[2] - u[2]) / v[2])
               for u, q in itertools.pairwise(pts))

@dataclass(frozen=True)
class DetourWalk:
    """The detours of a plan's travels (:func:`~pnpcam.toolpath.overlap.overlap_travels`), for any range of them: the walk
    over the live heights starts from the heights the range's first travel sees, so two ranges
    are independent (the caller may run them on two cores, :class:`pnpcam.job.TwoCoreWalk`) and together give the
    same detours, in the same order, as one walk."""

    prof: MachineProfile
    h0: npt.NDArray[np.int64]
    jobs: list[TautJob]
    paths: list[list[Point]]
    log: HeightLog
    changed: npt.NDArray[np.intp]
    delta: npt.NDArray[np.int64]

    def split(self, share: float) -> int:
        """The travel before which ``share`` of the walk's work lies: only travels whose
        straight path climbs over something get detours, so ``share`` of those come before it
        (on the benchmark jobs halves by this count take within 10 % of each other; weighting
        them by length did worse)."""
        climbs = [t for t, (job, q) in enumerate(zip(self.jobs, self.paths, strict=True))
                  if climbs_over(self.prof, job.a, job.b, q, job.lift_mm)]
        k = round(share * len(climbs))
        return climbs[k] if k < len(climbs) else len(self.jobs)

    def detours(self, t0: int, t1: int, budget: Budget) -> DetourPaths:
        """``(travel, path, waypoints)`` of every detour of travels ``t0 .. t1 - 1``, in travel order: the
        L-shaped and midpoint detours that pass and the grid route pulled taut (:func:`plan_detours`,
        :func:`~pnpcam.toolpath.routes.pull_taut` in batches of :data:`PULL_EVERY`), each the
        taut path over the heights of its moment."""
        prof, jobs, changed, delta = self.prof, self.jobs, self.changed, self.delta
        h = self.h0.copy()  # the heights travel t0 sees
        np.add.at(h, (changed[:t0, 0], changed[:t0, 1]), delta[:t0])
        corners = CornerMap(h)  # the live heights (corners.h): detours depend on them
        planned: dict[int, Detours] = {}
        # the grid routes are pulled taut in batches of PULL_EVERY as the walk goes (each route is
        # pulled alone; a batch holds the blocked tables of its own routes only), then judged over
        # the heights of their moment
        pending: list[tuple[int, CornerRoute]] = []
        pulled: dict[int, tuple[tuple[float, float], ...]] = {}
        for t in range(t0, t1):
            job = jobs[t]
            d = plan_detours(corners.h, prof, job.a, job.b, job.carrying, self.paths[t], job.lift_mm, corners)
            if d is not None:
                planned[t] = d
                if d.route is not None:
                    pending.append((t, d.route))
                    planned[t] = dataclasses.replace(d, route=None)  # its table is dropped once the batch is pulled
                    if len(pending) == PULL_EVERY:
                        pulled.update(zip((k for k, _ in pending), pull_taut([r for _, r in pending], prof), strict=True))
                        pending = []
            if t % PULL_EVERY == 0:
                budget.tick("detours: travels", t, len(jobs))
            corners.change(int(changed[t, 0]), int(changed[t, 1]), int(delta[t]))
        pulled.update(zip((k for k, _ in pending), pull_taut([r for _, r in pending], prof), strict=True))
        found = [(t, planned[t], via) for t, via in sorted(pulled.items()) if via]
        unders = _heights_under(prof, self.log, self.h0.shape, [(t, via[0]) for t, _, via in found])
        route_of = {t: via for (t, d, via), under in zip(found, unders, strict=True) if d.passes(prof, via, under)}
        more: list[TautJob] = []
        for t, d in planned.items():
            job = jobs[t]
            for via in [*d.kept, *([route_of[t]] if t in route_of else [])]:
                more.append(TautJob(job.a, job.b, job.carrying, via, job.lift_mm, t))
        return [(job.key, q, job.via) for job, q in zip(more, taut_paths(prof, self.h0.shape, more, self.log.at), strict=True)]


#: grid routes pulled taut together during the detour walk (their blocked tables live until then)
PULL_EVERY = 2048


def _heights_under(prof: MachineProfile, log: HeightLog, shape: tuple[int, ...],
                   at: list[tuple[int, tuple[float, float]]]) -> list[int | None]:
    """Height (cells) of the column under each point ``(t, (x, y))`` as travel ``t`` sees it
    (:meth:`HeightLog.at`), None off the grid."""
    cols = [column_of((xy[0], xy[1], 0.0), prof.grid_origin_mm, prof.part_mm) for _, xy in at]
    on = [k for k, (i, j) in enumerate(cols) if 0 <= i < shape[0] and 0 <= j < shape[1]]
    out: list[int | None] = [None] * len(at)
    if on:
        hs = log.at(np.asarray([at[k][0] for k in on], dtype=np.intp), np.asarray([cols[k][0] for k in on], dtype=np.intp),
                    np.asarray([cols[k][1] for k in on], dtype=np.intp))
        for k, v in zip(on, hs.tolist(), strict=True):
            out[k] = v
    return out


WalkRunner = Callable[[DetourWalk, Budget], DetourPaths]
"""How a :class:`DetourWalk` is run: ``(walk, budget) -> (travel, path, waypoints)`` of every detour of all
its travels, in travel order (:func:`in_turn`, or two ranges on two cores:
:class:`pnpcam.job.TwoCoreWalk`)."""


def in_turn(walk: DetourWalk, budget: Budget) -> DetourPaths:
    """The whole walk in this process, in one range."""
    return walk.detours(0, len(walk.jobs), budget)
