"""Pre-flight against the controller's own settings (pure: text in, findings out).

Before any motion the streamer asks the firmware what it is set to (:func:`queries`), hands the
answers to the parsers here, and calls :func:`check` with the machine profile and the program's
extent (:func:`program_extent`).  Each :class:`Finding` names one setting, the value the firmware
reported, what the program or profile needs, whether pnpcam must refuse to stream (``fatal``),
and, in one sentence, what to do.

Formats (read from the firmware sources, not copied):

* GRBL 1.1 ``$$``: one ``$<n>=<value>`` line per setting (``report.c`` report_grbl_settings);
  ``$#``: ``[G54:x,y,z]`` … ``[G59:…]``, ``[G28:…]``, ``[G30:…]``, ``[G92:…]``, ``[TLO:z]``,
  ``[PRB:x,y,z:ok]`` (report_ngc_parameters); ``$G``: ``[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0
  S0]`` (report_gcode_modes).  ``$#`` coordinates follow ``$13`` (inches when 1); ``$$``
  values are always mm.
* Marlin 2 ``M503``: ``echo:  M92 X80.00 …``, ``M203`` (mm/s), ``M201`` (mm/s²), ``M204``,
  ``M205``, ``M206`` lines with ``echo:; heading`` lines between (``settings.cpp`` report,
  ``M200-M205.cpp``); ``M211``: ``echo:Soft endstops: On  Min:  X0.00 Y0.00 Z0.00  Max: …``
  (2.0) or ``echo:  M211 S1 ; ON`` then ``echo:  Min:  X… Max:  X…`` (2.1, ``M211.cpp``).  The
  M211 bounds are *logical* positions (``soft_endstop.min.asLogical()``): the home offset
  ``M206`` is already in them, so they compare directly with the program's coordinates.
* Klipper and LinuxCNC keep their limits in ``printer.cfg`` / the INI file and do not report
  them over the G-code link: :func:`unreported` says so.

Machine-space facts used for GRBL (``system.c`` system_check_travel_limits, ``limits.c``
limits_go_home, default build without HOMING_FORCE_SET_ORIGIN): after homing, whatever ``$23``
says, the machine position of axis *a* lies in ``[-$13a, 0]`` (``$130``–``$132``);
``MPos = work + WCS offset + G92 offset`` (+ tool length offset on Z) (``gcode.c``).  With soft
limits (``$20=1``) a target outside raises ALARM:2; with them off the axis runs into its end.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field

from pnpcam.errors import StreamError, VerifyError
from pnpcam.machine.profile import MachineProfile
from pnpcam.program_text import code_text
from pnpcam.verify.parser import parse_line

AXES = ("X", "Y", "Z")
INCH_MM = 25.4
EPS_MM = 1e-6  # tolerance for "fits" (values are printed with 2-3 decimals)

Vec3 = tuple[float, float, float]
Range = tuple[float, float]


# ---------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Finding:
    """One pre-flight result.

    Attributes:
        setting: the firmware setting or offset it is about, e.g. ``"$131"``, ``"G54 Z"``,
            ``"M203 Z"``, ``"M211 Max X"``.
        value: the value the firmware reported, as text (``"-250.000"``; ``"not reported"``).
        needed: what the program or profile needs, as text (``"between -310 and -240"``).
        fatal: True = refuse to stream; False = a warning the caller prints.
        message: one sentence: what is wrong and what to do.
    """

    setting: str
    value: str
    needed: str
    fatal: bool
    message: str

    def __str__(self) -> str:
        kind = "refused" if self.fatal else "warning"
        return f"{kind}: {self.setting} = {self.value} (needs {self.needed}): {self.message}"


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

    @property
    def status_mpos(self) -> bool | None:
        """True when ``?`` reports ``MPos:`` ($10 bit 0 set), False for ``WPos:``, None if $10
        is unknown.  GRBL 1.1 also sends ``WCO:`` every few reports, so either can be converted
        (MPos = WPos + WCO)."""
        v = self.settings.get(10)
        return None if v is None else bool(int(v) & 1)

    @property
    def status_buffer(self) -> bool | None:
        """True when ``?`` reports ``Bf:<planner blocks free>,<rx bytes free>`` ($10 bit 1)."""
        v = self.settings.get(10)
        return None if v is None else bool(int(v) & 2)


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


@dataclass(frozen=True)
class Unreported:
    """A firmware that cannot report its limits over the G-code link.

    Attributes:
        firmware: e.g. ``"Klipper"``.
        where: where the limits live instead (a config file and its keys).
    """

    firmware: str
    where: str

    def __str__(self) -> str:
        return (f"{self.firmware} does not report its travel and rate limits over the serial link: "
                f"pnpcam cannot check them; compare {self.where} with the machine profile yourself")


FirmwareSettings = GrblSettings | MarlinSettings | Unreported


@dataclass(frozen=True)
class ProgramExtent:
    """Where a program commands the controlled point, in work coordinates, mm.

    These are the coordinates the firmware checks against its travel (the tool tip is this
    plus the profile's ``tool.offset_mm``).

    Attributes:
        axes_mm: per axis X, Y, Z the ``(min, max)`` of every commanded coordinate, or None
            when the program never commands that axis.
        wcs: the work coordinate system the program selects (``"G54"``), or None.
        wcs_set_mm: per axis the offset the program itself sets for ``wcs`` with
            ``G10 L2 P<n>`` (None = not set by the program).
        first_line: per axis the 1-based line of the first move to the axis' min and max.
    """

    axes_mm: tuple[Range | None, Range | None, Range | None]
    wcs: str | None = None
    wcs_set_mm: tuple[float | None, float | None, float | None] = (None, None, None)
    first_line: tuple[tuple[int, int] | None, ...] = field(default=(None, None, None))

    def tip_mm(self, tool_offset_mm: Vec3) -> tuple[Range | None, Range | None, Range | None]:
        """The tool tip's extent: ``axes_mm`` shifted by ``tool_offset_mm``."""
        def sh(r: Range | None, o: float) -> Range | None:
            return None if r is None else (r[0] + o, r[1] + o)
        return (sh(self.axes_mm[0], tool_offset_mm[0]), sh(self.axes_mm[1], tool_offset_mm[1]),
                sh(self.axes_mm[2], tool_offset_mm[2]))


# ---------------------------------------------------------------------------- what to ask


def firmware_family(profile: MachineProfile) -> str:
    """``"grbl"``, ``"marlin"``, ``"klipper"``, ``"linuxcnc"`` … from the dialect's firmware name."""
    words = profile.dialect.firmware.split()
    return words[0].lower() if words else profile.dialect.name.lower()


#: what each firmware is asked, in order; an empty tuple: it cannot report (see :func:`unreported`)
QUERIES: dict[str, tuple[str, ...]] = {
    "grbl": ("$$", "$#", "$G"),
    "marlin": ("M503", "M211"),
}

_UNREPORTED: dict[str, tuple[str, str]] = {
    "klipper": ("Klipper", "printer.cfg [stepper_x/y/z] position_min/position_max and [printer] "
                           "max_velocity/max_accel/max_z_velocity/max_z_accel"),
    "linuxcnc": ("LinuxCNC", "the INI file's [JOINT_n]/[AXIS_n] MIN_LIMIT/MAX_LIMIT/MAX_VELOCITY/"
                             "MAX_ACCELERATION and the G54 offset in the .var file (parameters 5221-5223)"),
}


def queries(profile: MachineProfile) -> tuple[str, ...]:
    """The lines the streamer sends to read the settings (each answered by ``ok``)."""
    return QUERIES.get(firmware_family(profile), ())


def unreported(profile: MachineProfile) -> Unreported:
    """The "cannot report" result for a firmware without :func:`queries`."""
    fam = firmware_family(profile)
    name, where = _UNREPORTED.get(fam, (profile.dialect.firmware, "the firmware's configuration"))
    return Unreported(name, where)


# ---------------------------------------------------------------------------- GRBL parsers

_SETTING = re.compile(r"^\$(\d+)\s*=\s*([-+]?\d*\.?\d+)\s*(?:\(.*\))?$")
_BRACKET = re.compile(r"^\[([A-Z0-9.]+):(.*)\]$")
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)"


