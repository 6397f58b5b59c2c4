"""Marlin 2's settings (``M503``, ``M211``) and the checks of a program against them (pure).

Formats (read from Marlin's ``settings.cpp`` report, ``M200-M205.cpp`` and ``M211.cpp``, not
copied): ``M503``: ``echo:  M92 X80.00 …``, ``M203`` (mm/s), ``M201`` (mm/s²), ``M204``,
``M205``, ``M206`` lines with ``echo:; heading`` lines between; ``M211``: ``echo:Soft endstops:
On  Min:  X0.00 Y0.00 Z0.00  Max: …`` (2.0) or ``echo:  M211 S1 ; ON`` then ``echo:  Min:  X…
Max:  X…`` (2.1).  The M211 bounds are *logical* positions (``soft_endstop.min.asLogical()``):
the home offset ``M206`` is already in them, so they compare directly with the program's
coordinates.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from pnpcam.machine.profile import MachineProfile
from pnpcam.program_text import NUMBER
from pnpcam.stream.preflight.extent import ProgramExtent
from pnpcam.stream.preflight.findings import (
    AXES,
    EPS_MM,
    INCH_MM,
    Finding,
    Vec3,
    answer_lines,
    missing,
    num,
)


@dataclass(frozen=True)
class SoftEndstops:
    """Marlin's ``M211`` answer: enabled, and the bounds in logical (work) coordinates, mm."""

    enabled: bool
    min_mm: Vec3
    max_mm: Vec3


@dataclass(frozen=True)
class MarlinSettings:
    """Marlin's ``M503`` (and ``M211``) answers.

    Attributes:
        commands: ``"M203"`` -> ``{"X": 150.0, …}`` for every reported setting line (the last
            one wins; per-extruder ``T`` lines are left out).
        units: ``"G21"`` or ``"G20"`` from the "Linear Units" line, or None.
        soft_endstops: the ``M211`` report, or None when there was none.
    """

    commands: dict[str, dict[str, float]]
    units: str | None = None
    soft_endstops: SoftEndstops | None = None



_MWORD = re.compile(r"([A-Z])\s*(" + NUMBER + r")")
_MCMD = re.compile(r"^(M\d+)\b(.*)$")


def _marlin_body(s: str) -> str:
    while s.lower().startswith("echo:"):
        s = s[5:].strip()
    return s


def parse_m211(text: str) -> SoftEndstops | None:
    """``M211`` answer (2.0 one-line or 2.1 multi-line form) -> :class:`SoftEndstops`, or None
    when the text has no Min/Max bounds."""
    body = " ".join(_marlin_body(s) for _, s in answer_lines(text))
    lo = re.search(r"Min:\s*X\s*(" + NUMBER + r")\s*Y\s*(" + NUMBER + r")\s*Z\s*(" + NUMBER + ")", body)
    hi = re.search(r"Max:\s*X\s*(" + NUMBER + r")\s*Y\s*(" + NUMBER + r")\s*Z\s*(" + NUMBER + ")", body)
    if lo is None or hi is None:
        return None
    s_word = re.search(r"M211\s+S\s*([01])", body)
    if s_word is not None:
        enabled = s_word.group(1) == "1"
    else:
        onoff = re.search(r"Soft endstops:?\s*(On|Off)\b", body, re.IGNORECASE)
        enabled = onoff is None or onoff.group(1).lower() == "on"
    return SoftEndstops(enabled, (float(lo.group(1)), float(lo.group(2)), float(lo.group(3))),
                        (float(hi.group(1)), float(hi.group(2)), float(hi.group(3))))


def parse_marlin(m503_text: str, m211_text: str = "") -> MarlinSettings:
    """``M503`` (and ``M211``) answers -> :class:`MarlinSettings`.

    ``echo:`` prefixes, ``; heading`` lines, trailing ``; comments``, ``ok`` and unrelated
    lines are tolerated.  Soft endstops are read from ``m211_text``, else from ``m503_text``.
    """
    commands: dict[str, dict[str, float]] = {}
    units: str | None = None
    for _, s in answer_lines(m503_text):
        b = _marlin_body(s)
        if not b or b.startswith(";"):
            continue
        code = b.split(";", 1)[0].strip()
        if code in ("G20", "G21"):
            units = code
            continue
        m = _MCMD.match(code)
        if m is None:
            continue
        words = {a: float(v) for a, v in _MWORD.findall(m.group(2).upper())}
        if "T" in words and set(words) <= {"T", "E"}:
            continue  # per-extruder line "M203 T1 E40.00" (DISTINCT_E_FACTORS)
        commands.setdefault(m.group(1), {}).update(words)
    soft = parse_m211(m211_text) if m211_text.strip() else None
    if soft is None:
        soft = parse_m211(m503_text)
    return MarlinSettings(commands, units, soft)


