"""GRBL 1.1's settings (``$$``, ``$#``, ``$G``) and the checks of a program against them (pure).

Formats (read from grbl's ``report.c``, not copied): ``$$``: one ``$<n>=<value>`` line per
setting (report_grbl_settings); ``$#``: ``[G54:x,y,z]`` … ``[G59:…]``, ``[G28:…]``, ``[G30:…]``,
``[G92:…]``, ``[TLO:z]``, ``[PRB:x,y,z:ok]`` (report_ngc_parameters); ``$G``: ``[GC:G0 G54 G17
G21 G90 G94 M5 M9 T0 F0 S0]`` (report_gcode_modes).  ``$#`` coordinates follow ``$13`` (inches
when 1); ``$$`` values are always mm.

Machine-space facts (``system.c`` system_check_travel_limits, ``limits.c`` limits_go_home,
default build without HOMING_FORCE_SET_ORIGIN): after homing, whatever ``$23`` says, the
machine position of axis *a* lies in ``[-$13a, 0]`` (``$130``–``$132``);
``MPos = work + WCS offset + G92 offset`` (+ tool length offset on Z) (``gcode.c``).  With soft
limits (``$20=1``) a target outside raises ALARM:2; with them off the axis runs into its end.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from pnpcam.errors import StreamError
from pnpcam.machine.profile import MachineProfile
from pnpcam.program_text import NUMBER
from pnpcam.stream.preflight.extent import ProgramExtent
from pnpcam.stream.preflight.findings import (
    AXES,
    EPS_MM,
    INCH_MM,
    Finding,
    Range,
    Vec3,
    answer_lines,
    missing,
    num,
)


@dataclass(frozen=True)
class GrblOffsets:
    """GRBL's ``$#`` answer, in the units GRBL reported (mm when ``$13=0``).

    Attributes:
        coords: ``"G54"`` … ``"G59"``, ``"G28"``, ``"G30"`` -> (x, y, z).
        g92: the G92 offset (x, y, z); not persistent across resets.
        tlo: tool length offset (Z), from G43.1.
        probe: last probe position (machine coordinates) and whether it succeeded, or None.
    """

    coords: dict[str, Vec3]
    g92: Vec3 = (0.0, 0.0, 0.0)
    tlo: float = 0.0
    probe: tuple[Vec3, bool] | None = None


@dataclass(frozen=True)
class GrblModal:
    """GRBL's ``$G`` answer (the parser's active modal state).

    Attributes:
        motion: ``"G0"``, ``"G1"``, ``"G38.2"`` …
        wcs: active work coordinate system, ``"G54"`` … ``"G59"``.
        plane: ``"G17"`` …; units: ``"G21"`` (mm) or ``"G20"`` (inch);
        distance: ``"G90"`` or ``"G91"``; feed_mode: ``"G94"`` or ``"G93"``.
        program_flow: ``"M0"``, ``"M2"``, ``"M30"`` or None.
        spindle: ``"M3"``, ``"M4"`` or ``"M5"``.
        coolant: ``("M9",)`` when off, else the active of ``"M7"``, ``"M8"``.
        tool: T number; feed: F (units/min); speed: S, or None (no variable spindle).
    """

    motion: str
    wcs: str
    plane: str
    units: str
    distance: str
    feed_mode: str
    program_flow: str | None
    spindle: str
    coolant: tuple[str, ...]
    tool: int
    feed: float
    speed: float | None



@dataclass(frozen=True)
class GrblSettings:
    """Everything GRBL reported: ``$$`` (number -> value), ``$#`` and ``$G`` (None when not asked)."""

    settings: dict[int, float]
    offsets: GrblOffsets | None = None
    modal: GrblModal | None = None


_SETTING = re.compile(r"^\$(\d+)\s*=\s*([-+]?\d*\.?\d+)\s*(?:\(.*\))?$")
_BRACKET = re.compile(r"^\[([A-Z0-9.]+):(.*)\]$")

def parse_grbl_settings(text: str) -> dict[int, float]:
    """``$$`` answer -> ``{130: 800.0, …}``; ``ok``, ``[MSG:…]`` and other lines are ignored.

    Raises StreamError for a ``$n=`` line whose value is not a number.
    """
    out: dict[int, float] = {}
    for n, s in answer_lines(text):
        if not s.startswith("$"):
            continue
        m = _SETTING.match(s)
        if m is None:
            if re.match(r"^\$\d+\s*=", s):
                raise StreamError(f"$$ answer line {n}: cannot read {s!r} as $<n>=<number>")
            continue  # $N0=… startup lines and the like
        out[int(m.group(1))] = float(m.group(2))
    return out


