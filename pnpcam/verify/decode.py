"""What one program line means, independent of the machine state (pure, cached per line).

:func:`decode` turns a parsed :class:`~pnpcam.verify.parser.Line` into a :class:`Decoded`:
vacuum switch or not, mode changes, dwell, motion words, and the violations the line has
wherever it stands (codes the firmware does not accept, lines whose form it refuses).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from pnpcam.program_text import NUMBER
from pnpcam.verify.parser import Line, parse_line

MAX_DWELL_S = 60.0
HARMLESS = {"G17", "G40", "G49", "G61", "G64", "G94", "G80", "M84", "M18", "M17", "M114", "M220", "M204"}



def code_of(letter: str, v: float) -> str:
    return f"{letter}{int(v)}" if v == int(v) else f"{letter}{v:g}"


def signature(line: str) -> tuple[str, ...]:
    return signature_of(parse_line(line, 0))



@dataclass(frozen=True)
class Decoded:
    """What one line means, independent of the machine state (cached per distinct line)."""

    marker: int | None  # "move N/M" comment
    empty: bool  # no code on the line
    vac: int  # 0 none, 1 vacuum on, 2 vacuum off
    sig: tuple[str, ...]  # normalized words, for the "sync line before vacuum" rule
    errors: tuple[str, ...]  # violations the line has wherever it stands
    set_abs: bool | None
    set_scale: float | None
    dwell_s: float | None
    ends: bool
    motion: str | None  # "G0"/"G1" when the line names one
    feed: float | None  # F word, in program units
    axes: tuple[float | None, float | None, float | None] | None  # X Y Z words, None = no motion words


@dataclass(frozen=True)
class Ctx:
    accepted: frozenset[str]
    harmless: frozenset[str]
    on_sig: tuple[str, ...]
    off_sig: tuple[str, ...]
    firmware: str
    dwell_word: str
    dwell_units: str
    dwell_scale: float
    one_command_per_line: bool


_OUTPUTS = frozenset({"M3", "M5", "M7", "M8", "M9", "M42", "M62", "M63", "M64", "M65", "M106", "M107"})

#: RS274/NGC modal groups (NIST RS274NGC v3 §3.4; GRBL gcode.c and LinuxCNC follow it): two codes
#: of one group on a line are refused (GRBL error:21, LinuxCNC "two G-codes from the same group")
_GROUPS = {
    **dict.fromkeys(("G0", "G1", "G2", "G3", "G38.2", "G38.3", "G38.4", "G38.5", "G80"), "motion"),
    **dict.fromkeys(("G4", "G10", "G28", "G30", "G53", "G92"), "non-modal"),
    **dict.fromkeys(("G17", "G18", "G19"), "plane"),
    **dict.fromkeys(("G90", "G91"), "distance"),
    **dict.fromkeys(("G93", "G94"), "feed mode"),
    **dict.fromkeys(("G20", "G21"), "units"),
    **dict.fromkeys(("G40", "G41", "G42"), "cutter compensation"),
    **dict.fromkeys(("G43", "G43.1", "G49"), "tool length"),
    **dict.fromkeys(("G54", "G55", "G56", "G57", "G58", "G59"), "coordinate system"),
    **dict.fromkeys(("G61", "G61.1", "G64"), "path control"),
    **dict.fromkeys(("M0", "M1", "M2", "M30"), "stopping"),
    **dict.fromkeys(("M3", "M4", "M5"), "spindle"),
}


def _line_form_errors(ln: Line, codes: list[str], cx: Ctx) -> list[str]:
    """Errors in a line's form that the firmware refuses wherever the line stands."""
    letters = [a for a, _ in ln.words if a not in "GMN"]
    if len(codes) <= 1 and len(set(letters)) == len(letters):
        return []  # the common case: one command, no repeated word
    errors = []
    for a in sorted({a for a in letters if letters.count(a) > 1}):
        errors.append(f"word {a} appears twice on one line: {cx.firmware} refuses it")
    if cx.one_command_per_line and len(codes) > 1:
        errors.append(f"{' and '.join(codes)} on one line: {cx.firmware} runs only the first, as a command "
                      "with the rest as its parameters")
    elif len(codes) > 1:
        seen: dict[str, str] = {}
        for c in codes:
            g = _GROUPS.get(c)
            if g is not None and g in seen:
                errors.append(f"{seen[g]} and {c} are both in the {g} group: {cx.firmware} refuses the line")
            elif g is not None:
                seen[g] = c
    return errors


