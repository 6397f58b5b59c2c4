"""The dry-run verifier: simulate a program on the voxel world and report every violation.

Rules (all positions are the gripper tip = commanded point + tool offset, work mm):

* vacuum on: the tip must sit on the top face of a pickable part (nothing above it), within
  ``tool.pick_tolerance_mm``; the gripper then carries that part (a cube hanging below the tip).
* vacuum off while carrying: the part goes into the cell below the tip, which must be empty,
  with nothing above, on the floor or on a part; its bottom must be on that cell's floor.
* a vacuum off that is missing is reported where the part was lost: the first motion that
  leaves the cell a vertical descent lowered the carried part into (resting on its support,
  placeable) without a vacuum off, in that descent's move; a vacuum on where the last vacuum
  off set a part down, with no motion since, would pick it up again and is reported at its
  own line.
* the vacuum state is unknown at the start: motion before the program has set it (switched it
  off, or on over a part) is a violation, and so is a vacuum off or on that has nothing to act
  on once the state is known (off with nothing held, on while holding).
* a profile that homes at start (``motion.home_at_start``) must run every homing line of its
  dialect before the first motion (the firmware refuses moves before homing); homing during
  the job is a violation.
* every motion: neither the tip nor the carried part may pass through an occupied column
  anywhere along the straight 3-D segment (the exact sweep of :mod:`pnpcam.verify.sweep`; faces
  may touch within the tolerance), against the world as it is at that moment (all segments
  tested at once at the end, each against the heights of its moment:
  :mod:`pnpcam.verify.batch`); the tip stays inside the envelope.
* in every clearance mode (``fixed``, ``adaptive``, ``overlap``) the program keeps the profile's
  margins: while the tip moves sideways, every column the body's footprint grown by
  ``side_margin_mm`` meets stays ``clearance_margin_mm`` below the body, except the two
  columns a travel joins (:mod:`pnpcam.verify.batch`, checked for the whole program at the
  end and reported in program order).
* after a vacuum switch the head must dwell at least the profile's settle time before moving,
  and no single dwell may exceed 60 s (which catches dwell-unit mistakes).
* a dialect that needs a synchronisation line before a vacuum switch (Marlin ``M400``) must
  have it directly before.
* at the end nothing is carried and the world equals the destination plus final stock.
* a vacuum line repeated on the very next code line is a no-op (the streamer's guard lines).

**Rejection hazards** (:class:`Hazard`, for the streamer): a firmware that rejects a line
(GRBL ``error:N``) goes on with the lines behind it (grbl/grbl#817), so the run also records
every line whose rejection alone would make what follows unsafe, with the *guard* line that
undoes it: sent directly after the line, the guard is a no-op when the line ran and does the
line's work when it was rejected.  Hazards: a motion whose successor, run from the motion's
start, would sweep through a part (same exact sweep test, same world); the last motion (and
the dialect's sync lines) before a vacuum switch, which would switch at the wrong place or
while moving; every vacuum line; and every mode line (G21, G90 …).  Motion guards repeat
the motion word, the changed axes and the feed (absolute mode only: relative motion has no
guard).  A dwell's rejection only shortens a wait, so a dwell is not a hazard (the streamer
reports a rejected settle dwell as an uncertain grip).

Unknown codes: a code the firmware's default build does not accept is a violation; a code it
accepts but the simulator cannot follow (arcs, G92 …) is a violation too (the program cannot
be proven safe); mode codes with no motion (G17, G94, G40, G49, G61, G64, M84 …) pass.

:func:`trace_program` gives, without any world, the tip position and whether a part is held
after every line (the report's program view uses it, :mod:`pnpcam.report.model`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.physics import pick_problem, place_fault, place_problem
from pnpcam.program_text import WORD, code_text, strip_comment
from pnpcam.timing.chain import ChainTimer
from pnpcam.verify.batch import MarginMiss, Margins, SegmentLog
from pnpcam.verify.decode import signature
from pnpcam.verify.interp import CONFIRM, HOME, SKIP, VAC_OFF, VAC_ON, Interpreter, Point, Step
from pnpcam.verify.sweep import sweep_hit
from pnpcam.verify.world import GridGeometry, HeightWorld


@dataclass(frozen=True)
class Violation:
    line: int
    move: int | None
    reason: str

    def __str__(self) -> str:
        where = f"line {self.line}" + (f" (move {self.move})" if self.move else "")
        return f"{where}: {self.reason}"


@dataclass(frozen=True)
class Hazard:
    """A line whose rejection would leave the program unsafe (see the module doc).

    Attributes:
        line: 1-based line number in the program text.
        guard: the idempotent line that makes the rejection harmless when sent directly after
            it, or None when there is none (relative motion, a code with side effects).
    """

    line: int
    guard: str | None


@dataclass(frozen=True)
class Report:
    """Outcome of a dry run.

    Attributes:
        violations: every problem found, in program order.
        lines: lines read; picks, places: vacuum events that took a part / set one down.
        distance_mm: path length of all motion; est_time_s: motion time (the profile's
            firmware planner model, :mod:`pnpcam.timing.chain`) plus dwells.
        final_ok: the world at the end equals destination + final stock.
        hazards: lines whose rejection alone would be unsafe, in program order.
        tip_mm: with ``trace=True``, ``float64 (lines, 3)`` the tool tip after each line (work
            mm; NaN rows while an axis is unknown), else None.
    """

    violations: tuple[Violation, ...]
    lines: int
    picks: int
    places: int
    distance_mm: float
    est_time_s: float
    final_ok: bool
    hazards: tuple[Hazard, ...] = ()
    tip_mm: npt.NDArray[np.float64] | None = field(default=None, compare=False, repr=False)

    @property
    def ok(self) -> bool:
        return not self.violations


class Worlds(Protocol):
    """Start and goal worlds: a :class:`~pnpcam.plan.planner.Plan` or a
    :class:`~pnpcam.plan.scene.Scene` (rebuilt from the meshes) both qualify."""

    def world_initial(self) -> np.ndarray: ...

    def world_final(self) -> np.ndarray: ...


@dataclass(frozen=True)
class WorldPair:
    """:class:`Worlds` given as two occupancy grids (``bool (NX, NY, NZ)``, the scene's cells),
    e.g. the world after the moves done and the plan's final one (``pnpcam stream --resume``)."""

    initial: np.ndarray
    final: np.ndarray

    def world_initial(self) -> np.ndarray:
        return self.initial

    def world_final(self) -> np.ndarray:
        return self.final


class _Run:
    """The state of one dry run: the world, what is held, and the violations so far."""

    def __init__(self, prof: MachineProfile, world: HeightWorld, hazards: bool = False) -> None:
        self.prof = prof
        self.want_hazards = hazards
        self.world = world
        sync = prof.dialect.vacuum[prof.vacuum_method].sync_before
        self.sync = [signature(" ".join(w)) for w in sync]
        self.viol: list[Violation] = []
        self.move: int | None = None
        self.carrying: tuple[int, int, int] | None = None
        self.vacuum: bool | None = None  # None = unknown (the state the last job left)
        self.need_settle_s = 0.0
        self.homes_left = {code_text(h) for h in prof.dialect.home} if prof.home_at_start else set()
        self.home_reported = False
        self.started = False  # a move marker or a pick has been seen
        self.ended = False
        self.prev_sig: tuple[str, ...] = ()
        self.picks = self.places = 0
        self.dist_mm = 0.0
        self.timer = ChainTimer(prof)
        self.hazards: list[Hazard] = []
        # the last motion (line, start, code, absolute) with only non-motion, non-vacuum lines since
        self.last_motion: tuple[int, Point | None, Point | None, str, bool] | None = None
        self.syncs_since: list[tuple[int, str]] = []  # the dialect's sync lines since that motion
        # every motion is swept and held to the profile's margins (every clearance mode), at the
        # end against the heights of its moment (pnpcam.verify.batch)
        self.segments = SegmentLog(world.top.copy())
        # a part set down at this tip position on this line, while no motion has followed: a
        # vacuum on there would pick it up again
        self.just_placed: tuple[Point, int] | None = None
        # while carrying: the tip position where the last motion left the carried part resting
        # on its support, on a cell it could be placed into (and that line, that cell)
        self.rest: tuple[Point, int, tuple[int, int, int], int | None] | None = None
        self.pick_line = 0
        self.line_no = 0

    def bad(self, n: int, msg: str) -> None:
        self.viol.append(Violation(n, self.move, msg))

    def world_change(self, cell: tuple[int, int, int], apply: Callable[[tuple[int, int, int]], None]) -> None:
        """Take or put ``cell`` (``apply``) and log how its column's height changed: by more than
        one when the column has a gap below the part taken, or the part lands above one."""
        i, j = cell[0], cell[1]
        before = int(self.world.top[i, j])
        apply(cell)
        self.segments.change((i, j), int(self.world.top[i, j]) - before)

    def vacuum_switch(self, n: int, on: bool, tip: Point | None) -> None:
        if self.sync and self.prev_sig not in self.sync:
            self.bad(n, f"vacuum switched without {' '.join(self.sync[0])} first: it would switch while the head still moves")
        self.timer.sync()
        w = self.world
        if on:
            if self.carrying is not None:
                self.bad(n, "vacuum on while already carrying a part")
            elif tip is None:
                self.bad(n, "vacuum on before the head position is known")
            else:
                cell, why = _pick_cell(w, tip)
                jp = self.just_placed
                if jp is not None and jp[0] == tip and not why:
                    self.bad(n, f"vacuum on where line {jp[1]} set a part down, with no motion since: it picks that "
                                "part up again (a vacuum on out of its place: it belongs at the next pick)")
                if why:
                    self.bad(n, why)
                else:
                    assert cell is not None
                    self.carrying = cell
                    self.pick_line = n
                    self.world_change(cell, w.take)
                    self.picks += 1
                    self.started = True
                    self.need_settle_s = self.prof.settle_on_s
        elif self.carrying is not None:
            if tip is None:
                self.bad(n, "vacuum off before the head position is known")
            else:
                cell, why = _place_cell(w, tip)
                if why:
                    self.bad(n, why)
                if cell is not None:
                    self.world_change(cell, w.put)
                    self.places += 1
                    self.just_placed = (tip, n)
            self.carrying = None
            self.rest = None
            self.need_settle_s = self.prof.settle_off_s
        else:
            if self.vacuum is False:
                self.bad(n, "vacuum off with nothing held: no part to set down (a vacuum on is missing before it)")
            self.need_settle_s = self.prof.settle_off_s if self.vacuum else 0.0
        self.vacuum = on

    def motion(self, n: int, st: Step) -> None:
        prof = self.prof
        if self.homes_left and not self.home_reported:
            self.home_reported = True
            self.bad(n, f"moves before homing ({', '.join(sorted(self.homes_left))} not run): the profile homes at start "
                        f"(motion.home_at_start) and {prof.dialect.firmware} refuses moves before homing")
        if self.vacuum is None:
            self.vacuum = False  # reported once; from here on, assumed off
            self.bad(n, "moves before the vacuum state is set: it may still be on from an earlier job "
                        f"(switch it off first: {' '.join(prof.vacuum_lines(False)[-1:])})")
        if self.need_settle_s > 1e-9:
            self.bad(n, f"moves {self.need_settle_s:.3g} s too early after the vacuum switch (settle dwell missing or too short)")
            self.need_settle_s = 0.0
        a, b = st.start, st.end
        if b is not None:
            (ex0, ex1), (ey0, ey1), (ez0, ez1) = prof.envelope_mm
            bx, by, bz = b
            if not (ex0 - 1e-6 <= bx <= ex1 + 1e-6 and ey0 - 1e-6 <= by <= ey1 + 1e-6 and ez0 - 1e-6 <= bz <= ez1 + 1e-6):
                self.bad(n, f"head leaves the envelope at X{bx:g} Y{by:g} Z{bz:g}")
        if a is None or b is None:
            self.timer.sync()
            self.just_placed = self.rest = None
            return
        if a != b:
            self.just_placed = None
        w = self.world
        if self.carrying is not None:
            r = self.rest
            if r is not None and a == r[0] and a != b:
                self.viol.append(Violation(n, r[3], (
                    f"the head leaves cell {list(r[2])} still holding the part picked at line {self.pick_line}: "
                    f"line {r[1]} lowered it into that cell, but no vacuum off "
                    f"({' '.join(prof.vacuum_lines(False)[-1:])}) follows to release it")))
            if a != b:  # a part comes to rest on a vertical descent, not above every column
                self.rest = (self._resting(b) if a[0] == b[0] and a[1] == b[1] and b[2] < a[2]
                             and b[2] - prof.part_mm <= w.top_max_mm + w.geom.tol_mm else None)
        self.dist_mm += self.timer.add(a, b, st.feed_mm_min)
        low = min(a[2], b[2]) - (prof.part_mm if self.carrying else 0.0)  # the body's lowest point
        self.segments.motion(n, self.move, a, b, self.carrying is not None, low < w.top_max_mm - w.geom.tol_mm,
                             low < w.top_max_mm + prof.clearance_margin_mm)

    def _resting(self, tip: Point) -> tuple[Point, int, tuple[int, int, int], int | None] | None:
        """``(tip, line, cell, move)`` when the part carried at ``tip`` sits in a cell it could be
        placed into (on the floor or on a part, nothing above), else None."""
        c, _ = _cell_under_tip(self.world, tip, "")
        if c is None or place_problem(self.world.occ, c):
            return None
        return tip, self.line_no, c, self.move

    def line(self, n: int, st: Step, tip: Point | None, code: str = "", absolute: bool = True) -> None:
        """Apply line ``n`` (its :class:`Step`, the tip before it, its code text, whether the
        firmware is in absolute mode)."""
        self.line_no = n
        if st.marker is not None:
            self.move = st.marker
            self.started = True
        if st.kind == SKIP:
            return
        if st.kind == CONFIRM:
            if self.carrying is None:
                self.bad(n, "waits for the vacuum sensor while no part is held")
            return
        if st.kind == HOME:
            self.timer.sync()
            if self.started or self.carrying is not None:
                self.bad(n, "homing during the job: the head would leave the plan's path")
            self.homes_left.discard(st.sig[0])
            self.last_motion, self.syncs_since = None, []
            self.just_placed = self.rest = None
            return
        if self.ended:
            self.bad(n, "code after the program end")
            return
        for e in st.errors:
            self.bad(n, e)
        if st.kind in (VAC_ON, VAC_OFF):
            if st.sig == self.prev_sig:
                return  # the same switch again: a no-op (a guard line)
            if self.want_hazards:
                self.hazards_before_vacuum(n, code)
            self.vacuum_switch(n, st.kind == VAC_ON, tip)
            self.prev_sig = st.sig
            return
        self.prev_sig = st.sig
        if st.dwell_s is not None:
            self.timer.dwell(st.dwell_s)
            self.need_settle_s = max(0.0, self.need_settle_s - st.dwell_s)
        if st.ends:
            self.timer.sync()
            self.ended = True
        if st.moved:
            if self.want_hazards:
                self.hazard_of_skip(st)
            self.motion(n, st)
            self.last_motion, self.syncs_since = (n, st.start, st.end, code, absolute), []
        elif st.sig in self.sync:
            self.syncs_since.append((n, code))
        elif st.dwell_s is None and not st.ends and code and self.want_hazards:
            self.hazards.append(Hazard(n, code))  # a mode line: sent twice it is the same

    # -- rejection hazards (module doc) --------------------------------------------------
    def hazard_of_skip(self, st: Step) -> None:
        """The last motion is a hazard when this motion, run from its start, would hit."""
        lm = self.last_motion
        if lm is None:
            return
        n, start, end, code, absolute = lm
        if start is not None and end is not None and start == end:
            return  # a zero-length motion: its rejection changes nothing
        w = self.world
        if start is not None and st.end is not None:
            below = self.prof.part_mm if self.carrying is not None else 0.0
            if min(start[2], st.end[2]) - below >= w.top_max_mm - w.geom.tol_mm:
                return  # above everything, whatever the path
            if sweep_hit(w.top, w.geom, start, st.end, self.carrying is not None) is None:
                return
        self.hazards.append(Hazard(n, _motion_guard(code, start, end, absolute)))

    def hazards_before_vacuum(self, n: int, code: str) -> None:
        """The motion and sync lines that place and time a vacuum switch, and the switch."""
        lm = self.last_motion
        if lm is not None and not (lm[1] is not None and lm[1] == lm[2]):
            self.hazards.append(Hazard(lm[0], _motion_guard(lm[3], lm[1], lm[2], lm[4])))
        self.hazards.extend(Hazard(k, c) for k, c in self.syncs_since)
        self.hazards.append(Hazard(n, code))
        self.last_motion, self.syncs_since = None, []


_WORD = WORD


def _motion_guard(code: str, start: Point | None, end: Point | None, absolute: bool) -> str | None:
    """``G1 Z50 F600`` for ``G1 X10 Y20 Z50 F600`` from ``X10 Y20 Z54``: the motion word, the
    axes that change and the feed; None when the line is not a plain absolute G0/G1."""
    if not absolute:
        return None
    words = _WORD.findall(code.upper())
    out: list[str] = []
    for letter, value in words:
        if letter == "G" and float(value) in (0.0, 1.0):
            out.append(f"G{value}")
        elif letter in "XYZ":
            a = "XYZ".index(letter)
            if start is None or end is None or start[a] != end[a]:
                out.append(f"{letter}{value}")
        elif letter == "F":
            out.append(f"F{value}")
        else:
            return None  # another code on the line: not known to be idempotent
    if not out or not out[0].startswith("G"):
        return None
    return " ".join(out)


def verify_program(text: str, prof: MachineProfile, plan: Worlds, hazards: bool = False,
                   trace: bool = False, joined_from: tuple[int, int] | None = None) -> Report:
    """Dry-run ``text`` on ``prof`` from ``plan``'s initial world to its final world (pure);
    with ``hazards`` also list the rejection hazards (for the streamer's guards: about as much
    work again as the dry run); with ``trace`` keep the tip after every line (``Report.tip_mm``,
    what :func:`trace_program` gives where every axis is known, at no second pass).
    ``joined_from``: the column ``(i, j)`` the program's first travel leaves (a program resumed
    at a move boundary: the previous move's place cell), one of the two columns that travel
    joins, as when the whole program runs."""
    geom = GridGeometry(prof.part_mm, prof.grid_origin_mm, prof.pick_tolerance_mm, prof.tool_footprint_mm / 2)
    run = _Run(prof, HeightWorld(plan.world_initial(), geom), hazards)
    if joined_from is not None:
        run.segments.change(joined_from, 0)  # no height change: only where the first travel starts
    interp = Interpreter(prof)
    lines = text.splitlines()
    tips: list[Point | None] = []
    for n, raw in enumerate(lines, start=1):
        tip = interp.tip()
        absolute = interp.absolute
        run.line(n, interp.step(raw, n), tip, strip_comment(raw) if hazards else "", absolute)  # code text: hazards only
        if trace:
            tips.append(interp.tip())
    run.timer.sync()
    for hit in run.segments.hits(geom):
        what = "carried part" if hit.carrying else "gripper"
        run.viol.append(Violation(hit.line, hit.move, f"{what} sweeps through occupied cell {list(hit.cell)}"))
    spec = Margins(prof.side_margin_mm, prof.clearance_margin_mm, prof.clearance_mm)
    run.viol.extend(Violation(m.line, m.move, _margin_reason(m, spec)) for m in run.segments.misses(geom, spec))
    run.viol.sort(key=lambda v: v.line)  # stable: program order, each line's own order kept
    if run.carrying is not None:
        run.bad(len(lines), "program ends while carrying a part")
    occ = run.world.occ
    goal = plan.world_final()
    final = bool(np.array_equal(occ, goal))
    if not final:
        diff = np.argwhere(occ != goal)
        c0 = [int(x) for x in diff[0]]
        state = "filled" if occ[tuple(c0)] else "empty"
        run.bad(len(lines), f"the final world differs from the destination at {len(diff)} cells (e.g. {c0} is {state})")
    tip_mm = None
    if trace:
        tip_mm = np.full((len(lines), 3), np.nan)
        known = [i for i, t in enumerate(tips) if t is not None]
        if known:
            tip_mm[known] = [tips[i] for i in known]
    return Report(tuple(run.viol), len(lines), run.picks, run.places, run.dist_mm, run.timer.total_s, final,
                  tuple(run.hazards), tip_mm)


def _margin_reason(m: MarginMiss, spec: Margins) -> str:
    what = "carried part" if m.carrying else "gripper"
    where = (f"passes {m.gap_mm:.2f} mm above column {list(m.column)} ({m.height} parts high)" if m.gap_mm >= 0
             else f"passes beside column {list(m.column)} ({m.height} parts high), {-m.gap_mm:.2f} mm below its top,")
    return (f"{what} {where} within motion.side_margin_mm = {spec.side_mm:g} mm of its footprint, where the "
            f"profile keeps motion.clearance_margin_mm = {spec.clear_mm:g} mm (raise this motion, or rebuild the program)")


def trace_program(text: str, prof: MachineProfile) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Per line, the tip position after it and whether a part is held after it (pure).

    No world is needed: a part is held from a vacuum-on line until the next vacuum-off line.

    Returns:
        ``pos_mm``: ``float64 (n_lines, 3)`` work-coordinate tip position after each line, NaN on
        an axis that is not known there (before it is first commanded, after homing);
        ``held``: ``bool (n_lines,)``, True after a vacuum-on line until a vacuum-off line.
    """
    interp = Interpreter(prof)
    lines = text.splitlines()
    pos = np.full((len(lines), 3), np.nan)
    held = np.zeros(len(lines), dtype=bool)
    h = False
    off = prof.tool_offset_mm
    for n, raw in enumerate(lines, start=1):
        st = interp.step(raw, n)
        if st.kind == VAC_ON:
            h = True
        elif st.kind == VAC_OFF:
            h = False
        held[n - 1] = h
        for a in range(3):
            v = interp.pos[a]
            if v is not None:
                pos[n - 1, a] = v + off[a]
    return pos, held


def _cell_at(world: HeightWorld, x: float, y: float) -> tuple[int, int] | None:
    """Column whose centre is within the tolerance of (x, y), or None."""
    g = world.geom
    fi = (x - g.origin_mm[0]) / g.part_mm - 0.5
    fj = (y - g.origin_mm[1]) / g.part_mm - 0.5
    i, j = round(fi), round(fj)
    if abs(fi - i) * g.part_mm > g.tol_mm or abs(fj - j) * g.part_mm > g.tol_mm:
        return None
    if not (0 <= i < world.nx and 0 <= j < world.ny):
        return None
    return int(i), int(j)


def _cell_under_tip(world: HeightWorld, tip: Point, what: str) -> tuple[tuple[int, int, int] | None, str]:
    """The cell whose top face the tip touches (within the tolerance), or None and why not."""
    col = _cell_at(world, tip[0], tip[1])
    if col is None:
        return None, f"{what} at X{tip[0]:g} Y{tip[1]:g}: not over the centre of a grid cell"
    g = world.geom
    fk = (tip[2] - g.origin_mm[2]) / g.part_mm - 1.0
    k = round(fk)
    if abs(fk - k) * g.part_mm > g.tol_mm or not (0 <= k < world.nz):
        return None, f"{what} at Z{tip[2]:g}: the tip is not on a cell's top face"
    return (col[0], col[1], int(k)), ""


def _pick_cell(world: HeightWorld, tip: Point) -> tuple[tuple[int, int, int] | None, str]:
    c, why = _cell_under_tip(world, tip, "vacuum on")
    if c is None:
        return None, why
    why = pick_problem(world.occ, c) or ""
    return (None, f"vacuum on over cell {list(c)}: {why}") if why else (c, "")


def _place_cell(world: HeightWorld, tip: Point) -> tuple[tuple[int, int, int] | None, str]:
    """The cell the carried part is released into; on air it is still returned (it lands there)."""
    c, why = _cell_under_tip(world, tip, "vacuum off")
    if c is None:
        return None, why + " (the part would drop)"
    fault = place_fault(world.occ, c)
    if fault is None:
        return c, ""
    return (c if fault.lands else None), f"vacuum off into cell {list(c)}: {fault.why}"
