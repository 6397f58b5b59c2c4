"""Plan -> Toolpath: every move as a fixed, clearance-safe template of operations.

Per move (heights are tool-tip Z in work coordinates, cell tops at ``origin_z + (k+1)·part``):

1. MARK (move boundary: vacuum off, head at clearance — a safe resume point);
2. rapid at clearance to above the pick (x then y, or x and y together: ``motion.travel``);
3. rapid down to ``approach_mm`` above the part's top face, feed down onto it;
4. vacuum on, settle dwell; feed up ``approach_mm``, rapid up to clearance;
5. rapid at clearance to above the place cell (x then y, or together);
6. rapid down to ``approach_mm`` above the seat, feed down until the part sits on its support;
7. vacuum off, settle dwell; feed up ``approach_mm``, rapid up to clearance.

The program opens with a Z-only rapid to the clearance plane.

With ``motion.clearance_mode = "overlap"`` steps 2–3 and 5–6 are instead the taut 3-D path of
:mod:`pnpcam.toolpath.overlap` from the approach point above the previous column to the one
above the next, over the column heights as they are at that moment (the first move goes at
clearance to above its pick and down), or a detour round what it climbs over when that is
faster (:func:`~pnpcam.toolpath.overlap.travel_candidates`, timed with the planner model).  The
last part of every descent stays the vertical approach at approach feed; the vertical lift off a
pick or a place is at approach feed or, with ``motion.lift = "rapid"``, a rapid; with
``motion.lift = "path"`` the lift is the start of the travel (``approach_mm`` up before the
footprint leaves the column).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from pnpcam.errors import ToolpathError
from pnpcam.geometry import MARGIN_TOL_MM, HeightLog
from pnpcam.machine.profile import MachineProfile
from pnpcam.parallel import both
from pnpcam.plan.model import NO_BUDGET, Budget
from pnpcam.plan.planner import Plan
from pnpcam.timing.planner import segments_durations_s
from pnpcam.toolpath.ops import DWELL, FEED, MARK, RAPID, VAC_OFF, VAC_ON, Toolpath
from pnpcam.toolpath.overlap import (
    CornerMap,
    CornerRoute,
    Detours,
    Point,
    TautJob,
    _column_of,
    climbs_over,
    plan_detours,
    pull_taut,
    taut_paths,
)
from pnpcam.voxel.grid import IntArray

NAN = float("nan")
T = TypeVar("T")
#: ``(travel, path)`` of the detours of a range of travels (:meth:`_DetourWalk.detours`)
DetourPaths = list[tuple[int, list[Point]]]


def cell_top_mm(prof: MachineProfile, cells: IntArray) -> np.ndarray:
    """Tool-tip target above each cell's top face, ``float64 (n, 3)`` work mm (no tool offset)."""
    p = prof.part_mm
    o = np.asarray(prof.grid_origin_mm)
    xyz = np.empty((len(cells), 3))
    xyz[:, 0] = o[0] + (cells[:, 0] + 0.5) * p
    xyz[:, 1] = o[1] + (cells[:, 1] + 0.5) * p
    xyz[:, 2] = o[2] + (cells[:, 2] + 1.0) * p
    return xyz


def check_fits(prof: MachineProfile, plan: Plan) -> None:
    """Raise ToolpathError if the job does not fit the machine (before anything is written)."""
    check_grid_fits(prof, plan.grid_shape, plan.pitch_mm)


def check_grid_fits(prof: MachineProfile, grid_shape: tuple[int, int, int], pitch_mm: float) -> None:
    """Raise ToolpathError if a common grid of ``grid_shape`` cells does not fit ``prof``."""
    if abs(pitch_mm - prof.part_mm) > 1e-9:
        raise ToolpathError(
            f"the plan's parts are {pitch_mm:g} mm but machine {prof.name} handles {prof.part_mm:g} mm "
            f"parts ({prof.source}: grid.part_mm); plan with --pitch {prof.part_mm:g}"
        )
    nx, ny, nz = grid_shape
    p = prof.part_mm
    o = prof.grid_origin_mm
    (x0, x1), (y0, y1), (_z0, z1) = prof.envelope_mm
    lo = (o[0], o[1])
    hi = (o[0] + nx * p, o[1] + ny * p)
    if lo[0] < x0 or hi[0] > x1 or lo[1] < y0 or hi[1] > y1:
        raise ToolpathError(
            f"the job (structures + stock) spans X {lo[0]:g}..{hi[0]:g}, Y {lo[1]:g}..{hi[1]:g} mm but machine "
            f"{prof.name} reaches X {x0:g}..{x1:g}, Y {y0:g}..{y1:g} ({prof.source}: envelope); "
            "use a smaller model (--voxels), move grid.origin_mm, or change the stock side"
        )
    top = o[2] + nz * p
    need = top + p  # a carried part hangs one part below the tip
    if prof.clearance_mm - prof.tool_offset_mm[2] < need:
        raise ToolpathError(
            f"clearance {prof.clearance_mm:g} mm is below the tallest stack ({top:g} mm) plus a carried part "
            f"({p:g} mm); raise motion.clearance_mm in {prof.source} to at least {need:g}"
        )
    if need > z1:
        raise ToolpathError(f"the job needs Z {need:g} mm but machine {prof.name} reaches {z1:g} mm")