def _lines(text: str) -> list[tuple[int, str]]:
    return [(n, s.strip()) for n, s in enumerate(text.splitlines(), start=1) if s.strip()]


def parse_grbl_settings(text: str) -> dict[int, float]:
    """``$$`` answer -> ``{130: 800.0, …}``; ``ok``, ``[MSG:…]`` and other lines are ignored.

    Raises StreamError for a ``$n=`` line whose value is not a number.
    """
    out: dict[int, float] = {}
    for n, s in _lines(text):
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
    for n, s in _lines(text):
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
        elif head in "TFS" and re.fullmatch(_NUM, val):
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


def vacuum_on(modal: GrblModal | str, profile: MachineProfile | None = None) -> bool:
    """Whether GRBL's ``$G`` state (parsed or raw text) has the vacuum output on.

    With ``profile``: only the output the profile's vacuum-on line switches counts (M8/M7 for a
    coolant relay, M3/M4 for the spindle output).  Without: any of M3, M4, M7, M8.
    """
    st = parse_grbl_modal(modal) if isinstance(modal, str) else modal
    spindle_on = st.spindle in ("M3", "M4")
    coolant_on = any(c in ("M7", "M8") for c in st.coolant)
    if profile is None:
        return spindle_on or coolant_on
    words = profile.vacuum_lines(True)[-1].upper().split()
    if any(w in ("M3", "M4", "M03", "M04") for w in words):
        return spindle_on
    if "M7" in words or "M07" in words:
        return "M7" in st.coolant
    if "M8" in words or "M08" in words:
        return "M8" in st.coolant
    return spindle_on or coolant_on


