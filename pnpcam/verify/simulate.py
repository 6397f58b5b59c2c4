"""The dry-run interpreter: simulate a program on the voxel world and report every violation.

Rules (all positions are the gripper tip = commanded point + tool offset, work mm):

* vacuum on: the tip must sit on the top face of a pickable part (nothing above it), within
  ``tool.pick_tolerance_mm``; the gripper then carries that part (a cube hanging below the tip).
* vacuum off while carrying: the part goes into the cell below the tip, which must be empty,
  with nothing above, on the floor or on a part; its bottom must be on that cell's floor.
* every motion: neither the tip nor the carried part may pass through an occupied cell
  anywhere along the straight segment (faces may touch within the tolerance), checked against
  the world as it is at that moment; the tip stays inside the envelope.
* after a vacuum switch the head must dwell at least the profile's settle time before moving,
  and no single dwell may exceed 60 s (which catches dwell-unit mistakes).
* a dialect that needs a synchronisation line before a vacuum switch (Marlin ``M400``) must
  have it directly before.
* at the end nothing is carried and the world equals the destination plus final stock.

Unknown codes: a code the firmware's default build does not accept is a violation; a code it
accepts but the simulator cannot follow (arcs, homing, G92 …) is a violation too (the program
cannot be proven safe); mode codes with no motion (G17, G94, G40, G49, G61, G64, M84 …) pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pnpcam.errors import VerifyError
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.physics import pick_problem, place_problem
from pnpcam.plan.planner import Plan
from pnpcam.timing.ruckig_timing import segment_duration_s
from pnpcam.verify.parser import Line, parse_line

MAX_DWELL_S = 60.0
_HARMLESS = {"G17", "G40", "G49", "G61", "G64", "G94", "G80", "M84", "M18", "M17", "M114", "M220", "M204"}


@dataclass(frozen=True)
class Violation:
    line: int
    move: int | None
    reason: str

    def __str__(self) -> str:
        where = f"line {self.line}" + (f" (move {self.move})" if self.move else "")
        return f"{where}: {self.reason}"


@dataclass(frozen=True)
class Report:
    """Outcome of a dry run.

    Attributes:
        violations: every problem found, in program order.
        lines: lines read; picks, places: vacuum events that took a part / set one down.
        distance_mm: path length of all motion; est_time_s: jerk-limited time plus dwells.
        final_ok: the world at the end equals destination + final stock.
    """

    violations: tuple[Violation, ...]
    lines: int
    picks: int
    places: int
    distance_mm: float
    est_time_s: float
    final_ok: bool

    @property
    def ok(self) -> bool:
        return not self.violations


def _code(letter: str, v: float) -> str:
    return f"{letter}{int(v)}" if v == int(v) else f"{letter}{v:g}"


def _signature(line: str) -> tuple[str, ...]:
    return _signature_of(parse_line(line, 0))


class _World:
    """Occupancy plus a per-column top (1 + highest occupied), work-mm mapping."""

    def __init__(self, occ: np.ndarray, prof: MachineProfile) -> None:
        self.occ = occ.copy()
        nz = occ.shape[2]
        any_ = occ.any(axis=2)
        top = nz - np.argmax(occ[:, :, ::-1], axis=2)
        self.top = np.where(any_, top, 0).astype(np.int64)
        self.p = prof.part_mm
        self.o = prof.grid_origin_mm
        self.nx, self.ny, self.nz = occ.shape

    def refresh(self, i: int, j: int) -> None:
        col = self.occ[i, j]
        self.top[i, j] = (len(col) - int(np.argmax(col[::-1]))) if col.any() else 0

    def col_top_mm(self, i: int, j: int) -> float:
        return self.o[2] + self.top[i, j] * self.p


def verify_program(text: str, prof: MachineProfile, plan: Plan) -> Report:
    """Dry-run ``text`` on ``prof`` starting from ``plan``'s initial world (pure)."""
    d = prof.dialect
    accepted = {a.upper() for a in d.accepted}
    on_lines = prof.vacuum_lines(True)
    off_lines = prof.vacuum_lines(False)
    sync = [_signature(x) for x in (" ".join(w) for w in d.vacuum[prof.vacuum_method].sync_before)]
    on_sig = _signature(on_lines[-1])
    off_sig = _signature(off_lines[-1])
    world = _World(plan.world_initial(), prof)
    p = prof.part_mm
    tol = prof.pick_tolerance_mm
    _ox, _oy, _oz = prof.grid_origin_mm
    off = prof.tool_offset_mm
    (ex0, ex1), (ey0, ey1), (ez0, ez1) = prof.envelope_mm
    dwell_scale = 0.001 if d.dwell_units == "ms" else 1.0
    viol: list[Violation] = []
    pos: list[float | None] = [None, None, None]  # commanded, work mm; None = unknown
    absolute = True
    scale = 1.0
    feed = 0.0
    carrying: tuple[int, int, int] | None = None
    need_settle = 0.0  # seconds of dwell still required before the next motion
    move_no: int | None = None
    picks = places = 0
    dist = 0.0
    t_est = 0.0
    dur_cache: dict[tuple[float, float, float, float], float] = {}
    prev_sig: tuple[str, ...] = ()
    ended = False
    lines = text.splitlines()

    def bad(n: int, msg: str) -> None:
        viol.append(Violation(n, move_no, msg))

    for n, raw in enumerate(lines, start=1):
        try:
            ln = parse_line(raw, n)
        except VerifyError as exc:
            bad(n, str(exc).split(": ", 1)[1])
            continue
        mk = ln.move_marker()
        if mk is not None:
            move_no = mk
        if not ln.text:
            continue
        if ended:
            bad(n, "code after the program end")
            continue
        sig = _signature_of(ln)
        is_on, is_off = sig == on_sig, sig == off_sig
        if is_on or is_off:
            if sync and prev_sig not in sync:
                bad(n, f"vacuum switched without {' '.join(sync[0])} first: it would switch while the head still moves")
            tip = _tip(pos, off)
            if is_on:
                if carrying is not None:
                    bad(n, "vacuum on while already carrying a part")
                elif tip is None:
                    bad(n, "vacuum on before the head position is known")
                else:
                    cell, why = _pick_cell(world, tip, tol)
                    if why:
                        bad(n, why)
                    else:
                        assert cell is not None
                        carrying = cell
                        world.occ[cell] = False
                        world.refresh(cell[0], cell[1])
                        picks += 1
                        need_settle = prof.settle_on_s
            else:
                if carrying is not None:
                    if tip is None:
                        bad(n, "vacuum off before the head position is known")
                    else:
                        cell, why = _place_cell(world, tip, tol)
                        if why:
                            bad(n, why)
                        if cell is not None:
                            world.occ[cell] = True
                            world.refresh(cell[0], cell[1])
                            places += 1
                    carrying = None
                    need_settle = prof.settle_off_s
            prev_sig = sig
            continue
        prev_sig = sig
        if ln.extended:
            if ln.extended.split()[0] in accepted:
                continue
            bad(n, f"unknown command {ln.extended.split()[0]!r} for {d.firmware}")
            continue
        codes = [_code(a, v) for a, v in ln.words if a in "GM"]
        params = {a: v for a, v in ln.words if a not in "GMN"}
        motion: str | None = None
        for c in codes:
            if c not in accepted:
                bad(n, f"{c} is not accepted by {d.firmware}'s default build")
            elif c in ("G0", "G1"):
                motion = c
            elif c == "G90":
                absolute = True
            elif c == "G91":
                absolute = False
            elif c == "G21":
                scale = 1.0
            elif c == "G20":
                scale = 25.4
            elif c == "G4":
                dword = d.dwell_word
                dur = params.get(dword)
                if dur is None:
                    bad(n, f"G4 without {dword} word")
                    continue
                secs = dur * dwell_scale
                if secs > MAX_DWELL_S:
                    bad(n, f"dwell of {secs:g} s is implausible — {d.dwell_word} is in {d.dwell_units} for {d.firmware}")
                need_settle = max(0.0, need_settle - secs)
                t_est += secs
                params = {}
            elif c in ("M2", "M30"):
                ended = True
            elif c in ("G10", "G54", "M400", *_HARMLESS) or c in {x.split()[0] for x in d.preamble}:
                params = {} if c in ("G10",) else params
            elif c in ("M3", "M5", "M8", "M9", "M106", "M107", "M42", "M62", "M63", "M64", "M65", "M7"):
                bad(n, f"{ln.text!r} switches an output that is not this machine's vacuum ({' '.join(on_sig)})")
            else:
                bad(n, f"{c} is accepted by {d.firmware} but cannot be simulated; pnpcam cannot prove it safe")
        if "F" in params:
            feed = params["F"] * scale
        axes = [params.get(a) for a in "XYZ"]
        if any(a is not None for a in axes) and motion is None and not codes:
            motion = "G1"  # modal motion continues (G0/G1 are modal)
        if motion is None or all(a is None for a in axes):
            continue
        new = list(pos)
        for a, v in enumerate(axes):
            if v is None:
                continue
            v *= scale
            if absolute:
                new[a] = v
            elif pos[a] is None:
                bad(n, "relative move before the position is known")
                new[a] = None
            else:
                new[a] = float(pos[a]) + v  # type: ignore[arg-type]
        if need_settle > 1e-9:
            bad(n, f"moves {need_settle:.3g} s too early after the vacuum switch (settle dwell missing or too short)")
            need_settle = 0.0
        a_tip, b_tip = _tip(pos, off), _tip(new, off)
        if b_tip is not None:
            bx, by, bz = b_tip
            if not (ex0 - 1e-6 <= bx <= ex1 + 1e-6 and ey0 - 1e-6 <= by <= ey1 + 1e-6 and ez0 - 1e-6 <= bz <= ez1 + 1e-6):
                bad(n, f"head leaves the envelope at X{bx:g} Y{by:g} Z{bz:g}")
        if a_tip is not None and b_tip is not None:
            seg = (b_tip[0] - a_tip[0], b_tip[1] - a_tip[1], b_tip[2] - a_tip[2])
            length = math.sqrt(seg[0] ** 2 + seg[1] ** 2 + seg[2] ** 2)
            dist += length
            fkey = feed if motion == "G1" else 0.0
            key = (round(abs(seg[0]), 3), round(abs(seg[1]), 3), round(abs(seg[2]), 3), fkey)
            if key not in dur_cache:
                dur_cache[key] = segment_duration_s(key[:3], prof.limits, fkey)
            t_est += dur_cache[key]
            hit = _sweep_hit(world, a_tip, b_tip, carrying is not None, p, tol)
            if hit is not None:
                what = "carried part" if carrying is not None else "gripper"
                bad(n, f"{what} sweeps through occupied cell {list(hit)}")
        pos = new
    if carrying is not None:
        bad(len(lines), "program ends while carrying a part")
    final = np.array_equal(world.occ, plan.world_final())
    if not final:
        diff = np.argwhere(world.occ != plan.world_final())
        c0 = [int(x) for x in diff[0]]
        state = "filled" if world.occ[tuple(c0)] else "empty"
        bad(len(lines), f"the final world differs from the destination at {len(diff)} cells (e.g. {c0} is {state})")
    return Report(tuple(viol), len(lines), picks, places, dist, t_est, final)