def toolpath(plan: Plan, prof: MachineProfile, detours: bool = True) -> Toolpath:
    """The operations of ``plan`` on machine ``prof`` (pure).  Raises ToolpathError.

    ``detours=False``: overlapped travels take the straight taut path only (a quicker toolpath,
    used to compare sequences before building the kept one in full)."""
    if not plan.sequence.feasible:
        raise ToolpathError("the plan's moves have no feasible order (GOS deadlock); plan with opt (the same cost, always feasible) or los")
    check_fits(prof, plan)
    if prof.clearance_mode == "overlap":
        return overlap_toolpath(plan, prof, detours)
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
    zt = travel_heights(plan, prof) - off[2] if prof.clearance_mode == "adaptive" else np.full(n, zc)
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
    return _without_null_moves(tp)


Travel = tuple[Point, Point | None, Point, list[list[Point]]]
"""One overlapped travel: (chain start, the approach point the vertical lift before it ends at or
None, the contact point it ends at, its candidate paths — the straight taut path first)."""


def overlap_toolpath(plan: Plan, prof: MachineProfile, detours: bool = True) -> Toolpath:
    """The operations of ``plan`` with overlapped 3-D travel (pure; the fit is already checked).

    Two passes: :func:`overlap_travels` walks the moves over the live column heights and
    collects, per travel, the candidate paths of
    :func:`~pnpcam.toolpath.overlap.travel_candidates`; :func:`travels_toolpath` times all
    candidates of all travels at once with the profile's planner model (each travel is one
    chain: it starts at rest after a vacuum switch and ends at rest at the next) and writes the
    fastest of each travel.
    """
    return travels_toolpath(plan, prof, overlap_travels(plan, prof, detours))


def overlap_travels(plan: Plan, prof: MachineProfile, detours: bool = True,
                    straight: list[Travel] | None = None, budget: Budget = NO_BUDGET) -> list[Travel]:
    """:func:`overlap_travels_beside` with nothing beside."""
    return overlap_travels_beside(plan, prof, _nothing, detours, straight, budget)[0]


def _nothing() -> None:
    return None


#: the part of the detour walk's work (its climbing travels) the second core gets when it also
#: computes what goes beside the walk: with the machine-time bound ``build`` puts beside it, the
#: forked child took 0.46 / 0.50 s for 45 % against 0.40 / 0.45 s here for 55 % (wall -> pyramid,
#: castle -> starfish), which 41 % evens out
BESIDE_SHARE = 0.41


def overlap_travels_beside(plan: Plan, prof: MachineProfile, beside: Callable[[], T], detours: bool = True,
                           straight: list[Travel] | None = None, budget: Budget = NO_BUDGET) -> tuple[list[Travel], T]:
    """Every travel of ``plan`` (two per move, in program order) with its candidate paths (pure).

    The straight taut paths of all travels are made at once (:func:`~pnpcam.toolpath.overlap.taut_paths`
    over the heights each travel sees, :class:`HeightLog`); then, with ``detours``, one walk over
    the live heights (a :class:`~pnpcam.toolpath.overlap.CornerMap`) picks each travel's
    detours and finds its grid route's corner path (:func:`~pnpcam.toolpath.overlap.plan_detours`),
    the grid routes are pulled taut in batches of :data:`PULL_EVERY` as it goes
    (:func:`~pnpcam.toolpath.overlap.pull_taut`) and judged over the heights of their moment,
    and all detours are made (in batches under a memory cap) at once; the same
    detours, in the same order, as :func:`~pnpcam.toolpath.overlap.detour_vias` travel by travel.
    ``straight``: this plan's travels made with ``detours=False`` before; their straight paths
    are reused (the same paths, not made again).  ``budget``: progress of the detour walk
    (``"detours: travels"``, every :data:`PULL_EVERY` travels; a large job's walk takes a while).

    The walk runs in two ranges of travels, the later one on a second core where there is one
    (:func:`~pnpcam.parallel.both`) together with ``beside`` (pure; computed in turn with the
    rest otherwise), whose result is returned with the travels.  The travels are the same either
    way (tested)."""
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
    if straight is not None:
        paths = [tr[3][0] for tr in straight]
    else:
        paths = taut_paths(prof, h0.shape, jobs, log.at)
    cands: list[list[list[Point]]] = [[q] for q in paths]
    if not detours:
        return [(*e, c) for e, c in zip(ends, cands, strict=True)], beside()
    walk = _DetourWalk(prof, h0, jobs, paths, log, changed, delta)
    cut = walk.split(0.5 if beside is _nothing else 1.0 - BESIDE_SHARE)
    def tail_and_beside() -> tuple[DetourPaths, T]:
        return walk.detours(cut, len(jobs), NO_BUDGET), beside()

    def head_half() -> DetourPaths:
        return walk.detours(0, cut, budget)

    halves: tuple[tuple[DetourPaths, T], DetourPaths] = both(tail_and_beside, head_half)
    (tail, other), head = halves
    budget.tick("detours: travels", len(jobs), len(jobs))
    for t, q in (*head, *tail):
        cands[t].append(q)
    return [(*e, c) for e, c in zip(ends, cands, strict=True)], other


