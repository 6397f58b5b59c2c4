"""The controller settings a machine profile's programs assume (pure).

A program is timed and checked against the profile's limits; the controller must allow at least
those.  :func:`controller_requirements` lists, per firmware, the settings and the values the
profile implies, in the firmware's own names — GRBL ``$``-settings, Marlin's ``M203``/``M201``/
``M204``, Klipper's ``printer.cfg`` keys, LinuxCNC's INI keys — so that the report's setup sheet
can tell the operator what to set before pressing start.  ``pnpcam stream``'s pre-flight
(:mod:`pnpcam.stream.preflight`) refuses a GRBL or Marlin controller whose reported settings fall
short of the same values (tests/test_report_setup.py holds the two together).

Sources: GRBL 1.1 ``settings.c``/``doc/markdown/settings.md`` ($11 junction deviation, $13 report
inches, $22 homing, $32 laser mode, $110–$112 max rate mm/min, $120–$122 acceleration mm/s²,
$130–$132 max travel mm); Marlin 2 ``M203`` (max feedrate mm/s), ``M201`` (max acceleration
mm/s²), ``M204 T`` (travel acceleration); Klipper ``docs/Config_Reference.md`` ``[printer]``
``max_velocity``, ``max_accel``, ``max_z_velocity``, ``max_z_accel``, ``square_corner_velocity``;
LinuxCNC ``docs/src/config/ini-config.adoc`` ``[AXIS_<letter>] MAX_VELOCITY``/``MAX_ACCELERATION``,
``[TRAJ] MAX_LINEAR_VELOCITY``.
"""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.machine.profile import MachineProfile

AXES = ("X", "Y", "Z")


@dataclass(frozen=True)
class Requirement:
    """One controller setting: its name in the firmware (``$110``, ``M203 X``,
    ``[printer] max_velocity``), the value the programs need (text with its unit, e.g.
    ``"≥ 6000 mm/min"``, ``"= 0"``), and why."""

    setting: str
    value: str
    why: str


def firmware_family(profile: MachineProfile) -> str:
    """``"grbl"``, ``"marlin"``, ``"klipper"``, ``"linuxcnc"`` … from the dialect's firmware name."""
    words = profile.dialect.firmware.split()
    return words[0].lower() if words else profile.dialect.name.lower()


def _f(v: float) -> str:
    return f"{v:.3f}".rstrip("0").rstrip(".")


def _span(prof: MachineProfile, axis: int) -> float:
    lo, hi = prof.envelope_mm[axis]
    return hi - lo


def controller_requirements(prof: MachineProfile) -> tuple[Requirement, ...]:
    """What ``prof``'s programs assume of the controller (see the module doc), in the order an
    operator checks them; empty for a firmware this module does not know."""
    fam = firmware_family(prof)
    v, a = prof.limits.max_velocity_mm_s, prof.limits.max_accel_mm_s2
    t = prof.timing
    out: list[Requirement] = []
    if fam == "grbl":
        out.append(Requirement("$13", "= 0", "positions and offsets reported in mm"))
        if prof.home_at_start:
            out.append(Requirement("$22", "= 1", "the program homes at the start ($H)"))
        if any(w in ("M3", "M4") for w in prof.vacuum_lines(True)[-1].upper().split()):
            out.append(Requirement("$32", "= 0", "laser mode off: M3/M5 wait for motion to stop"))
        if t.stop_delay_s == 0:
            out.append(Requirement("$1", "= 255", "steppers held through every stop (no idle lock delay)"))
        else:
            out.append(Requirement("$1", f"= {_f(t.stop_delay_s * 1000.0)} ms", "stepper idle lock the machine "
                                   "time was estimated with (timing.stop_delay_s)"))
        if t.planner == "junction_deviation":
            out.append(Requirement("$11", f"= {_f(t.junction_deviation_mm)} mm", "junction deviation the "
                                   "machine time was estimated with"))
        for i, ax in enumerate(AXES):
            out.append(Requirement(f"${110 + i}", f"≥ {_f(v[i] * 60.0)} mm/min", f"{ax} max rate"))
        for i, ax in enumerate(AXES):
            out.append(Requirement(f"${120 + i}", f"≥ {_f(a[i])} mm/s²", f"{ax} acceleration"))
        for i, ax in enumerate(AXES):
            out.append(Requirement(f"${130 + i}", f"≥ {_f(_span(prof, i))} mm", f"{ax} travel of the envelope"))
    elif fam == "marlin":
        out.append(Requirement("G21", "mm", "the program's units"))
        for i, ax in enumerate(AXES):
            out.append(Requirement(f"M203 {ax}", f"≥ {_f(v[i])} mm/s", f"{ax} max feed rate"))
        for i, ax in enumerate(AXES):
            out.append(Requirement(f"M201 {ax}", f"≥ {_f(a[i])} mm/s²", f"{ax} max acceleration"))
        out.append(Requirement("M204 T", f"≥ {_f(max(a[:2]))} mm/s²", "travel acceleration (slower: the job "
                               "takes longer than estimated)"))
        if t.planner == "junction_deviation":
            out.append(Requirement("M205 J", f"= {_f(t.junction_deviation_mm)} mm", "junction deviation the "
                                   "machine time was estimated with"))
    elif fam == "klipper":
        out.append(Requirement("[printer] max_velocity", f"≥ {_f(max(v[:2]))} mm/s", "X/Y speed"))
        out.append(Requirement("[printer] max_accel", f"≥ {_f(max(a[:2]))} mm/s²", "X/Y acceleration"))
        out.append(Requirement("[printer] max_z_velocity", f"≥ {_f(v[2])} mm/s", "Z speed"))
        out.append(Requirement("[printer] max_z_accel", f"≥ {_f(a[2])} mm/s²", "Z acceleration"))
        if t.planner == "square_corner":
            out.append(Requirement("[printer] square_corner_velocity", f"= {_f(t.square_corner_velocity_mm_s)} mm/s",
                                   "corner speed the machine time was estimated with"))
    elif fam == "linuxcnc":
        for i, ax in enumerate(AXES):
            out.append(Requirement(f"[AXIS_{ax}] MAX_VELOCITY", f"≥ {_f(v[i])} mm/s", f"{ax} speed"))
        for i, ax in enumerate(AXES):
            out.append(Requirement(f"[AXIS_{ax}] MAX_ACCELERATION", f"≥ {_f(a[i])} mm/s²", f"{ax} acceleration"))
        if t.max_path_velocity_mm_s > 0:
            out.append(Requirement("[TRAJ] MAX_LINEAR_VELOCITY", f"= {_f(t.max_path_velocity_mm_s)} mm/s",
                                   "path speed cap the machine time was estimated with"))
    return tuple(out)