def _signature_of(ln: Line) -> tuple[str, ...]:
    if ln.extended:
        return (ln.extended,)
    return tuple(_code(a, b) if a in "GM" else f"{a}{b:g}" for a, b in ln.words)


def _tip(pos: list[float | None], off: tuple[float, float, float]) -> tuple[float, float, float] | None:
    if pos[0] is None or pos[1] is None or pos[2] is None:
        return None
    return (pos[0] + off[0], pos[1] + off[1], pos[2] + off[2])


def _cell_at(world: _World, x: float, y: float, tol: float) -> tuple[int, int] | None:
    """Column whose centre is within ``tol`` of (x, y), or None."""
    fi = (x - world.o[0]) / world.p - 0.5
    fj = (y - world.o[1]) / world.p - 0.5
    i, j = round(fi), round(fj)
    if abs(fi - i) * world.p > tol or abs(fj - j) * world.p > tol:
        return None
    if not (0 <= i < world.nx and 0 <= j < world.ny):
        return None
    return int(i), int(j)


def _cell_under_tip(world: _World, tip: tuple[float, float, float], tol: float,
                    what: str) -> tuple[tuple[int, int, int] | None, str]:
    """The cell whose top face the tip touches (within ``tol``), or None and why not."""
    col = _cell_at(world, tip[0], tip[1], tol)
    if col is None:
        return None, f"{what} at X{tip[0]:g} Y{tip[1]:g}: not over the centre of a grid cell"
    fk = (tip[2] - world.o[2]) / world.p - 1.0
    k = round(fk)
    if abs(fk - k) * world.p > tol or not (0 <= k < world.nz):
        return None, f"{what} at Z{tip[2]:g}: the tip is not on a cell's top face"
    return (col[0], col[1], int(k)), ""