# ---------------------------------------------------------------------------- Marlin parsers

_MWORD = re.compile(r"([A-Z])\s*(" + _NUM + r")")
_MCMD = re.compile(r"^(M\d+)\b(.*)$")


def _marlin_body(s: str) -> str:
    while s.lower().startswith("echo:"):
        s = s[5:].strip()
    return s


def parse_m211(text: str) -> SoftEndstops | None:
    """``M211`` answer (2.0 one-line or 2.1 multi-line form) -> :class:`SoftEndstops`, or None
    when the text has no Min/Max bounds."""
    body = " ".join(_marlin_body(s) for _, s in _lines(text))
    lo = re.search(r"Min:\s*X\s*(" + _NUM + r")\s*Y\s*(" + _NUM + r")\s*Z\s*(" + _NUM + ")", body)
    hi = re.search(r"Max:\s*X\s*(" + _NUM + r")\s*Y\s*(" + _NUM + r")\s*Z\s*(" + _NUM + ")", body)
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
    for _, s in _lines(m503_text):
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


# ---------------------------------------------------------------------------- program extent

_NON_TARGET = {"G4", "G10", "G28", "G30", "G92", "G28.1", "G30.1", "G92.1", "G43.1"}
_REFUSED = {"G2": "arc", "G3": "arc", "G91": "incremental distance", "G53": "machine-coordinate move",
            "G91.1": "incremental arc centres"}
_OWORD = re.compile(r"^O\d+$")
_WCS_P = {1: "G54", 2: "G55", 3: "G56", 4: "G57", 5: "G58", 6: "G59"}


def _code(a: str, v: float) -> str:
    return f"{a}{int(v)}" if v == int(v) else f"{a}{v:g}"


