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
import re
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pnpcam.errors import VerifyError
from pnpcam.machine.profile import MachineProfile
from pnpcam.plan.physics import pick_problem, place_problem
from pnpcam.program_text import code_text
from pnpcam.timing.ruckig_timing import segment_duration_s
from pnpcam.verify.decode import HARMLESS, Ctx, Decoded, decode, signature
from pnpcam.verify.parser import parse_line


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
        self.top_max = int(self.top.max(initial=0))

    def set(self, cell: tuple[int, int, int], filled: bool) -> None:
        self.occ[cell] = filled
        self.refresh(cell[0], cell[1])

    def refresh(self, i: int, j: int) -> None:
        col = self.occ[i, j]
        self.top[i, j] = (len(col) - int(np.argmax(col[::-1]))) if col.any() else 0
        self.top_max = int(self.top.max(initial=0))


class Worlds(Protocol):
    """Start and goal worlds: a :class:`~pnpcam.plan.planner.Plan` or a
    :class:`~pnpcam.plan.scene.Scene` (rebuilt from the meshes) both qualify."""

    def world_initial(self) -> np.ndarray: ...

    def world_final(self) -> np.ndarray: ...


def verify_program(text: str, prof: MachineProfile, plan: Worlds) -> Report:
    """Dry-run ``text`` on ``prof`` from ``plan``'s initial world to its final world (pure)."""
    d = prof.dialect
    sync = [signature(" ".join(w)) for w in d.vacuum[prof.vacuum_method].sync_before]
    on_sig = signature(prof.vacuum_lines(True)[-1])
    cx = Ctx(
        accepted=frozenset(a.upper() for a in d.accepted),
        harmless=frozenset({"G54", "M400", *HARMLESS, *(x.split()[0] for x in d.preamble)}),
        on_sig=on_sig,
        off_sig=signature(prof.vacuum_lines(False)[-1]),
        firmware=d.firmware,
        dwell_word=d.dwell_word,
        dwell_units=d.dwell_units,
        dwell_scale=0.001 if d.dwell_units == "ms" else 1.0,
        one_command_per_line=d.one_command_per_line,
    )
    world = _World(plan.world_initial(), prof)
    p = prof.part_mm
    tol = prof.pick_tolerance_mm
    off = prof.tool_offset_mm
    (ex0, ex1), (ey0, ey1), (ez0, ez1) = prof.envelope_mm
    viol: list[Violation] = []
    pos: list[float | None] = [None, None, None]  # commanded, work mm; None = unknown
    cur_tip: tuple[float, float, float] | None = None  # tip position once all axes are known
    absolute = True
    scale = 1.0
    feed = 0.0
    motion_mode = "G0"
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

    decoded: dict[str, Decoded] = {}  # lines repeat a lot (same columns, same codes)
    home_lines = frozenset(code_text(h) for h in d.home) if prof.home_at_start else frozenset()
    waits = sorted({code_text(c) for c in prof.confirm_lines()} - {""})
    confirm = re.compile("|".join(re.escape(t).replace(re.escape("$MOVE"), r"\d+") for t in waits)) if waits else None
    literal = bool(home_lines) or confirm is not None  # only these profiles need each line's code text
    for n, raw in enumerate(lines, start=1):
        ct = code_text(raw) if literal else ""
        if confirm is not None and confirm.fullmatch(ct):
            # waiting for the vacuum sensor: no motion, no output; right after a vacuum on
            if carrying is None:
                bad(n, "waits for the vacuum sensor while no part is held")
            continue
        if ct in home_lines:
            # homing: the head goes to the machine's reference, wherever that is in work mm
            if move_no is not None or picks or carrying is not None:
                bad(n, "homing during the job: the head would leave the plan's path")
            pos = [None, None, None]
            cur_tip = None
            continue
        dec = decoded.get(raw)
        if dec is None:
            try:
                ln = parse_line(raw, n)
            except VerifyError as exc:
                bad(n, str(exc).split(": ", 1)[1])
                continue
            dec = decode(ln, cx)
            if dec.marker is None:
                decoded[raw] = dec
        if dec.marker is not None:
            move_no = dec.marker
        if dec.empty:
            continue
        if ended:
            bad(n, "code after the program end")
            continue
        for e in dec.errors:
            bad(n, e)
        if dec.vac:
            if sync and prev_sig not in sync:
                bad(n, f"vacuum switched without {' '.join(sync[0])} first: it would switch while the head still moves")
            prev_sig = dec.sig
            tip = cur_tip
            if dec.vac == 1:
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
                        world.set(cell, False)
                        picks += 1
                        need_settle = prof.settle_on_s
            elif carrying is not None:
                if tip is None:
                    bad(n, "vacuum off before the head position is known")
                else:
                    cell, why = _place_cell(world, tip, tol)
                    if why:
                        bad(n, why)
                    if cell is not None:
                        world.set(cell, True)
                        places += 1
                carrying = None
                need_settle = prof.settle_off_s
            continue
        prev_sig = dec.sig
        if dec.set_abs is not None:
            absolute = dec.set_abs
        if dec.set_scale is not None:
            scale = dec.set_scale
        if dec.dwell_s is not None:
            need_settle = max(0.0, need_settle - dec.dwell_s)
            t_est += dec.dwell_s
        if dec.ends:
            ended = True
        if dec.motion is not None:
            motion_mode = dec.motion
        if dec.feed is not None:
            feed = dec.feed * scale
        if dec.axes is None:
            continue
        new = list(pos)
        for a, v in enumerate(dec.axes):
            if v is None:
                continue
            v *= scale
            if absolute:
                new[a] = v
            elif pos[a] is None:
                bad(n, "relative move before the position is known")
            else:
                new[a] = float(pos[a]) + v  # type: ignore[arg-type]
        if need_settle > 1e-9:
            bad(n, f"moves {need_settle:.3g} s too early after the vacuum switch (settle dwell missing or too short)")
            need_settle = 0.0
        if motion_mode == "G1" and feed <= 0.0 and d.feed_required:
            bad(n, f"feed move (G1) before any feed rate (F) is set: {d.firmware} refuses it")
        a_tip, b_tip = cur_tip, _tip(new, off)
        if b_tip is not None:
            bx, by, bz = b_tip
            if not (ex0 - 1e-6 <= bx <= ex1 + 1e-6 and ey0 - 1e-6 <= by <= ey1 + 1e-6 and ez0 - 1e-6 <= bz <= ez1 + 1e-6):
                bad(n, f"head leaves the envelope at X{bx:g} Y{by:g} Z{bz:g}")
        if a_tip is not None and b_tip is not None:
            dx, dy, dz = abs(b_tip[0] - a_tip[0]), abs(b_tip[1] - a_tip[1]), abs(b_tip[2] - a_tip[2])
            dist += math.sqrt(dx * dx + dy * dy + dz * dz)
            fkey = feed if motion_mode == "G1" else 0.0
            key = (dx, dy, dz, fkey)  # the same program lines give bit-identical displacements
            dur = dur_cache.get(key)
            if dur is None:
                dur = dur_cache[key] = segment_duration_s(key[:3], prof.limits, fkey)
            t_est += dur
            hit = _sweep_hit(world, a_tip, b_tip, carrying is not None, p, tol)
            if hit is not None:
                what = "carried part" if carrying is not None else "gripper"
                bad(n, f"{what} sweeps through occupied cell {list(hit)}")
        pos = new
        cur_tip = b_tip
    if carrying is not None:
        bad(len(lines), "program ends while carrying a part")
    final = np.array_equal(world.occ, plan.world_final())
    if not final:
        diff = np.argwhere(world.occ != plan.world_final())
        c0 = [int(x) for x in diff[0]]
        state = "filled" if world.occ[tuple(c0)] else "empty"
        bad(len(lines), f"the final world differs from the destination at {len(diff)} cells (e.g. {c0} is {state})")
    return Report(tuple(viol), len(lines), picks, places, dist, t_est, final)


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
    gmax = world.o[2] + world.top_max * world.p
    if zlow >= gmax - tol:
        return None
    half = (p / 2 - tol) if carrying else 0.0
    o, pp = world.o, world.p
    if a[0] == b[0] and a[1] == b[1]:  # vertical: the footprint is one column
        fi, fj = (a[0] - o[0]) / pp, (a[1] - o[1]) / pp
        i, j = math.floor(fi), math.floor(fj)
        if half < pp / 2 and 0 <= i < world.nx and 0 <= j < world.ny and \
                (fi - i) * pp > tol + half - 1e-9 and (i + 1 - fi) * pp > tol + half - 1e-9 and \
                (fj - j) * pp > tol + half - 1e-9 and (j + 1 - fj) * pp > tol + half - 1e-9:
            h = int(world.top[i, j])
            return (i, j, h - 1) if h and zlow < o[2] + h * pp - tol else None
    # candidate columns: the xy footprint of the sweep, each tested exactly (2-D slab test)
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