def _vec(body: str, what: str, n: int) -> Vec3:
    parts = [p.strip() for p in body.split(",")]
    try:
        v = [float(p) for p in parts]
    except ValueError:
        raise StreamError(f"$# answer line {n}: cannot read the {what} values {body!r}") from None
    if len(v) < 3:
        raise StreamError(f"$# answer line {n}: {what} has {len(v)} values, expected 3 (X,Y,Z)")
    return (v[0], v[1], v[2])


def parse_grbl_offsets(text: str) -> GrblOffsets:
    """``$#`` answer -> :class:`GrblOffsets`.

    Raises StreamError when a known entry is malformed or no ``[G54:…]`` line is present.
    """
    coords: dict[str, Vec3] = {}
    g92: Vec3 = (0.0, 0.0, 0.0)
    tlo = 0.0
    probe: tuple[Vec3, bool] | None = None
    for n, s in answer_lines(text):
        m = _BRACKET.match(s)
        if m is None:
            continue
        key, body = m.group(1), m.group(2)
        if key in ("G54", "G55", "G56", "G57", "G58", "G59", "G28", "G30"):
            coords[key] = _vec(body, key, n)
        elif key == "G92":
            g92 = _vec(body, key, n)
        elif key == "TLO":
            try:
                tlo = float(body)
            except ValueError:
                raise StreamError(f"$# answer line {n}: cannot read the TLO value {body!r}") from None
        elif key == "PRB":
            pos, _, ok = body.rpartition(":")
            probe = (_vec(pos, key, n), ok.strip() == "1")
    if "G54" not in coords:
        raise StreamError("$# answer: no [G54:…] line (expected [G54:x,y,z] … [TLO:z] [PRB:…])")
    return GrblOffsets(coords, g92, tlo, probe)


_GC = re.compile(r"\[GC:([^\]]*)\]")


def parse_grbl_modal(text: str) -> GrblModal:
    """``$G`` answer -> :class:`GrblModal`.  Raises StreamError without a ``[GC:…]`` line."""
    m = _GC.search(text)
    if m is None:
        raise StreamError("$G answer: no [GC:…] line (expected e.g. [GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0])")
    motion, wcs, plane, units, distance, feed_mode = "G0", "G54", "G17", "G21", "G90", "G94"
    flow: str | None = None
    spindle = "M5"
    coolant: list[str] = []
    tool, feed = 0, 0.0
    speed: float | None = None
    for w in m.group(1).split():
        head, val = w[:1], w[1:]
        if head == "G":
            if val in ("0", "1", "2", "3", "80") or val.startswith("38."):
                motion = w
            elif val in ("54", "55", "56", "57", "58", "59"):
                wcs = w
            elif val in ("17", "18", "19"):
                plane = w
            elif val in ("20", "21"):
                units = w
            elif val in ("90", "91"):
                distance = w
            elif val in ("93", "94"):
                feed_mode = w
        elif head == "M":
            if val in ("0", "1", "2", "30"):
                flow = w
            elif val in ("3", "4", "5"):
                spindle = w
            elif val in ("7", "8", "9"):
                coolant.append(w)
        elif head in "TFS" and re.fullmatch(NUMBER, val):
            if head == "T":
                tool = int(float(val))
            elif head == "F":
                feed = float(val)
            else:
                speed = float(val)
    co = tuple(c for c in coolant if c != "M9") or ("M9",)
    return GrblModal(motion, wcs, plane, units, distance, feed_mode, flow, spindle, co, tool, feed, speed)


def grbl_settings(settings_text: str, offsets_text: str = "", modal_text: str = "") -> GrblSettings:
    """The three GRBL answers (``$$``, ``$#``, ``$G``) as one :class:`GrblSettings`; an empty
    text means "not asked"."""
    return GrblSettings(
        parse_grbl_settings(settings_text),
        parse_grbl_offsets(offsets_text) if offsets_text.strip() else None,
        parse_grbl_modal(modal_text) if modal_text.strip() else None,
    )