def program_extent(text: str) -> ProgramExtent:
    """The commanded work-coordinate extent of a pnpcam program (absolute G0/G1 in mm or inch).

    Lines starting with ``$`` (GRBL system commands), ``G28``/``G30`` lines (homing or a stored
    position), LinuxCNC O-word lines, comments and extended commands (``SET_PIN …``) are skipped, and so are the axis words of G4/G10/G28/G30/G92 lines
    (they are not targets).  ``G10 L2 P<n>`` records the offset the program sets itself.

    Raises StreamError (naming the line) for what pnpcam cannot bound from the text alone:
    arcs, G91, G53, ``G10 L20``, or two different coordinate systems.
    """
    lo = [float("inf")] * 3
    hi = [float("-inf")] * 3
    lo_line = [0, 0, 0]
    hi_line = [0, 0, 0]
    scale = 1.0
    wcs: str | None = None
    wcs_set: list[float | None] = [None, None, None]
    cache: dict[str, tuple[tuple[str, ...], dict[str, float]]] = {}
    for n, raw in enumerate(text.splitlines(), start=1):
        s = raw.lstrip()
        if not s or s.startswith("$"):
            continue
        hit = cache.get(raw)
        if hit is None:
            head = code_text(raw).split(maxsplit=1)
            if head and head[0] in ("G28", "G30"):
                continue  # homing / return to a stored position: "G28 X Y" names axes, not a target
            if head and _OWORD.match(head[0]):
                continue  # LinuxCNC O-word flow control (the vacuum-sensor check): no motion
            try:
                ln = parse_line(raw, n)
            except VerifyError as exc:
                raise StreamError(f"program line {n}: {str(exc).split(': ', 1)[-1]}") from None
            codes = tuple(_code(a, v) for a, v in ln.words if a in "GM")
            params = {a: v for a, v in ln.words if a not in "GMN"}
            hit = (codes, params)
            if "G10" not in codes and not any(c in _WCS_P.values() for c in codes):
                cache[raw] = hit
        codes, params = hit
        for c in codes:
            if c in _REFUSED:
                raise StreamError(f"program line {n}: {c} ({_REFUSED[c]}) — pnpcam cannot bound the "
                                  "program's extent; pre-flight needs absolute G0/G1 moves")
            if c in ("G20", "G21"):
                scale = INCH_MM if c == "G20" else 1.0
            elif c in _WCS_P.values():
                if wcs is not None and wcs != c:
                    raise StreamError(f"program line {n}: selects {c} after {wcs}; pre-flight checks "
                                      "one work coordinate system per program")
                wcs = c
        if "G10" in codes:
            l_word, p_word = params.get("L"), params.get("P")
            if l_word != 2 or p_word not in _WCS_P:
                raise StreamError(f"program line {n}: only G10 L2 P1-P6 can be checked before the job "
                                  "(G10 L20 depends on the position at run time)")
            for i, a in enumerate(AXES):
                if a in params:
                    wcs_set[i] = params[a] * scale
            target = _WCS_P[int(p_word)]
            if wcs is not None and wcs != target:
                raise StreamError(f"program line {n}: sets {target} while the program selects {wcs}")
            continue
        if any(c in _NON_TARGET for c in codes):
            continue
        for i, a in enumerate(AXES):
            v = params.get(a)
            if v is None:
                continue
            v *= scale
            if v < lo[i]:
                lo[i], lo_line[i] = v, n
            if v > hi[i]:
                hi[i], hi_line[i] = v, n
    axes: list[Range | None] = [None if lo[i] == float("inf") else (lo[i], hi[i]) for i in range(3)]
    lines: list[tuple[int, int] | None] = [None if axes[i] is None else (lo_line[i], hi_line[i]) for i in range(3)]
    return ProgramExtent((axes[0], axes[1], axes[2]), wcs, (wcs_set[0], wcs_set[1], wcs_set[2]), tuple(lines))


