"""Clearance mode ``overlap``: taut 3-D travels over the live column heights, or detours.

Each move's travels — empty from the last place to the pick, carrying from the pick to the
place — are instead of the template's steps 2–3 and 5–6 (:mod:`pnpcam.toolpath.template`) the
taut 3-D path of :mod:`pnpcam.toolpath.taut` from the approach point above the previous column
to the one above the next, over the column heights as they are at that moment (the first move
goes at clearance to above its pick and down), or a detour round what it climbs over when that
is faster (:mod:`pnpcam.toolpath.detours`, timed with the planner model).  The last part of
every descent stays the vertical approach at approach feed; the vertical lift off a pick or a
place is at approach feed or, with ``motion.lift = "rapid"``, a rapid; with
``motion.lift = "path"`` the lift is the start of the travel (``approach_mm`` up before the
footprint leaves the column).

Two passes: :func:`overlap_travels` walks the moves over the live column heights and collects,
per travel, its candidate paths; :func:`travels_toolpath` times all candidates of all travels at
once with the profile's planner model (each travel is one chain: it starts at rest after a
vacuum switch and ends at rest at the next) and writes the fastest of each travel.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from pnpcam.geometry import HeightLog
from pnpcam.machine.profile import MachineProfile
from pnpcam.parallel import both
from pnpcam.plan.model import NO_BUDGET, Budget
from pnpcam.plan.planner import Plan
from pnpcam.timing.planner import junction_deviation_mm, segments_durations_s
from pnpcam.toolpath.blend import corner_polygons
from pnpcam.toolpath.detours import DetourWalk, WalkRunner, in_turn
from pnpcam.toolpath.ops import DWELL, FEED, MARK, RAPID, VAC_OFF, VAC_ON, Toolpath
from pnpcam.toolpath.taut import Point, TautJob, blended_paths, taut_paths
from pnpcam.toolpath.template import NAN, cell_top_mm, without_null_moves


class Travel(NamedTuple):
    """One overlapped travel, tool-tip points in work mm."""

    start: Point  #: where its chain starts (at rest after a vacuum switch)
    lifted: Point | None  #: the approach point the vertical lift before it ends at, None without one
    contact: Point  #: the contact point it ends at
    candidates: list[list[Point]]  #: its candidate paths (points after the start): the straight taut path first
    #: per candidate the horizontal waypoints of its polyline (() the straight path; a detour's
    #: own), None for a blended path (:func:`with_blends`)
    vias: list[tuple[tuple[float, float], ...] | None]


def toolpath(plan: Plan, prof: MachineProfile, detours: bool = True, walk: WalkRunner | None = None) -> Toolpath:
    """The operations of ``plan`` with overlapped 3-D travel (pure; the fit is already checked).

    ``detours=False``: the straight taut paths only (a quicker toolpath, used to compare
    sequences before building the kept one in full); ``walk``: how the detour walk is run
    (:func:`overlap_travels`)."""
    travels = overlap_travels(plan, prof, detours, run=walk)
    return travels_toolpath(plan, prof, with_blends(plan, prof, travels) if detours else travels)


def blends_corners(prof: MachineProfile) -> bool:
    """Whether ``prof``'s travels get corner blends: ``motion.corner_blend_mm`` > 0 under a
    planner that runs through corners (not ``stop``)."""
    return prof.corner_blend_mm > 0 and junction_deviation_mm(prof.timing, prof.limits) > 0


#: a travel's best detour is also made with its horizontal bends rounded when it is within this
#: fraction of the travel's fastest candidate (all: 8,916 s on castle -> starfish; 0.1: 8,920 s
#: for 8 % less of that work; 0.02: 8,952 s)
ROUND_NEAR = 0.1


def with_blends(plan: Plan, prof: MachineProfile, travels: list[Travel]) -> list[Travel]:
    """``plan``'s ``travels`` (:func:`overlap_travels`) with corner blends among their candidates
    where the profile blends corners (:func:`blends_corners`; else ``travels`` as they are)
    (pure); the planner model then keeps the fastest of each (:func:`travels_toolpath`):

    * each travel's straight path blended;
    * where the planner model runs a detour fastest, that detour blended (only those: a plan has
      ~5 detours a travel, and blending them all took longer than the walk);
    * where a travel has a detour within :data:`ROUND_NEAR` of its fastest candidate, the best
      detour with its horizontal bends rounded (:func:`~pnpcam.toolpath.blend.corner_polygons`:
      waypoints on an arc in each bend, so it runs through them), as the taut path over that
      polyline and that path blended.  Each is the taut path over its own polyline, so it is
      safe as every detour is (the requirements along it), and the verifier checks it.

    Which detours are chosen is judged before any blend; the work is split over two cores
    (:func:`~pnpcam.parallel.both`): the straight paths' and fastest detours' blends on the second."""
    if not blends_corners(prof):
        return travels
    timed = _timed(travels, prof)
    best, best_s = _best(travels, timed)
    via_of = {t: v for t, c in enumerate(best) if (v := travels[t].vias[c])}  # the travels a detour is fastest on
    best_d, detour_s = _best(travels, timed, detours_only=True)
    near = {t: v for t, c in enumerate(best_d)
            if c >= 0 and detour_s[t] <= best_s[t] * (1 + ROUND_NEAR) and (v := travels[t].vias[c])}
    jobs, _, log, _, _ = _travel_jobs(plan, prof)
    lim = prof.limits
    ts = list(near)
    vias = corner_polygons([[(jobs[t].a[0], jobs[t].a[1]), *near[t], (jobs[t].b[0], jobs[t].b[1])] for t in ts],
                           prof.corner_blend_mm, junction_deviation_mm(prof.timing, lim), lim.max_velocity_mm_s[:2],
                           lim.max_accel_mm_s2[:2])
    rounded = [(t, jobs[t]._replace(via=v)) for t, v in zip(ts, vias, strict=True) if v is not None]
    detoured = [(t, jobs[t]._replace(via=v)) for t, v in via_of.items()]
    shape = plan.heights_initial.shape

    def blends_of(these: list[tuple[int, TautJob]]) -> list[list[Point] | None]:
        return blended_paths(prof, shape, [j for _, j in these], log.at, prof.corner_blend_mm, prof.blend_raise_mm)

    first = [*enumerate(jobs), *detoured]  # the straight paths and the fastest detours: blended on the second core

    def here() -> tuple[list[list[Point]], list[list[Point] | None]]:
        return taut_paths(prof, shape, [j for _, j in rounded], log.at), blends_of(rounded)

    def there() -> list[list[Point] | None]:
        return blends_of(first)

    halves: tuple[list[list[Point] | None], tuple[list[list[Point]], list[list[Point] | None]]] = both(there, here)
    first_blends, (rounded_paths, rounded_blends) = halves
    adds: list[tuple[int, list[Point] | None]] = [
        *zip([t for t, _ in first], first_blends, strict=True),
        *zip([t for t, _ in rounded], rounded_paths, strict=True),
        *zip([t for t, _ in rounded], rounded_blends, strict=True)]
    out = list(travels)
    for t, q in adds:
        if q:
            out[t] = out[t]._replace(candidates=[*out[t].candidates, q], vias=[*out[t].vias, None])
    return out


def _travel_jobs(plan: Plan, prof: MachineProfile
                 ) -> tuple[list[TautJob], list[tuple[Point, Point | None, Point]], HeightLog,
                            npt.NDArray[np.intp], npt.NDArray[np.int64]]:
    """Every travel's straight taut job (two per move, in program order), its ends (chain
    start, the end of the vertical lift before it or None, contact point), the heights each
    travel sees, and the column each changes after it (``(2n, 2)``) with how (``(2n,)``: -1 the
    pick's, +1 the place's) (pure)."""
    seq = plan.sequence
    n = len(seq)
    pick_tip = cell_top_mm(prof, seq.picks).tolist()
    place_tip = cell_top_mm(prof, seq.places).tolist()
    ap = prof.approach_mm
    path_lift = prof.lift == "path"
    h0 = plan.heights_initial
    # per travel: its straight job (from, to, carrying, lift) and (chain start, lift end, contact)
    jobs: list[TautJob] = []
    ends: list[tuple[Point, Point | None, Point]] = []
    here: Point | None = None  # tip where the travel starts (contact, or approach point after a lift)
    for m in range(n):
        for at, carrying in ((pick_tip[m], False), (place_tip[m], True)):
            x, y, z = at
            if here is None:  # first move: the head is at clearance somewhere; go there first
                here = (x, y, prof.clearance_mm)
            first = m == 0 and not carrying
            lifted = None if first or path_lift else here  # the approach point the vertical lift ends at
            origin = here if lifted is None else (here[0], here[1], here[2] - ap)
            jobs.append(TautJob(here, (x, y, z + ap), carrying, (), ap if path_lift and not first else 0.0, len(jobs)))
            ends.append((origin, lifted, (x, y, z)))
            here = (x, y, z) if path_lift else (x, y, z + ap)
    # the column each travel changes after it: the pick's (-1), then the place's (+1)
    changed = np.empty((2 * n, 2), dtype=np.intp)
    changed[0::2] = seq.picks[:, :2]
    changed[1::2] = seq.places[:, :2]
    delta = np.tile(np.array([-1, 1], dtype=np.int64), n)
    log = HeightLog(h0, changed, delta)
    return jobs, ends, log, changed, delta


def overlap_travels(plan: Plan, prof: MachineProfile, detours: bool = True, straight: list[Travel] | None = None,
                    budget: Budget = NO_BUDGET, run: WalkRunner | None = None) -> list[Travel]:
    """Every travel of ``plan`` (two per move, in program order) with its candidate paths (pure).

    The straight taut paths of all travels are made at once (:func:`~pnpcam.toolpath.taut.taut_paths`
    over the heights each travel sees, :class:`~pnpcam.geometry.HeightLog`); then, with ``detours``,
    one walk over the live heights (:class:`~pnpcam.toolpath.detours.DetourWalk`) picks each
    travel's detours and finds its grid route (:mod:`pnpcam.toolpath.routes`), and all detours
    are made (in batches under a memory cap) at once.  ``straight``: this plan's travels made
    with ``detours=False`` before; their straight paths are reused (the same paths, not made
    again).  ``budget``: progress of the detour walk (``"detours: travels"``, every
    :data:`~pnpcam.toolpath.detours.PULL_EVERY` travels; a large job's walk takes a while).
    ``run``: how the walk is run (:func:`~pnpcam.toolpath.detours.in_turn` by default; the
    caller may split it over two cores, :class:`pnpcam.job.TwoCoreWalk`): the travels are the
    same either way (tested)."""
    jobs, ends, log, changed, delta = _travel_jobs(plan, prof)
    h0 = plan.heights_initial
    if straight is not None:
        paths = [tr.candidates[0] for tr in straight]
    else:
        paths = taut_paths(prof, h0.shape, jobs, log.at)
    cands: list[list[list[Point]]] = [[q] for q in paths]
    vias: list[list[tuple[tuple[float, float], ...] | None]] = [[()] for _ in paths]
    if detours:
        walked = (run or in_turn)(DetourWalk(prof, h0, jobs, paths, log, changed, delta), budget)
        budget.tick("detours: travels", len(jobs), len(jobs))
        for t, q, via in walked:
            cands[t].append(q)
            vias[t].append(via)
    return [Travel(*e, c, v) for e, c, v in zip(ends, cands, vias, strict=True)]


def travels_toolpath(plan: Plan, prof: MachineProfile, travels: list[Travel]) -> Toolpath:
    """The operations of ``plan`` with the fastest candidate of each of its ``travels``
    (:func:`overlap_travels`) by the profile's planner model (pure)."""
    seq = plan.sequence
    n = len(seq)
    off = np.asarray(prof.tool_offset_mm)
    ap = prof.approach_mm
    fa = prof.approach_feed_mm_min
    path_lift = prof.lift == "path"
    chosen = _fastest_candidates(travels, prof)
    # the ops' fields, op after op (xyz flat: x, y, z of each op)
    kind: list[int] = [RAPID]
    xyz: list[float] = [NAN, NAN, prof.clearance_mm]
    feed: list[float] = [0.0]
    dwell: list[float] = [0.0]
    move: list[int] = [-1]
    none3 = (NAN, NAN, NAN)
    lift_kind = RAPID if prof.lift == "rapid" else None if path_lift else FEED
    lift_feed = 0.0 if prof.lift == "rapid" else fa
    t = 0
    for m in range(n):
        kind.append(MARK)
        xyz += none3
        feed.append(0.0)
        dwell.append(0.0)
        move.append(m)
        for vac, settle in ((VAC_ON, prof.settle_on_s), (VAC_OFF, prof.settle_off_s)):
            start, _, contact, _, _ = travels[t]
            path = [start, *chosen[t]] if m == 0 and vac == VAC_ON else chosen[t]
            t += 1
            k = len(path)
            kind += [RAPID] * k
            for q in path:
                xyz += q
            feed += [0.0] * k
            dwell += [0.0] * k
            move += [m] * k
            kind += (FEED, vac, DWELL)  # down onto the contact point, the vacuum switch, its settle time
            xyz += contact
            xyz += none3
            xyz += none3
            feed += (fa, 0.0, 0.0)
            dwell += (0.0, 0.0, settle)
            move += (m, m, m)
            if lift_kind is not None:  # the lift off the column, apart from the path
                kind.append(lift_kind)
                xyz += (contact[0], contact[1], contact[2] + ap)
                feed.append(lift_feed)
                dwell.append(0.0)
                move.append(m)
    pos = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    pos[1:] -= off[None, :]  # commanded point = tip - tool offset
    pos[0, 2] -= off[2]
    tp = Toolpath(np.asarray(kind, dtype=np.int8), pos, np.asarray(feed), np.asarray(dwell),
                  np.asarray(move, dtype=np.int32), seq.picks, seq.places, seq.costs)
    return without_null_moves(tp)


def _fastest_candidates(travels: list[Travel], prof: MachineProfile) -> list[list[Point]]:
    """Per travel the candidate path the planner model runs fastest (the first one on ties;
    :func:`_timed`)."""
    return [tr.candidates[c] for tr, c in zip(travels, _best(travels, _timed(travels, prof))[0], strict=True)]


Timed = tuple[list[tuple[int, int]], list[float]]
"""``(travel, candidate)`` of every candidate timed and its time, s (:func:`_timed`)."""


def _timed(travels: list[Travel], prof: MachineProfile) -> Timed:
    """The time of every candidate of every travel that has more than one (pure).

    Each candidate is timed as the chain it is part of: at rest at the travel's origin (after a
    vacuum switch), the vertical lift to the approach point if the profile lifts separately,
    the candidate's points, and the last ``approach_mm`` down to the contact point at approach
    feed, where the machine stops for the next vacuum switch.
    """
    fa = prof.approach_feed_mm_min
    lift_feed = 0.0 if prof.lift == "rapid" else fa
    cand_of: list[tuple[int, int]] = []
    flat: list[float] = []  # every chain's points, x y z, chain after chain
    n_pts: list[int] = []
    lifts: list[bool] = []
    for t, (origin, lifted, contact, cands, _) in enumerate(travels):
        if len(cands) == 1:
            continue
        for c, path in enumerate(cands):
            cand_of.append((t, c))
            pts = [origin, *([lifted] if lifted is not None else []), *path, contact]
            flat += itertools.chain.from_iterable(pts)
            n_pts.append(len(pts))
            lifts.append(lifted is not None)
    if not cand_of:
        return cand_of, []
    xyz = np.asarray(flat, dtype=np.float64).reshape(-1, 3)
    n_seg = np.asarray(n_pts, dtype=np.intp) - 1
    last = np.cumsum(n_pts) - 1  # each chain's last point: no segment starts there
    starts = np.ones(len(xyz), dtype=bool)
    starts[last] = False
    a_pts, b_pts = xyz[:-1][starts[:-1]], xyz[1:][starts[:-1]]
    first = np.cumsum(n_seg) - n_seg  # each chain's first segment
    feeds = np.zeros(len(a_pts))
    feeds[first + n_seg - 1] = fa  # the last approach_mm down to the contact point
    feeds[first[np.asarray(lifts, dtype=bool)]] = lift_feed  # the vertical lift, if the profile lifts apart
    rest = np.zeros(len(a_pts), dtype=bool)
    rest[first] = True
    owner = np.repeat(np.arange(len(cand_of)), n_seg)
    dur = segments_durations_s(a_pts, b_pts, feeds, rest, prof.timing, prof.limits)
    return cand_of, np.bincount(owner, weights=dur, minlength=len(cand_of)).tolist()


def _best(travels: list[Travel], timed: Timed, detours_only: bool = False) -> tuple[list[int], list[float]]:
    """Per travel of ``travels`` the index of its fastest candidate by ``timed`` (the first one on
    ties; 0 where only one was timed) and its time (inf where none was); with ``detours_only``
    the fastest of its detours (-1 where it has none)."""
    out = [-1 if detours_only else 0] * len(travels)
    times = [math.inf] * len(travels)
    for (t, c), time_s in zip(timed[0], timed[1], strict=True):
        if detours_only and not travels[t].vias[c]:
            continue
        if out[t] < 0 or times[t] == math.inf or time_s < times[t] - 1e-9:
            out[t], times[t] = c, time_s
    return out, times