def _pick_cell(world: _World, tip: tuple[float, float, float], tol: float) -> tuple[tuple[int, int, int] | None, str]:
    c, why = _cell_under_tip(world, tip, tol, "vacuum on")
    if c is None:
        return None, why
    why = pick_problem(world.occ, c) or ""
    return (None, f"vacuum on over cell {list(c)}: {why}") if why else (c, "")


def _place_cell(world: _World, tip: tuple[float, float, float], tol: float) -> tuple[tuple[int, int, int] | None, str]:
    """The cell the carried part is released into; on air it is still returned (it lands there)."""
    c, why = _cell_under_tip(world, tip, tol, "vacuum off")
    if c is None:
        return None, why + " (the part would drop)"
    why = place_problem(world.occ, c) or ""
    if not why:
        return c, ""
    return (c if "onto air" in why else None), f"vacuum off into cell {list(c)}: {why}"


def _sweep_hit(world: _World, a: tuple[float, float, float], b: tuple[float, float, float],
               carrying: bool, p: float, tol: float) -> tuple[int, int, int] | None:
    """First occupied cell the swept tip (or tip + carried cube) passes through, or None."""
    below = p if carrying else 0.0
    zlow = min(a[2], b[2]) - below  # lowest point of the swept volume
    gmax = world.o[2] + int(world.top.max(initial=0)) * world.p
    if zlow >= gmax - tol:
        return None
    half = (p / 2 - tol) if carrying else 0.0
    # candidate columns: the xy footprint of the sweep, each tested exactly (2-D slab test)
    o, pp = world.o, world.p
    x_lo, x_hi = min(a[0], b[0]) - half, max(a[0], b[0]) + half
    y_lo, y_hi = min(a[1], b[1]) - half, max(a[1], b[1]) + half
    i0 = max(0, math.floor((x_lo - o[0]) / pp))
    i1 = min(world.nx - 1, math.floor((x_hi - o[0]) / pp - 1e-12))
    j0 = max(0, math.floor((y_lo - o[1]) / pp))
    j1 = min(world.ny - 1, math.floor((y_hi - o[1]) / pp - 1e-12))
    if i1 < i0 or j1 < j0:
        return None
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            h = int(world.top[i, j])
            if h == 0:
                continue
            top_mm = o[2] + h * pp
            # the part of the segment whose footprint overlaps this column (shrunk by tol)
            cx0, cx1 = o[0] + i * pp + tol - half, o[0] + (i + 1) * pp - tol + half
            cy0, cy1 = o[1] + j * pp + tol - half, o[1] + (j + 1) * pp - tol + half
            t0, t1 = 0.0, 1.0
            for s, e, lo, hi in ((a[0], b[0], cx0, cx1), (a[1], b[1], cy0, cy1)):
                dd = e - s
                if abs(dd) < 1e-12:
                    if not (lo < s < hi):
                        t0, t1 = 1.0, 0.0
                        break
                else:
                    ta, tb = (lo - s) / dd, (hi - s) / dd
                    t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
            if t0 > t1:
                continue
            z_at = min(a[2] + t0 * (b[2] - a[2]), a[2] + t1 * (b[2] - a[2])) - below
            if z_at < top_mm - tol:
                return (i, j, h - 1)  # the column's top part is the first one entered
    return None