# ---------------------------------------------------------------------------- checks


def _f(v: float) -> str:
    return f"{v:.3f}".rstrip("0").rstrip(".") if v != int(v) else f"{int(v)}"


def travel_window(travel_mm: float, work_mm: Range) -> Range:
    """GRBL: the offsets (WCS + G92 + TLO, mm) for which ``work_mm`` lies in machine ``[-travel, 0]``.

    ``MPos = work + offset`` must satisfy ``-travel <= MPos <= 0`` at both ends of the range,
    so ``-travel - work_min <= offset <= -work_max``.  Empty (lo > hi) when the range is longer
    than the travel.
    """
    return (-travel_mm - work_mm[0], -work_mm[1])


def check(settings: FirmwareSettings, profile: MachineProfile, extent: ProgramExtent) -> tuple[Finding, ...]:
    """Every pre-flight finding for streaming a program with ``extent`` on ``profile``.

    Fatal findings first, then warnings (rules: ``docs/user-guide.md``, "Pre-flight against
    the firmware's settings").  An :class:`Unreported` firmware gives one warning saying so.
    """
    if isinstance(settings, Unreported):
        out = [Finding("settings", "not reported", "a settings report", False, str(settings))]
    elif isinstance(settings, GrblSettings):
        out = _check_grbl(settings, profile, extent)
    else:
        out = _check_marlin(settings, profile, extent)
    return tuple([f for f in out if f.fatal] + [f for f in out if not f.fatal])


def _missing(setting: str, what: str) -> Finding:
    return Finding(setting, "not reported", what, True,
                   f"the firmware did not report {setting}: pnpcam cannot check {what}; "
                   "check the controller's answer to the settings query")


def _grbl_wcs(st: GrblSettings, extent: ProgramExtent) -> str:
    if extent.wcs is not None:
        return extent.wcs
    if st.modal is not None:
        return st.modal.wcs
    return "G54"


def _check_grbl(st: GrblSettings, prof: MachineProfile, ext: ProgramExtent) -> list[Finding]:
    s = st.settings
    out: list[Finding] = []
    inch = s.get(13, 0.0) != 0
    if 13 in s and inch:
        out.append(Finding("$13", _f(s[13]), "0", True,
                           "GRBL reports positions and offsets in inches, pnpcam reads mm; send $13=0"))
    # homing
    homing = s.get(22)
    if prof.home_at_start and homing is not None and homing != 1:
        out.append(Finding("$22", _f(homing), "1", True,
                           "the profile homes at the start ($H) but homing is disabled (error:5); "
                           "send $22=1 or set motion.home_at_start = false"))
    # vacuum on the spindle output needs laser mode off
    on_words = prof.vacuum_lines(True)[-1].upper().split()
    laser = s.get(32)
    if any(w in ("M3", "M4") for w in on_words) and laser is not None and laser != 0:
        out.append(Finding("$32", _f(laser), "0", True,
                           "laser mode is on: M3/M5 switch the vacuum without waiting for motion to "
                           "stop, so parts are gripped and dropped on the move; send $32=0"))
    # rates and accelerations
    names = ("max_velocity_mm_s", "max_accel_mm_s2")
    for i, a in enumerate(AXES):
        for base, prof_v, unit, key in ((110, prof.limits.max_velocity_mm_s[i] * 60.0, "mm/min", names[0]),
                                        (120, prof.limits.max_accel_mm_s2[i], "mm/s²", names[1])):
            n = base + i
            if n not in s:
                out.append(_missing(f"${n}", f"the {a} {'rate' if base == 110 else 'acceleration'}"))
                continue
            if prof_v > s[n] + EPS_MM:
                shown = f"{_f(prof_v)} {unit}" + (f" ({_f(prof_v / 60.0)} mm/s × 60)" if base == 110 else "")
                out.append(Finding(f"${n}", _f(s[n]), f"at least {shown}", True,
                                   f"the profile assumes a faster {a} axis than GRBL allows, so the planned "
                                   f"timing does not hold; lower the {a} value of limits.{key} in "
                                   f"{prof.source} to {_f(s[n] / 60.0 if base == 110 else s[n])} or raise ${n}"))
    if prof.dialect.rapid_needs_feed and 110 in s and 111 in s:
        top = max(s[110], s[111])
        if prof.rapid_feed_mm_min > top + EPS_MM:
            out.append(Finding("$110/$111", _f(top), f"at least {_f(prof.rapid_feed_mm_min)} mm/min", True,
                               "the profile's motion.rapid_feed_mm_min is faster than both X and Y allow; "
                               f"lower it to {_f(top)}"))
    out += _grbl_travel(st, prof, ext, INCH_MM if inch else 1.0)
    return out