def decode(ln: Line, cx: Ctx) -> Decoded:
    marker = ln.move_marker()
    if not ln.text:
        return Decoded(marker, True, 0, (), (), None, None, None, False, None, None, None)
    has_m = ln.extended or any(a == "M" for a, _ in ln.words)
    sig = signature_of(ln) if has_m else ()
    if sig and sig in (cx.on_sig, cx.off_sig):
        vac = 1 if sig == cx.on_sig else 2
        return Decoded(marker, False, vac, sig, (), None, None, None, False, None, None, None)
    errors: list[str] = []
    if ln.extended:
        name = ln.extended.split()[0]
        if name not in cx.accepted:
            errors.append(f"unknown command {name!r} for {cx.firmware}")
        return Decoded(marker, False, 0, sig, tuple(errors), None, None, None, False, None, None, None)
    codes = [code_of(a, v) for a, v in ln.words if a in "GM"]
    params = {a: v for a, v in ln.words if a not in "GMN"}
    errors += _line_form_errors(ln, codes, cx)
    set_abs: bool | None = None
    set_scale: float | None = None
    dwell: float | None = None
    ends = False
    motion: str | None = None
    for c in codes:
        if c not in cx.accepted:
            errors.append(f"{c} is not accepted by {cx.firmware}'s default build")
        elif c in ("G0", "G1"):
            motion = c
        elif c in ("G90", "G91"):
            set_abs = c == "G90"
        elif c in ("G20", "G21"):
            set_scale = 25.4 if c == "G20" else 1.0
        elif c == "G4":
            dur = params.pop(cx.dwell_word, None)
            params.clear()
            if dur is None:
                errors.append(f"G4 without {cx.dwell_word} word")
                continue
            dwell = dur * cx.dwell_scale
            if dwell > MAX_DWELL_S:
                errors.append(f"dwell of {dwell:g} s is implausible — {cx.dwell_word} is in "
                              f"{cx.dwell_units} for {cx.firmware}")
        elif c in ("M2", "M30"):
            ends = True
        elif c == "G10":
            params.clear()  # G10 L2 P1 X.. Y.. Z..: the words set an offset, they do not move
        elif c in cx.harmless:
            pass
        elif c in _OUTPUTS:
            errors.append(f"{ln.text!r} switches an output that is not this machine's vacuum ({' '.join(cx.on_sig)})")
        else:
            errors.append(f"{c} is accepted by {cx.firmware} but cannot be simulated; pnpcam cannot prove it safe")
    axes = (params.get("X"), params.get("Y"), params.get("Z"))
    feed = params.get("F")
    if feed is not None and not feed > 0:
        errors.append(f"F{feed:g}: a feed rate must be positive ({cx.firmware} refuses the line); "
                      "write a positive F in mm/min")
        feed = None  # refused: the modal feed stays as it was
    return Decoded(marker, False, 0, sig, tuple(errors), set_abs, set_scale, dwell, ends, motion,
                    feed, None if axes == (None, None, None) else axes)



_NUM = rf"({NUMBER})"
_PLAIN = re.compile(rf"G([01]) X{_NUM} Y{_NUM} Z{_NUM}(?: F{_NUM})?")


def decode_plain(raw: str, cx: Ctx) -> Decoded | None:
    """:func:`decode` of ``raw`` when it is a plain motion line exactly as pnpcam writes it
    (``G0 X1 Y2 Z3`` or ``G1 X1 Y2 Z3 F600``: nothing else, single spaces) and the firmware
    accepts its code; None otherwise (then :func:`decode` of :func:`parse_line` decides).  The
    same :class:`Decoded` (tested), without the general parse: most lines of a program are these."""
    m = _PLAIN.fullmatch(raw)
    if m is None:
        return None
    motion = "G1" if m.group(1) == "1" else "G0"
    if motion not in cx.accepted:
        return None
    f = m.group(5)
    if f is not None and not float(f) > 0:
        return None  # decode says why
    return Decoded(None, False, 0, (), (), None, None, None, False, motion, None if f is None else float(f),
                   (float(m.group(2)), float(m.group(3)), float(m.group(4))))


def signature_of(ln: Line) -> tuple[str, ...]:
    if ln.extended:
        return (ln.extended,)
    return tuple(code_of(a, b) if a in "GM" else f"{a}{b:g}" for a, b in ln.words)
