"""Klipper and LinuxCNC: firmwares that keep their limits in their configuration files and do not
report them over the G-code link (Klipper's ``printer.cfg``, LinuxCNC's INI and ``.var`` files):
pre-flight can only say so (:class:`Unreported`)."""

from __future__ import annotations

from dataclasses import dataclass

from pnpcam.machine.profile import MachineProfile
from pnpcam.machine.requirements import firmware_family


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




_UNREPORTED: dict[str, tuple[str, str]] = {
    "klipper": ("Klipper", "printer.cfg [stepper_x/y/z] position_min/position_max and [printer] "
                           "max_velocity/max_accel/max_z_velocity/max_z_accel"),
    "linuxcnc": ("LinuxCNC", "the INI file's [JOINT_n]/[AXIS_n] MIN_LIMIT/MAX_LIMIT/MAX_VELOCITY/"
                             "MAX_ACCELERATION and the G54 offset in the .var file (parameters 5221-5223)"),
}


def unreported(profile: MachineProfile) -> Unreported:
    """The "cannot report" result for a firmware without :func:`queries`."""
    fam = firmware_family(profile)
    name, where = _UNREPORTED.get(fam, (profile.dialect.firmware, "the firmware's configuration"))
    return Unreported(name, where)