def _grbl_travel(st: GrblSettings, prof: MachineProfile, ext: ProgramExtent, scale: float) -> list[Finding]:
    s = st.settings
    out: list[Finding] = []
    wcs = _grbl_wcs(st, ext)
    soft = s.get(20)
    homing = s.get(22)
    if homing is not None and homing != 1:
        out.append(Finding("$22", _f(homing), "1", False,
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
            out.append(_missing(f"${n}", f"the {a} travel"))
            continue
        travel = s[n]
        lo, hi = travel_window(travel, rng)
        span = rng[1] - rng[0]
        if lo > hi + EPS_MM:
            out.append(Finding(f"${n}", _f(travel), f"at least {_f(span)} mm", True,
                               f"the program moves {a} over {_f(span)} mm ({_f(rng[0])} to {_f(rng[1])}), "
                               f"more than the axis' travel; check ${n} and the profile's envelope"))
            continue
        set_by_program = ext.wcs_set_mm[i]
        if set_by_program is not None:
            base, base_name = set_by_program, f"{wcs} {a} (set by the program)"
        elif st.offsets is not None and wcs in st.offsets.coords:
            base, base_name = st.offsets.coords[wcs][i] * scale, f"{wcs} {a}"
        else:
            out.append(_missing(f"{wcs} {a}", f"where the {a} travel lies in work coordinates ($# answer)"))
            continue
        extra = 0.0
        parts = []
        if st.offsets is not None:
            g92 = st.offsets.g92[i] * scale
            if g92:
                extra += g92
                parts.append(f"G92 {a} {_f(g92)}")
            if a == "Z" and st.offsets.tlo:
                extra += st.offsets.tlo * scale
                parts.append(f"TLO {_f(st.offsets.tlo * scale)}")
        total = base + extra
        if lo - EPS_MM <= total <= hi + EPS_MM:
            continue
        value = _f(base) + ("" if not parts else f" (+ {' + '.join(parts)} = {_f(total)})")
        lines = ext.first_line[i]
        far = None if lines is None else lines[0] if total < lo else lines[1]
        where = f"{a}{_f(rng[0] if total < lo else rng[1])}" + (f" on line {far}" if far else "")
        if soft == 1:
            what = f"GRBL raises ALARM:2 (soft limit) on the move to {where}"
        else:
            what = f"the move to {where} drives {a} past the end of its travel"
        fix = (f"set {wcs} {a} between {_f(lo - extra)} and {_f(hi - extra)}"
               + (" (G10 L2 P1 … or re-zero the axis)" if set_by_program is None else f" in {prof.source}'s work_offset")
               + (", or clear G92 (G92.1)" if any(p.startswith("G92") for p in parts) else ""))
        out.append(Finding(base_name, value, f"between {_f(lo - extra)} and {_f(hi - extra)}", True,
                           f"{what}: machine {a} must stay in [-{_f(travel)}, 0] (${n}); {fix}"))
    return out


def _check_marlin(st: MarlinSettings, prof: MachineProfile, ext: ProgramExtent) -> list[Finding]:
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
            out.append(_missing(code, f"the axes' {'feed rates' if code == 'M203' else 'accelerations'}"))
            continue
        for i, a in enumerate(AXES):
            if a not in words:
                out.append(_missing(f"{code} {a}", f"the {a} limit"))
                continue
            fw = words[a] * scale
            if prof_vals[i] > fw + EPS_MM:
                out.append(Finding(f"{code} {a}", _f(words[a]), f"at least {_f(prof_vals[i])} {unit}", True,
                                   f"the profile assumes a faster {a} axis than Marlin allows, so the planned "
                                   f"timing does not hold; lower the {a} value of limits.{key} in "
                                   f"{prof.source} to {_f(fw)} or send {code} {a}{_f(prof_vals[i])} and M500"))
    m203 = st.commands.get("M203")
    if prof.dialect.rapid_needs_feed and m203 is not None and all(a in m203 for a in AXES):
        top = max(m203[a] * scale for a in AXES) * 60.0
        if prof.rapid_feed_mm_min > top + EPS_MM:
            out.append(Finding("M203", _f(top / 60.0), f"at least {_f(prof.rapid_feed_mm_min / 60.0)} mm/s", True,
                               "the profile's motion.rapid_feed_mm_min is faster than every axis allows; "
                               f"lower it to {_f(top)}"))
    m204 = st.commands.get("M204")
    if m204 is not None and "T" in m204:
        need = max(prof.limits.max_accel_mm_s2[:2])
        if m204["T"] * scale + EPS_MM < need:
            out.append(Finding("M204 T", _f(m204["T"]), f"at least {_f(need)} mm/s²", False,
                               "Marlin accelerates travel moves at most at M204 T, below the profile's X/Y "
                               "acceleration: the job runs slower than estimated; raise it with "
                               f"M204 T{_f(need)} and M500"))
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
        note = f" (M206 {a}{_f(offset[a])} is already included)" if offset.get(a) else ""
        lines = ext.first_line[i]
        if rng[0] < lo_b - EPS_MM:
            at = f" on line {lines[0]}" if lines else ""
            out.append(Finding(f"M211 Min {a}", _f(se.min_mm[i]), f"at most {_f(rng[0])}", True,
                               f"the program moves {a} to {_f(rng[0])}{at}, below the soft endstop{note}: "
                               f"{consequence}; move the part grid or set the home offset (M206) so the job fits"))
        if rng[1] > hi_b + EPS_MM:
            at = f" on line {lines[1]}" if lines else ""
            out.append(Finding(f"M211 Max {a}", _f(se.max_mm[i]), f"at least {_f(rng[1])}", True,
                               f"the program moves {a} to {_f(rng[1])}{at}, above the soft endstop{note}: "
                               f"{consequence}; move the part grid (or, for Z, lower motion.clearance_mm) so the job fits"))
    return out


# ---------------------------------------------------------------------------- one call


def settings_from_answers(profile: MachineProfile, answers: Mapping[str, str]) -> FirmwareSettings:
    """Parse the controller's answers to :func:`queries` (query -> its answer text, up to and
    including the ``ok``) for ``profile``'s firmware; :class:`Unreported` where it has none.

    Raises StreamError when an answer cannot be read (naming the query and line).
    """
    fam = firmware_family(profile)
    if fam == "grbl":
        return grbl_settings(answers.get("$$", ""), answers.get("$#", ""), answers.get("$G", ""))
    if fam == "marlin":
        return parse_marlin(answers.get("M503", ""), answers.get("M211", ""))
    return unreported(profile)


def preflight(profile: MachineProfile, program_text: str, answers: Mapping[str, str]) -> tuple[Finding, ...]:
    """:func:`check` for ``program_text`` from the raw answers: what the streamer calls after
    sending :func:`queries` (an empty mapping for firmwares without queries)."""
    return check(settings_from_answers(profile, answers), profile, program_extent(program_text))
