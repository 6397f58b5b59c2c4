"""Pre-flight against the controller's own settings (pure: text in, findings out).

Before any motion the streamer asks the firmware what it is set to (:func:`queries`), hands the
answers to the parsers, and calls :func:`check` with the machine profile and the program's
extent (:func:`program_extent`).  Each :class:`Finding` names one setting, the value the firmware
reported, what the program or profile needs, whether pnpcam must refuse to stream (``fatal``),
and, in one sentence, what to do.  :func:`preflight` is the one call.

One module per firmware, each with its answers' formats and sources:
:mod:`pnpcam.stream.preflight.grbl` (GRBL 1.1 ``$$``, ``$#``, ``$G``),
:mod:`pnpcam.stream.preflight.marlin` (Marlin 2 ``M503``, ``M211``),
:mod:`pnpcam.stream.preflight.unreported` (Klipper and LinuxCNC keep their limits in
``printer.cfg`` / the INI file and do not report them over the G-code link); the program's
extent and work coordinate system in :mod:`pnpcam.stream.preflight.extent`; :class:`Finding`
in :mod:`pnpcam.stream.preflight.findings`.  This package is their public face: every name
below is importable from ``pnpcam.stream.preflight``.
"""

from __future__ import annotations

from collections.abc import Mapping

from pnpcam.machine.profile import MachineProfile
from pnpcam.machine.requirements import firmware_family
from pnpcam.stream.preflight.extent import ProgramExtent, program_extent
from pnpcam.stream.preflight.findings import AXES, EPS_MM, INCH_MM, Finding, Range, Vec3
from pnpcam.stream.preflight.grbl import (
    GrblModal,
    GrblOffsets,
    GrblSettings,
    check_grbl,
    grbl_settings,
    parse_grbl_modal,
    parse_grbl_offsets,
    parse_grbl_settings,
    travel_window,
)
from pnpcam.stream.preflight.marlin import (
    MarlinSettings,
    SoftEndstops,
    check_marlin,
    parse_m211,
    parse_marlin,
)
from pnpcam.stream.preflight.unreported import Unreported, unreported

__all__ = [
    "AXES",
    "EPS_MM",
    "INCH_MM",
    "QUERIES",
    "Finding",
    "FirmwareSettings",
    "GrblModal",
    "GrblOffsets",
    "GrblSettings",
    "MarlinSettings",
    "ProgramExtent",
    "Range",
    "SoftEndstops",
    "Unreported",
    "Vec3",
    "check",
    "firmware_family",
    "grbl_settings",
    "parse_grbl_modal",
    "parse_grbl_offsets",
    "parse_grbl_settings",
    "parse_m211",
    "parse_marlin",
    "preflight",
    "program_extent",
    "queries",
    "settings_from_answers",
    "travel_window",
    "unreported",
]

FirmwareSettings = GrblSettings | MarlinSettings | Unreported


#: what each firmware is asked, in order; an empty tuple: it cannot report (see :func:`unreported`)
QUERIES: dict[str, tuple[str, ...]] = {
    "grbl": ("$$", "$#", "$G"),
    "marlin": ("M503", "M211"),
}


def queries(profile: MachineProfile) -> tuple[str, ...]:
    """The lines the streamer sends to read the settings (each answered by ``ok``)."""
    return QUERIES.get(firmware_family(profile), ())


def check(settings: FirmwareSettings, profile: MachineProfile, extent: ProgramExtent) -> tuple[Finding, ...]:
    """Every pre-flight finding for streaming a program with ``extent`` on ``profile``.

    Fatal findings first, then warnings (rules: ``docs/user-guide.md``, "Pre-flight against
    the firmware's settings").  An :class:`Unreported` firmware gives one warning saying so.
    """
    if isinstance(settings, Unreported):
        out = [Finding("settings", "not reported", "a settings report", False, str(settings))]
    elif isinstance(settings, GrblSettings):
        out = check_grbl(settings, profile, extent)
    else:
        out = check_marlin(settings, profile, extent)
    return tuple([f for f in out if f.fatal] + [f for f in out if not f.fatal])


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
