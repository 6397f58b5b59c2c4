"""The program's extent: where a pnpcam program commands the controlled point (pure).

:func:`program_extent` reads the program like the firmware (absolute G0/G1 in mm or inch, the
work coordinate system it selects and any ``G10 L2`` offset it sets); the firmware checks
(:mod:`pnpcam.stream.preflight.grbl`, :mod:`pnpcam.stream.preflight.marlin`) compare it with
the controller's travel and offsets.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from pnpcam.errors import StreamError, VerifyError
from pnpcam.program_text import code_text
from pnpcam.stream.preflight.findings import AXES, INCH_MM, Range, Vec3
from pnpcam.verify.parser import parse_line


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
