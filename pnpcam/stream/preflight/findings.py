"""What a pre-flight check says (:class:`Finding`) and the helpers every firmware's checks share."""

from __future__ import annotations

from dataclasses import dataclass

AXES = ("X", "Y", "Z")
INCH_MM = 25.4
EPS_MM = 1e-6  # tolerance for "fits" (values are printed with 2-3 decimals)

Vec3 = tuple[float, float, float]
Range = tuple[float, float]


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



def missing(setting: str, what: str) -> Finding:
    """The fatal finding for a setting the firmware did not report."""
    return Finding(setting, "not reported", what, True,
                   f"the firmware did not report {setting}: pnpcam cannot check {what}; "
                   "check the controller's answer to the settings query")


def num(v: float) -> str:
    """``v`` as a finding prints it: up to 3 decimals, no trailing zeros."""
    return f"{v:.3f}".rstrip("0").rstrip(".") if v != int(v) else f"{int(v)}"


def answer_lines(text: str) -> list[tuple[int, str]]:
    """The non-empty lines of a controller's answer, stripped, with their 1-based numbers."""
    return [(n, s.strip()) for n, s in enumerate(text.splitlines(), start=1) if s.strip()]
