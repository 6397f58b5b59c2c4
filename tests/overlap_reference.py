"""The overlapped toolpath's candidates travel by travel: a frozen oracle for the batched build.

:func:`pnpcam.toolpath.overlap.overlap_travels` makes every travel's straight taut path and
detours at once, over the heights each travel sees; this file makes one travel's at a time over
one height map, the way the package did before it batched them, and the tests hold the two
equal (and check the per-travel paths against the verifier's sweep).  Not shipped: only tests
use it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from pnpcam.machine.profile import MachineProfile
from pnpcam.toolpath.detours import _height_under, plan_detours
from pnpcam.toolpath.routes import CornerMap, pull_taut
from pnpcam.toolpath.taut import Point, TautJob, _chain, taut_paths


def upper_hull(s: npt.NDArray[np.float64], z: npt.NDArray[np.float64]) -> list[tuple[float, float]]:
    """Upper convex hull of points ``(s, z)``, left to right (monotone chain)."""
    order = np.lexsort((z, s))
    zs = z[order]
    # a point with a point at least as high on each side lies under the chord between them: only
    # the running maxima from the left and from the right can be hull vertices
    left = np.maximum.accumulate(zs)
    right = np.maximum.accumulate(zs[::-1])[::-1]
    keep = np.ones(len(zs), dtype=bool)
    keep[1:-1] = (zs[1:-1] > left[:-2]) | (zs[1:-1] > right[2:])
    kept = order[keep]
    return _chain(s[kept].tolist(), z[kept].tolist())


def travel_path(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                via: tuple[tuple[float, float], ...] = (), lift_mm: float = 0.0) -> list[Point]:
    """Tip points after ``a`` up to ``b`` (tool-tip work mm): the taut path over the columns.

    ``h``: ``int64 (nx, ny)`` column heights (cells) at this moment; ``a``, ``b``: tip at the
    approach points above the start and end columns; ``via``: horizontal waypoints ``(x, y)``
    mm the path turns at (a detour around tall columns, :func:`travel_candidates`).  Seen along
    the horizontal polyline ``a, *via, b`` unrolled (``s`` = horizontal distance along it), the
    path is the taut string over every column the footprint meets; it gets a vertex at every
    waypoint.  ``lift_mm``: the body rises at least this far above ``a`` before its footprint
    leaves the start column (``motion.lift = "path"``: ``a`` is the contact point on the part's
    top face and the lift is the start of the path).
    """
    return travel_paths(h, prof, a, b, carrying, [via], lift_mm)[0]


def travel_paths(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                 vias: list[tuple[tuple[float, float], ...]], lift_mm: float = 0.0) -> list[list[Point]]:
    """:func:`travel_path` along each of the horizontal polylines ``a, *via, b`` of ``vias`` at once
    (one path per ``via``; :func:`taut_paths` over the heights ``h``)."""
    return taut_paths(prof, h.shape, [TautJob(a, b, carrying, via, lift_mm, 0) for via in vias],
                      lambda _, ii, jj: h[ii, jj])


def travel_candidates(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                      lift_mm: float = 0.0, straight: list[Point] | None = None) -> list[list[Point]]:
    """The straight taut path first, then, when it climbs over something higher than both ends
    (more than ``clearance_margin_mm`` above them), detours around what it
    climbs over: the two L-shaped paths (turning at ``(b.x, a.y)`` or ``(a.x, b.y)``) and the
    two through a point beside the midpoint (half the distance to the left or right, inside the
    envelope).  Each is
    the taut path over the columns its own footprint meets, so each is as safe as the straight
    one; the caller keeps the fastest.  A detour is not built when even its horizontal legs at
    full speed, the least climb any path needs, or the climb over the column under its waypoint
    take longer than the straight path with every axis at full speed (it would not be faster).
    """
    if straight is None:  # else: this travel's straight path, made before (travel_path)
        straight = travel_path(h, prof, a, b, carrying, (), lift_mm)
    vias = detour_vias(h, prof, a, b, carrying, straight, lift_mm)
    return [straight, *travel_paths(h, prof, a, b, carrying, vias, lift_mm)] if vias else [straight]


def detour_vias(h: npt.NDArray[np.int64], prof: MachineProfile, a: Point, b: Point, carrying: bool,
                straight: list[Point], lift_mm: float = 0.0,
                corners: CornerMap | None = None) -> list[tuple[tuple[float, float], ...]]:
    """The waypoints of the detours :func:`travel_candidates` builds for the travel whose straight
    taut path over the heights ``h`` is ``straight`` (none when it climbs over nothing).
    ``corners``: the walk's :class:`CornerMap` of ``h`` for the grid route (kept across travels)."""
    d = plan_detours(h, prof, a, b, carrying, straight, lift_mm, corners)
    if d is None:
        return []
    if d.route is not None:
        route = pull_taut([d.route], prof)[0]
        if route and d.passes(prof, route, _height_under(h, prof, route[0])):
            return [*d.kept, route]
    return list(d.kept)