def travel_window(travel_mm: float, work_mm: Range) -> Range:
    """GRBL: the offsets (WCS + G92 + TLO, mm) for which ``work_mm`` lies in machine ``[-travel, 0]``.

    ``MPos = work + offset`` must satisfy ``-travel <= MPos <= 0`` at both ends of the range,
    so ``-travel - work_min <= offset <= -work_max``.  Empty (lo > hi) when the range is longer
    than the travel.
    """
    return (-travel_mm - work_mm[0], -work_mm[1])


def _grbl_wcs(st: GrblSettings, extent: ProgramExtent) -> str:
    if extent.wcs is not None:
        return extent.wcs
    if st.modal is not None:
        return st.modal.wcs
    return "G54"


def check_grbl(st: GrblSettings, prof: MachineProfile, ext: ProgramExtent) -> list[Finding]:
    s = st.settings
    out: list[Finding] = []
    inch = s.get(13, 0.0) != 0
    if 13 in s and inch:
        out.append(Finding("$13", num(s[13]), "0", True,
                           "GRBL reports positions and offsets in inches, pnpcam reads mm; send $13=0"))
    # homing
    homing = s.get(22)
    if prof.home_at_start and homing is not None and homing != 1:
        out.append(Finding("$22", num(homing), "1", True,
                           "the profile homes at the start ($H) but homing is disabled (error:5); "
                           "send $22=1 or set motion.home_at_start = false"))
    # vacuum on the spindle output needs laser mode off
    on_words = prof.vacuum_lines(True)[-1].upper().split()
    laser = s.get(32)
    if any(w in ("M3", "M4") for w in on_words) and laser is not None and laser != 0:
        out.append(Finding("$32", num(laser), "0", True,
                           "laser mode is on: M3/M5 switch the vacuum without waiting for motion to "
                           "stop, so parts are gripped and dropped on the move; send $32=0"))
    # rates and accelerations
    names = ("max_velocity_mm_s", "max_accel_mm_s2")
    for i, a in enumerate(AXES):
        for base, prof_v, unit, key in ((110, prof.limits.max_velocity_mm_s[i] * 60.0, "mm/min", names[0]),
                                        (120, prof.limits.max_accel_mm_s2[i], "mm/s²", names[1])):
            n = base + i
            if n not in s:
                out.append(missing(f"${n}", f"the {a} {'rate' if base == 110 else 'acceleration'}"))
                continue
            if prof_v > s[n] + EPS_MM:
                shown = f"{num(prof_v)} {unit}" + (f" ({num(prof_v / 60.0)} mm/s × 60)" if base == 110 else "")
                out.append(Finding(f"${n}", num(s[n]), f"at least {shown}", True,
                                   f"the profile assumes a faster {a} axis than GRBL allows, so the planned "
                                   f"timing does not hold; lower the {a} value of limits.{key} in "
                                   f"{prof.source} to {num(s[n] / 60.0 if base == 110 else s[n])} or raise ${n}"))
    if prof.dialect.rapid_needs_feed and 110 in s and 111 in s:
        top = max(s[110], s[111])
        if prof.rapid_feed_mm_min > top + EPS_MM:
            out.append(Finding("$110/$111", num(top), f"at least {num(prof.rapid_feed_mm_min)} mm/min", True,
                               "the profile's motion.rapid_feed_mm_min is faster than both X and Y allow; "
                               f"lower it to {num(top)}"))
    out += _grbl_timing(s, prof)
    out += _grbl_travel(st, prof, ext, INCH_MM if inch else 1.0)
    return out


#: ``$1`` that keeps the steppers enabled (grbl stepper.c ``st_go_idle()``: no ``delay_ms($1)``
#: and no disable when ``settings.stepper_idle_lock_time == 0xff``)
KEEP_ENABLED = 255