def check_marlin(st: MarlinSettings, prof: MachineProfile, ext: ProgramExtent) -> list[Finding]:
    out: list[Finding] = []
    if st.units == "G20":
        out.append(Finding("G20", "G20 (inch)", "G21 (mm)", True,
                           "Marlin is in inch mode and pnpcam's program does not switch it; send G21 "
                           "(and M500 to keep it)"))
    scale = INCH_MM if st.units == "G20" else 1.0
    for code, key, unit, prof_vals in (("M203", "max_velocity_mm_s", "mm/s", prof.limits.max_velocity_mm_s),
                                       ("M201", "max_accel_mm_s2", "mm/s²", prof.limits.max_accel_mm_s2)):
        words = st.commands.get(code)
        if words is None:
            out.append(missing(code, f"the axes' {'feed rates' if code == 'M203' else 'accelerations'}"))
            continue
        for i, a in enumerate(AXES):
            if a not in words:
                out.append(missing(f"{code} {a}", f"the {a} limit"))
                continue
            fw = words[a] * scale
            if prof_vals[i] > fw + EPS_MM:
                out.append(Finding(f"{code} {a}", num(words[a]), f"at least {num(prof_vals[i])} {unit}", True,
                                   f"the profile assumes a faster {a} axis than Marlin allows, so the planned "
                                   f"timing does not hold; lower the {a} value of limits.{key} in "
                                   f"{prof.source} to {num(fw)} or send {code} {a}{num(prof_vals[i])} and M500"))
    m203 = st.commands.get("M203")
    if prof.dialect.rapid_needs_feed and m203 is not None and all(a in m203 for a in AXES):
        top = max(m203[a] * scale for a in AXES) * 60.0
        if prof.rapid_feed_mm_min > top + EPS_MM:
            out.append(Finding("M203", num(top / 60.0), f"at least {num(prof.rapid_feed_mm_min / 60.0)} mm/s", True,
                               "the profile's motion.rapid_feed_mm_min is faster than every axis allows; "
                               f"lower it to {num(top)}"))
    m204 = st.commands.get("M204")
    if m204 is not None and "T" in m204:
        need = max(prof.limits.max_accel_mm_s2[:2])
        if m204["T"] * scale + EPS_MM < need:
            out.append(Finding("M204 T", num(m204["T"]), f"at least {num(need)} mm/s²", False,
                               "Marlin accelerates travel moves at most at M204 T, below the profile's X/Y "
                               "acceleration: the job runs slower than estimated; raise it with "
                               f"M204 T{num(need)} and M500"))
    out += _marlin_travel(st, ext)
    return out


def _marlin_travel(st: MarlinSettings, ext: ProgramExtent) -> list[Finding]:
    se = st.soft_endstops
    if se is None:
        return [Finding("M211", "not reported", "soft endstop bounds", False,
                        "Marlin did not report its soft endstops (no M211 answer): pnpcam cannot check the "
                        "program against the travel; check X/Y/Z_MIN_POS and _MAX_POS yourself")]
    out: list[Finding] = []
    if not se.enabled:
        out.append(Finding("M211", "S0 (off)", "S1", False,
                           "soft endstops are off: a target outside the travel drives the axis into its "
                           "end; send M211 S1"))
    scale = INCH_MM if st.units == "G20" else 1.0
    offset = st.commands.get("M206", {})
    for i, a in enumerate(AXES):
        rng = ext.axes_mm[i]
        if rng is None:
            continue
        lo_b, hi_b = se.min_mm[i] * scale, se.max_mm[i] * scale
        consequence = ("Marlin clamps the move to the soft endstop, so the tip stops short of its target"
                       if se.enabled else f"the move drives {a} past the end of its travel")
        note = f" (M206 {a}{num(offset[a])} is already included)" if offset.get(a) else ""
        lines = ext.first_line[i]
        if rng[0] < lo_b - EPS_MM:
            at = f" on line {lines[0]}" if lines else ""
            out.append(Finding(f"M211 Min {a}", num(se.min_mm[i]), f"at most {num(rng[0])}", True,
                               f"the program moves {a} to {num(rng[0])}{at}, below the soft endstop{note}: "
                               f"{consequence}; move the part grid or set the home offset (M206) so the job fits"))
        if rng[1] > hi_b + EPS_MM:
            at = f" on line {lines[1]}" if lines else ""
            out.append(Finding(f"M211 Max {a}", num(se.max_mm[i]), f"at least {num(rng[1])}", True,
                               f"the program moves {a} to {num(rng[1])}{at}, above the soft endstop{note}: "
                               f"{consequence}; move the part grid (or, for Z, lower motion.clearance_mm) so the job fits"))
    return out