@dataclass(frozen=True)
class _DetourWalk:
    """The detours of a plan's travels (:func:`overlap_travels`), for any range of them: the walk
    over the live heights starts from the heights the range's first travel sees, so two ranges
    are independent (:func:`~pnpcam.parallel.both` runs them on two cores) and together give the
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

    def detours(self, t0: int, t1: int, budget: Budget) -> list[tuple[int, list[Point]]]:
        """``(travel, path)`` of every detour of travels ``t0 .. t1 - 1``, in travel order: the
        L-shaped and midpoint detours that pass and the grid route pulled taut (:func:`plan_detours`,
        :func:`~pnpcam.toolpath.overlap.pull_taut` in batches of :data:`PULL_EVERY`), each the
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
                    d.route = None  # its table is dropped once the batch is pulled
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
        return [(job.key, q) for job, q in zip(more, taut_paths(prof, self.h0.shape, more, self.log.at), strict=True)]


#: grid routes pulled taut together during the detour walk (their blocked tables live until then)
PULL_EVERY = 2048


def _heights_under(prof: MachineProfile, log: HeightLog, shape: tuple[int, ...],
                   at: list[tuple[int, tuple[float, float]]]) -> list[int | None]:
    """Height (cells) of the column under each point ``(t, (x, y))`` as travel ``t`` sees it
    (:meth:`HeightLog.at`), None off the grid."""
    cols = [_column_of((xy[0], xy[1], 0.0), prof.grid_origin_mm, prof.part_mm) for _, xy in at]
    on = [k for k, (i, j) in enumerate(cols) if 0 <= i < shape[0] and 0 <= j < shape[1]]
    out: list[int | None] = [None] * len(at)
    if on:
        hs = log.at(np.asarray([at[k][0] for k in on], dtype=np.intp), np.asarray([cols[k][0] for k in on], dtype=np.intp),
                    np.asarray([cols[k][1] for k in on], dtype=np.intp))
        for k, v in zip(on, hs.tolist(), strict=True):
            out[k] = v
    return out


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
            start, _, contact, _ = travels[t]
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
    return _without_null_moves(tp)


def _fastest_candidates(travels: list[Travel],
                        prof: MachineProfile) -> list[list[Point]]:
    """Per travel the candidate path the planner model runs fastest (the first one on ties).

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
    for t, (origin, lifted, contact, cands) in enumerate(travels):
        if len(cands) == 1:
            continue
        for c, path in enumerate(cands):
            cand_of.append((t, c))
            pts = [origin, *([lifted] if lifted is not None else []), *path, contact]
            flat += itertools.chain.from_iterable(pts)
            n_pts.append(len(pts))
            lifts.append(lifted is not None)
    out = [cands[0] for *_, cands in travels]
    if not cand_of:
        return out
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
    tot = np.bincount(owner, weights=dur, minlength=len(cand_of))
    best: dict[int, tuple[float, int]] = {}
    for k, (t, c) in enumerate(cand_of):
        if t not in best or tot[k] < best[t][0] - 1e-9:
            best[t] = (float(tot[k]), c)
    for t, (_, c) in best.items():
        out[t] = travels[t][3][c]
    return out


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


def _without_null_moves(tp: Toolpath) -> Toolpath:
    """Drop motion ops that do not move (an x-then-y leg whose y is already right)."""
    pos = tp.resolved_positions((NAN, NAN, NAN))
    prev = np.vstack([np.full((1, 3), NAN), pos[:-1]])
    motion = (tp.kind == RAPID) | (tp.kind == FEED)
    same = (pos == prev) | (np.isnan(pos) & np.isnan(prev))  # an unknown axis stays unknown
    keep = ~(motion & np.all(same, axis=1))
    return Toolpath(tp.kind[keep], tp.xyz_mm[keep], tp.feed_mm_min[keep], tp.dwell_s[keep], tp.move[keep],
                    tp.picks, tp.places, tp.costs)