def _grbl_timing(s: dict[int, float], prof: MachineProfile) -> list[Finding]:
    """Warnings where GRBL's ``$1`` (stepper idle lock, ms) or ``$11`` (junction deviation, mm)
    differ from what the profile's timing model assumes (``timing.stop_delay_s``,
    ``timing.junction_deviation_mm``): the program runs, but not in the estimated time."""
    out: list[Finding] = []
    tim = prof.timing
    delay_s = tim.stop_delay_s
    lock = s.get(1)
    if lock is not None:
        want = KEEP_ENABLED if delay_s == 0 else round(delay_s * 1000.0)
        if round(lock) != want:
            got_s = 0.0 if round(lock) == KEEP_ENABLED else lock / 1000.0
            hold = ("" if round(lock) == KEEP_ENABLED else
                    "GRBL disables the steppers after every full stop (each vacuum switch and dwell), "
                    "where an axis can drift or lose microsteps when they are enabled again; ")
            out.append(Finding("$1", num(lock), str(want), False,
                               f"{hold}the estimate assumes {num(delay_s * 1000.0)} ms at each full stop, GRBL "
                               f"waits {num(got_s * 1000.0)} ms; send $1={want}, or set timing.stop_delay_s = "
                               f"{num(got_s)} in {prof.source}"))
    jd = s.get(11)
    if tim.planner == "junction_deviation" and jd is not None and abs(jd - tim.junction_deviation_mm) > EPS_MM:
        out.append(Finding("$11", num(jd), num(tim.junction_deviation_mm), False,
                           "GRBL's junction deviation differs from the profile's, so the corner speeds and "
                           f"the estimated time do not hold; send $11={num(tim.junction_deviation_mm)}, or set "
                           f"timing.junction_deviation_mm = {num(jd)} in {prof.source}"))
    return out


def _grbl_travel(st: GrblSettings, prof: MachineProfile, ext: ProgramExtent, scale: float) -> list[Finding]:
    s = st.settings
    out: list[Finding] = []
    wcs = _grbl_wcs(st, ext)
    soft = s.get(20)
    homing = s.get(22)
    if homing is not None and homing != 1:
        out.append(Finding("$22", num(homing), "1", False,
                           "homing is disabled, so machine position 0 is wherever the machine was at "
                           "power-up and pnpcam cannot check the travel; enable homing ($22=1) and home"))
        return out
    if soft is not None and soft == 0:
        out.append(Finding("$20", "0", "1", False,
                           "soft limits are off: a target outside the travel drives the axis into its "
                           "end instead of stopping with ALARM:2; send $20=1"))
    for i, a in enumerate(AXES):
        rng = ext.axes_mm[i]
        if rng is None:
            continue
        n = 130 + i
        if n not in s:
            out.append(missing(f"${n}", f"the {a} travel"))
            continue
        travel = s[n]
        lo, hi = travel_window(travel, rng)
        span = rng[1] - rng[0]
        if lo > hi + EPS_MM:
            out.append(Finding(f"${n}", num(travel), f"at least {num(span)} mm", True,
                               f"the program moves {a} over {num(span)} mm ({num(rng[0])} to {num(rng[1])}), "
                               f"more than the axis' travel; check ${n} and the profile's envelope"))
            continue
        set_by_program = ext.wcs_set_mm[i]
        if set_by_program is not None:
            base, base_name = set_by_program, f"{wcs} {a} (set by the program)"
        elif st.offsets is not None and wcs in st.offsets.coords:
            base, base_name = st.offsets.coords[wcs][i] * scale, f"{wcs} {a}"
        else:
            out.append(missing(f"{wcs} {a}", f"where the {a} travel lies in work coordinates ($# answer)"))
            continue
        extra = 0.0
        parts = []
        if st.offsets is not None:
            g92 = st.offsets.g92[i] * scale
            if g92:
                extra += g92
                parts.append(f"G92 {a} {num(g92)}")
            if a == "Z" and st.offsets.tlo:
                extra += st.offsets.tlo * scale
                parts.append(f"TLO {num(st.offsets.tlo * scale)}")
        total = base + extra
        if lo - EPS_MM <= total <= hi + EPS_MM:
            continue
        value = num(base) + ("" if not parts else f" (+ {' + '.join(parts)} = {num(total)})")
        lines = ext.first_line[i]
        far = None if lines is None else lines[0] if total < lo else lines[1]
        where = f"{a}{num(rng[0] if total < lo else rng[1])}" + (f" on line {far}" if far else "")
        if soft == 1:
            what = f"GRBL raises ALARM:2 (soft limit) on the move to {where}"
        else:
            what = f"the move to {where} drives {a} past the end of its travel"
        fix = (f"set {wcs} {a} between {num(lo - extra)} and {num(hi - extra)}"
               + (" (G10 L2 P1 … or re-zero the axis)" if set_by_program is None else f" in {prof.source}'s work_offset")
               + (", or clear G92 (G92.1)" if any(p.startswith("G92") for p in parts) else ""))
        out.append(Finding(base_name, value, f"between {num(lo - extra)} and {num(hi - extra)}", True,
                           f"{what}: machine {a} must stay in [-{num(travel)}, 0] (${n}); {fix}"))
    return out
